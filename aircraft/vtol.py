"""VTOL quadplane intruder: the JSBSim model ``vtol_quadplane`` with its guidance.

The airframe (aircraft/models/aircraft/vtol_quadplane/vtol_quadplane.xml) is a 20 kg,
3.18 m span quadplane: four lift rotors (Quad X, ArduPilot order) and a pusher, all modelled at
motor level (systems/vtol_rotors.xml), and fixed-wing inner loops (roll/pitch attitude, sideslip
and yaw damping) that JSBSim runs every step (systems/vtol_autopilot.xml).

This module adds the outer guidance, in Python at ``GUIDANCE_HZ`` (a whole divisor of the
physics rate): course over ground via bank, altitude via a climb-rate loop on pitch, ground
speed via the pusher. All three act on ground-referenced quantities (velocity over ground,
course over ground), so in a steady wind the aircraft crabs and holds the commanded track and
ground speed; the rudder keeps the sideslip at zero.

Flight modes (:attr:`VtolQuadplane.flight_mode`):

- ``cruise`` (what encounters use): :meth:`VtolQuadplane.reset` with an airspeed in the
  fixed-wing envelope starts trimmed in level flight (trim solved from the model's coefficients,
  pitch = angle of attack + flight-path angle, heading along the air velocity). Ground-speed
  commands below the fixed-wing envelope are clipped to it (there is no back-transition).
- ``hover``: a reset at up to ``HOVER_SPEED_MAX_MPS`` over ground (and an airspeed below the
  fixed-wing envelope) starts on the lift rotors, flown like a multirotor (velocity by tilt,
  altitude by collective, heading by differential torque). Its multirotor attitude loop runs
  in Python every physics step, the outer loops at the guidance rate.
- ``transition``: a hover aircraft given a cruise ground speed runs the pusher up while the lift
  rotors hold altitude, attitude and track; at ``TRANSITION_AIRSPEED_MPS`` the fixed-wing
  guidance takes over and the lift rotors fade out over ``TRANSITION_FADE_S``, then ``cruise``.
  Back: :meth:`VtolQuadplane.command_hover` cuts the pusher, the wing holds altitude and course
  while the aircraft slows, and at ``BACK_TRANSITION_AIRSPEED_MPS`` the lift rotors take over
  and stop it over ground (``hover``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from aircraft.base import AircraftError, CommandResult
from aircraft.geodesy import FEET_PER_METRE, Site
from aircraft.jsbsim_base import STATE_PROPERTIES, JSBSimAircraft
from aircraft.state import AircraftState, AirframeDimensions
from aircraft.wind import Wind

_FT = 0.3048
_G = 9.80665
_RHO_SLUG_TO_SI = 515.3788
_TWO_PI = 2.0 * math.pi

# --- model constants (must match vtol_quadplane.xml and systems/vtol_rotors.xml) ---
_MASS_KG = 20.0
_WING_AREA_M2 = 1.26
_CL0 = 0.30
_CL_ALPHA = 5.0
_CL_DE = 0.35
_CD0 = 0.040
_K_INDUCED = 0.04974
_CM0 = 0.02
_CM_ALPHA = -0.8
_CM_DE = -1.0
_PUSHER_OMEGA_MAX = 840.0
_PUSHER_KT = 1.6869e-4
_PUSHER_KV = 2.1963e-3
_PUSHER_KQ = 6.8550e-6
_CL_DA = 0.25
_SPAN_M_AERO = 3.18
_LIFT_OMEGA_MAX = 575.0
_LIFT_KT = 2.4910e-4
# Quad X mixer (ArduPilot order): (roll, pitch, yaw) factor of motors 1..4
_MIX = ((-1.0, 1.0, 1.0), (1.0, -1.0, 1.0), (1.0, 1.0, -1.0), (-1.0, -1.0, -1.0))
_SETTLE_RUNS = 120
"""FCS-only JSBSim frames run at reset (integration suspended) so that the rotor and servo lag
filters start at the trimmed commands instead of their previous state."""

_LIFT_ROTOR_POSITIONS_BODY_M = np.array(
    [
        [0.55, 0.65, -0.10],
        [-0.55, -0.65, -0.10],
        [0.55, -0.65, -0.10],
        [-0.55, 0.65, -0.10],
    ]
)
_SPAN_M = 3.18
_HEIGHT_M = 0.506


def _wrap_pi(angle: float) -> float:
    """Wrap an angle to [-pi, pi), rad."""
    return (angle + math.pi) % _TWO_PI - math.pi


class VtolQuadplane:
    """VTOL quadplane intruder flown by JSBSim, holding course, ground speed and altitude.

    Envelope (fixed-wing mode): ground speed ``GROUND_SPEED_MIN_MPS`` .. ``GROUND_SPEED_MAX_MPS``
    and, through the wind triangle, airspeed ``AIRSPEED_MIN_MPS`` .. ``AIRSPEED_MAX_MPS``;
    height above the site ``ALTITUDE_MIN_M`` .. ``ALTITUDE_MAX_M``. Commands outside it are
    clipped and the :class:`CommandResult` says which limit applied.

    Args:
        site: origin of the NED frame.
        wind: steady wind (and turbulence), applied through JSBSim's atmosphere.
        dt_s: physics step, s (e.g. 1/120).
        turbulence_seed: seed of JSBSim's turbulence generator.
    """

    GROUND_SPEED_MIN_MPS: ClassVar[float] = 18.0
    GROUND_SPEED_MAX_MPS: ClassVar[float] = 30.0
    AIRSPEED_MIN_MPS: ClassVar[float] = 16.0
    AIRSPEED_MAX_MPS: ClassVar[float] = 35.0
    ALTITUDE_MIN_M: ClassVar[float] = 10.0
    ALTITUDE_MAX_M: ClassVar[float] = 1500.0
    GUIDANCE_HZ: ClassVar[float] = 30.0
    """Nominal rate of the Python outer loops; the divider is round(physics rate / this)."""
    BANK_MAX_RAD: ClassVar[float] = math.radians(30.0)
    CLIMB_RATE_MAX_MPS: ClassVar[float] = 3.0
    HOVER_SPEED_MAX_MPS: ClassVar[float] = 8.0
    """Top ground speed flown on the lift rotors (hover mode), m/s."""
    HOVER_TILT_MAX_RAD: ClassVar[float] = math.radians(15.0)
    TRANSITION_AIRSPEED_MPS: ClassVar[float] = 17.0
    BACK_TRANSITION_AIRSPEED_MPS: ClassVar[float] = 15.0
    """Airspeed at which a back-transition hands over from the wing to the lift rotors, m/s."""
    TRANSITION_FADE_S: ClassVar[float] = 2.0
    TRANSITION_THROTTLE: ClassVar[float] = 0.9

    DIMENSIONS: ClassVar[AirframeDimensions] = AirframeDimensions(
        name="vtol",
        frontal_diagonal_m=round(math.hypot(_SPAN_M, _HEIGHT_M), 3),
        span_m=_SPAN_M,
        length_m=2.10,
        height_m=_HEIGHT_M,
        rotor_positions_body_m=_LIFT_ROTOR_POSITIONS_BODY_M,
        rotor_radius_m=0.28,
        rotor_spin_dir=np.array([-1, -1, 1, 1]),
        mass_kg=_MASS_KG,
    )
    """Frontal silhouette = span x overall height, diagonal sqrt(3.18^2 + 0.506^2) = 3.22 m.
    Rotors are the four lift rotors (ArduPilot Quad X order); the pusher (0.254 m radius, at
    (-0.80, 0, 0) m body, axis along body x) is not among them."""

    # guidance gains (per guidance step, floats)
    _K_COURSE = 0.6  # 1/s: course rate per course error
    _K_ALT = 0.4  # 1/s: climb rate per altitude error
    _KP_VZ = 0.04  # rad per m/s climb-rate error
    _KI_VZ = 0.03  # rad per m of integrated climb-rate error
    _KP_GS = 0.08  # throttle per m/s ground-speed error
    _KI_GS = 0.04  # throttle per m of integrated ground-speed error
    # multirotor (hover / transition) gains
    _KV_H = 1.0  # m/s^2 per m/s horizontal velocity error
    _KVI_H = 0.3  # m/s^2 per m of integrated velocity error
    _A_MAX_H = 3.0  # m/s^2
    _K_ALT_H = 0.8  # 1/s climb rate per altitude error
    _VZ_MAX_H = 2.0  # m/s
    _KP_VZ_H = 2.0  # m/s^2 per m/s climb-rate error
    _KI_VZ_H = 1.0  # m/s^2 per m of integrated climb-rate error
    _KP_ATT = 0.3  # motor command per rad attitude error
    _KD_ATT = 0.08  # motor command per rad/s body rate
    _KP_YAW = 0.3
    _KD_YAW = 0.6
    _U_YAW_MAX = 0.15

    def __init__(self, site: Site, wind: Wind, dt_s: float, turbulence_seed: int = 0) -> None:
        self.name = "vtol"
        self.dimensions = self.DIMENSIONS
        self.dt_s = float(dt_s)
        if not (self.dt_s > 0.0 and math.isfinite(self.dt_s)):
            raise AircraftError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
        self._jsb = JSBSimAircraft("vtol_quadplane", site, wind, self.dt_s, turbulence_seed)
        self._site = site
        self._wind = wind
        self._turbulence_seed = int(turbulence_seed)
        w = wind.v_ned
        self._wind_n = float(w[0])
        self._wind_e = float(w[1])
        fdm = self._jsb.fdm
        node = self._jsb.node
        self._run = fdm.run
        g = [node(name).get_double_value
             for name in (*STATE_PROPERTIES, "simulation/sim-time-sec")]
        self._get_state = g
        self._get_vn, self._get_ve, self._get_vd = g[3], g[4], g[5]
        self._get_h = g[2]
        self._get_rotor = [
            node(f"fcs/rotor{i}/omega-rad_sec").get_double_value for i in (1, 2, 3, 4)
        ]
        self._set_roll_cmd = node("ap/roll-cmd-rad").set_double_value
        self._set_pitch_cmd = node("ap/pitch-cmd-rad").set_double_value
        self._set_elev_trim = node("ap/elevator-trim-rad").set_double_value
        self._set_ail_trim = node("ap/aileron-trim-rad").set_double_value
        self._set_pusher = node("fcs/pusher/cmd-norm").set_double_value
        self._set_rotor = [node(f"fcs/rotor{i}/cmd-norm").set_double_value for i in (1, 2, 3, 4)]
        self._set_fw_trigger = node("ap/fw-integrator-trigger").set_double_value
        self._get_pusher = node("fcs/pusher/cmd-norm").get_double_value
        self._get_vt = node("velocities/vt-fps").get_double_value
        self._get_att_rates = g[6:12]

        self._alt0 = float(site.alt_m)

        self._divider = max(1, round(1.0 / (self.dt_s * self.GUIDANCE_HZ)))
        self._dt_guid = self._divider * self.dt_s
        self._tick = 0
        self._rho = 1.225
        # commands and guidance state
        self._course_cmd = 0.0
        self._gs_cmd = 0.0
        self._alt_cmd = 0.0
        self._theta_ff = 0.0
        self._thr_ff = 0.0
        self._ail_trim = 0.0
        self._int_vz = 0.0
        self._int_gs = 0.0
        self._initialised = False
        self._mode = "cruise"
        self._outer = self._guide
        # multirotor attitude loop, every step in hover / transition
        self._inner: Callable[[], None] | None = None
        # multirotor state
        self._phi_c = 0.0
        self._theta_c = 0.0
        self._psi_c = 0.0
        self._lift_base = 0.0
        self._lift_fade = 0.0
        self._fading = False
        self._yaw_on = 1.0
        self._roll_c = 0.0
        self._pitch_c = 0.0
        self._int_hn = 0.0
        self._int_he = 0.0
        self._int_hz = 0.0

    @property
    def flight_mode(self) -> str:
        """Current flight mode: "cruise", "hover" or "transition"."""
        return self._mode

    # ------------------------------------------------------------------ trim
    def _trim(self, airspeed_mps: float, climb_rate_mps: float) -> tuple[float, float, float]:
        """Wings-level trim from the model's coefficients.

        Returns:
            (alpha rad, elevator rad, pusher command 0..1) for steady flight at the airspeed
            (m/s) and climb rate (m/s) in the current air density.
        """
        va = max(airspeed_mps, 1.0)
        gamma = math.asin(max(-0.5, min(0.5, climb_rate_mps / va)))
        qs = 0.5 * self._rho * va * va * _WING_AREA_M2
        weight = _MASS_KG * _G
        thrust = 0.0
        alpha = 0.0
        de = 0.0
        for _ in range(4):
            cl_req = (weight * math.cos(gamma) - thrust * math.sin(alpha)) / qs
            # CL0 + CLa a + CLde de = cl_req ; Cm0 + Cma a + Cmde de = 0
            det = _CL_ALPHA * _CM_DE - _CL_DE * _CM_ALPHA
            alpha = ((cl_req - _CL0) * _CM_DE + _CL_DE * _CM0) / det
            de = (-_CM0 * _CL_ALPHA - _CM_ALPHA * (cl_req - _CL0)) / det
            cl = _CL0 + _CL_ALPHA * alpha + _CL_DE * de
            drag = qs * (_CD0 + _K_INDUCED * cl * cl)
            thrust = (drag + weight * math.sin(gamma)) / math.cos(alpha)
        u = va * math.cos(alpha)
        # rho (kT w^2 - kV u w) = T
        b = _PUSHER_KV * u
        omega = (b + math.sqrt(b * b + 4.0 * _PUSHER_KT * thrust / self._rho)) / (2.0 * _PUSHER_KT)
        # aileron against the pusher's reaction torque, rho w^2 kQ = Cl_da da q S b
        self._ail_trim = self._rho * omega * omega * _PUSHER_KQ / (_CL_DA * qs * _SPAN_M_AERO)
        return alpha, de, min(1.0, omega / _PUSHER_OMEGA_MAX)

    def _airspeed_for(self, course_rad: float, ground_speed_mps: float) -> float:
        """Airspeed needed to fly ground_speed_mps along course_rad in the steady wind, m/s."""
        an = ground_speed_mps * math.cos(course_rad) - self._wind_n
        ae = ground_speed_mps * math.sin(course_rad) - self._wind_e
        return math.hypot(an, ae)

    def _ground_speed_at_airspeed(self, course_rad: float, airspeed_mps: float) -> float:
        """Ground speed along course_rad reached at airspeed_mps in the wind (nan if none), m/s."""
        ec, es = math.cos(course_rad), math.sin(course_rad)
        w_along = self._wind_n * ec + self._wind_e * es
        w2 = self._wind_n**2 + self._wind_e**2
        disc = airspeed_mps * airspeed_mps - w2 + w_along * w_along
        if disc < 0.0:
            return math.nan
        return w_along + math.sqrt(disc)

    # ------------------------------------------------------------------ protocol
    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float) -> None:
        """Place the aircraft at p_ned (3,) m flying v_ned (3,) m/s over ground, trimmed.

        Cruise start (airspeed in AIRSPEED_MIN..MAX_MPS): level trim, heading along the air
        velocity (v_ned minus the wind: the aircraft crabs, no sideslip; ``yaw_rad`` is not
        used). Hover start (horizontal ground speed up to HOVER_SPEED_MAX_MPS and an airspeed
        below the fixed-wing envelope): level on the lift rotors at heading ``yaw_rad``. The
        commands are set to hold the initial course, ground speed and altitude.

        Raises:
            AircraftError: non-finite input, or a velocity that is neither cruise nor hover.
        """
        p = np.asarray(p_ned, dtype=float).reshape(3)
        v = np.asarray(v_ned, dtype=float).reshape(3)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and math.isfinite(yaw_rad)):
            raise AircraftError("reset: p_ned, v_ned and yaw_rad must be finite")
        van = float(v[0]) - self._wind_n
        vae = float(v[1]) - self._wind_e
        vad = float(v[2])
        va = math.sqrt(van * van + vae * vae + vad * vad)
        gs = math.hypot(float(v[0]), float(v[1]))
        cruise = self.AIRSPEED_MIN_MPS <= va <= self.AIRSPEED_MAX_MPS
        hover = va < self.AIRSPEED_MIN_MPS and gs <= self.HOVER_SPEED_MAX_MPS
        if not (cruise or hover):
            raise AircraftError(
                f"reset: v_ned gives airspeed {va:.2f} m/s and ground speed {gs:.2f} m/s; "
                f"allowed: cruise at airspeed {self.AIRSPEED_MIN_MPS:.0f}.."
                f"{self.AIRSPEED_MAX_MPS:.0f} m/s, or hover up to "
                f"{self.HOVER_SPEED_MAX_MPS:.0f} m/s over ground"
            )
        if cruise:
            heading = math.atan2(vae, van) if math.hypot(van, vae) > 0.1 else float(yaw_rad)
        else:
            heading = float(yaw_rad)
        jsb = self._jsb
        fdm = jsb.fdm
        # First pass: place the aircraft (gives the air density at that altitude).
        jsb.initialise(p, v, heading)
        self._rho = fdm["atmosphere/rho-slugs_ft3"] * _RHO_SLUG_TO_SI
        if cruise:
            climb = -vad
            alpha, de, thr = self._trim(va, climb)
            theta = alpha + math.asin(max(-0.5, min(0.5, climb / va)))
            lift = 0.0
        else:
            theta, de, thr = 0.0, 0.0, 0.0
            lift = self._hover_command(_MASS_KG * _G)
        # Second pass: trimmed attitude and controls (ground velocity kept).
        fdm["ic/theta-rad"] = theta
        fdm["ic/phi-rad"] = 0.0
        fdm["ic/psi-true-rad"] = heading
        fdm["ic/vn-fps"] = float(v[0]) * FEET_PER_METRE
        fdm["ic/ve-fps"] = float(v[1]) * FEET_PER_METRE
        fdm["ic/vd-fps"] = float(v[2]) * FEET_PER_METRE
        # reset_to_initial_conditions re-initialises every JSBSim model (integrator history,
        # filter and PID states, the system files' properties), so that a reused instance
        # flies bit for bit like a fresh one; it also resets the atmosphere's wind.
        fdm.reset_to_initial_conditions(0)
        self._set_roll_cmd(0.0)
        self._set_pitch_cmd(theta)
        self._set_elev_trim(de)
        self._set_ail_trim(self._ail_trim if cruise else 0.0)
        self._set_pusher(thr)
        for set_rotor in self._set_rotor:
            set_rotor(lift)
        self._set_fw_trigger(-1.0)
        fdm["simulation/randomseed"] = self._turbulence_seed
        jsb.apply_wind()
        # FCS-only frames (integration suspended): the rotor and servo lag filters settle on
        # the trimmed commands, the attitude integrators stay at zero.
        fdm.suspend_integration()
        for _ in range(_SETTLE_RUNS):
            self._run()
        fdm.resume_integration()
        self._int_vz = 0.0
        self._int_gs = 0.0
        self._int_hn = self._int_he = self._int_hz = 0.0
        self._tick = 0
        self._initialised = True
        if cruise:
            self._set_fw_trigger(0.0)
            self._enter_cruise()
            course = math.atan2(float(v[1]), float(v[0])) if gs > 0.1 else heading
            gs = min(max(gs, self.GROUND_SPEED_MIN_MPS), self.GROUND_SPEED_MAX_MPS)
        else:
            self._mode = "hover"
            self._fading = False
            self._outer = self._guide_hover
            self._inner = self._attitude_multirotor
            self._lift_base = lift
            self._lift_fade = 1.0
            self._yaw_on = 1.0
            self._phi_c = self._theta_c = 0.0
            self._psi_c = heading
            course = math.atan2(float(v[1]), float(v[0])) if gs > 0.1 else heading
        self.command_course(course, gs, -float(p[2]))

    def _enter_cruise(self) -> None:
        self._mode = "cruise"
        self._fading = False
        self._outer = self._guide
        self._inner = None
        for set_rotor in self._set_rotor:
            set_rotor(0.0)

    def command_course(
        self, course_rad: float, ground_speed_mps: float, altitude_m: float
    ) -> CommandResult:
        """Hold a course over ground (rad from North), ground speed (m/s) and altitude (m).

        In cruise the ground speed is clipped to GROUND_SPEED_MIN..MAX_MPS and to what the
        airspeed envelope allows in the wind. In hover, speeds up to HOVER_SPEED_MAX_MPS are
        flown on the lift rotors; cruise speeds start the transition; speeds in between are
        clipped to the nearer of the two.

        Returns:
            CommandResult: clipped is True when the ground speed, the airspeed it needs in the
            wind, or the altitude lay outside the envelope; message lists the limits applied.

        Raises:
            AircraftError: a non-finite command.
        """
        if not (
            math.isfinite(course_rad)
            and math.isfinite(ground_speed_mps)
            and math.isfinite(altitude_m)
        ):
            raise AircraftError(
                "command_course: course_rad, ground_speed_mps and altitude_m must be finite, got "
                f"{course_rad!r}, {ground_speed_mps!r}, {altitude_m!r}"
            )
        msgs: list[str] = []
        chi = _wrap_pi(float(course_rad))
        gs = float(ground_speed_mps)
        lo, hi = self.GROUND_SPEED_MIN_MPS, self.GROUND_SPEED_MAX_MPS
        hover_max = self.HOVER_SPEED_MAX_MPS
        to_hover = False
        if self._mode == "hover" and gs < 0.5 * (hover_max + lo):
            to_hover = True
            if gs < 0.0 or gs > hover_max:
                clipped_gs = min(max(gs, 0.0), hover_max)
                msgs.append(
                    f"ground speed {gs:.1f} m/s clipped to {clipped_gs:.1f} m/s "
                    f"(hover envelope 0..{hover_max:.0f} m/s)"
                )
                gs = clipped_gs
        elif gs < lo or gs > hi:
            clipped_gs = min(max(gs, lo), hi)
            msgs.append(
                f"ground speed {gs:.1f} m/s clipped to {clipped_gs:.1f} m/s "
                f"(fixed-wing envelope {lo:.0f}..{hi:.0f} m/s)"
            )
            gs = clipped_gs
        va = self._airspeed_for(chi, gs)
        if not to_hover and (va < self.AIRSPEED_MIN_MPS or va > self.AIRSPEED_MAX_MPS):
            va_lim = self.AIRSPEED_MIN_MPS if va < self.AIRSPEED_MIN_MPS else self.AIRSPEED_MAX_MPS
            gs_lim = self._ground_speed_at_airspeed(chi, va_lim)
            if math.isfinite(gs_lim):
                msgs.append(
                    f"ground speed {gs:.1f} m/s needs airspeed {va:.1f} m/s in this wind; clipped "
                    f"to {gs_lim:.1f} m/s (airspeed {va_lim:.0f} m/s)"
                )
                gs = gs_lim
                va = va_lim
            else:
                msgs.append(f"course unflyable in this wind at airspeed {va_lim:.0f} m/s")
                va = va_lim
        alt = float(altitude_m)
        if alt < self.ALTITUDE_MIN_M or alt > self.ALTITUDE_MAX_M:
            clipped_alt = min(max(alt, self.ALTITUDE_MIN_M), self.ALTITUDE_MAX_M)
            msgs.append(
                f"altitude {alt:.1f} m clipped to {clipped_alt:.1f} m "
                f"(allowed {self.ALTITUDE_MIN_M:.0f}..{self.ALTITUDE_MAX_M:.0f} m above the site)"
            )
            alt = clipped_alt
        self._course_cmd = chi
        self._gs_cmd = gs
        self._alt_cmd = alt
        if to_hover:
            if gs > 0.5:
                self._psi_c = chi
        else:
            alpha, de, thr = self._trim(va, 0.0)
            self._theta_ff = alpha
            self._thr_ff = thr
            if self._outer == self._guide_back:  # a cruise command ends a back-transition
                self._enter_cruise()
            if self._mode == "cruise" or self._fading:
                self._set_elev_trim(de)
                self._set_ail_trim(self._ail_trim)
            elif self._mode == "hover":
                self._start_transition()
        return CommandResult(clipped=bool(msgs), message="; ".join(msgs))

    # ------------------------------------------------------------------ multirotor flight
    def _hover_command(self, thrust_n: float) -> float:
        """Per-motor command (0..1) for which the four lift rotors give thrust_n (N) together."""
        t = thrust_n if thrust_n > 0.0 else 0.0
        return math.sqrt(t / (4.0 * self._rho * _LIFT_KT)) / _LIFT_OMEGA_MAX

    def _start_transition(self) -> None:
        self._mode = "transition"
        self._outer = self._guide_transition
        self._set_fw_trigger(0.0)
        self._set_pusher(self.TRANSITION_THROTTLE)
        # heading of the cruise air velocity (crab), so that the wing meets the air head-on
        an = self._gs_cmd * math.cos(self._course_cmd) - self._wind_n
        ae = self._gs_cmd * math.sin(self._course_cmd) - self._wind_e
        self._psi_c = math.atan2(ae, an)

    def _collective(self, vz: float, h: float, cos_tilt: float, lift_n: float) -> None:
        """Altitude -> climb rate -> vertical acceleration -> lift-rotor command (guidance rate)."""
        vz_c = self._K_ALT_H * (self._alt_cmd - h)
        vmax = self._VZ_MAX_H
        vz_c = vmax if vz_c > vmax else (-vmax if vz_c < -vmax else vz_c)
        e = vz_c - vz
        i = self._int_hz + self._KI_VZ_H * e * self._dt_guid
        i = 3.0 if i > 3.0 else (-3.0 if i < -3.0 else i)
        self._int_hz = i
        a_up = self._KP_VZ_H * e + i
        thrust = (_MASS_KG * (_G + a_up) - lift_n) / (cos_tilt if cos_tilt > 0.7 else 0.7)
        thrust = min(max(thrust, 0.2 * _MASS_KG * _G), 1.8 * _MASS_KG * _G)
        self._lift_base = self._hover_command(thrust)

    def _tilt_for(self, a_n: float, a_e: float, psi: float) -> None:
        """Horizontal acceleration command (NED, m/s^2) -> roll and pitch commands."""
        a = math.hypot(a_n, a_e)
        amax = self._A_MAX_H
        if a > amax:
            a_n *= amax / a
            a_e *= amax / a
        c, s = math.cos(psi), math.sin(psi)
        tmax = self.HOVER_TILT_MAX_RAD
        theta = -math.atan((a_n * c + a_e * s) / _G)
        phi = math.atan((-a_n * s + a_e * c) / _G)
        self._theta_c = tmax if theta > tmax else (-tmax if theta < -tmax else theta)
        self._phi_c = tmax if phi > tmax else (-tmax if phi < -tmax else phi)

    def _guide_hover(self) -> None:
        """Hover outer loops: NED velocity by tilt, altitude by collective, heading hold."""
        vn = self._get_vn() * _FT
        ve = self._get_ve() * _FT
        vz = -self._get_vd() * _FT
        h = self._get_h() * _FT - self._alt0
        phi, theta, psi = (g() for g in self._get_att_rates[:3])
        dtg = self._dt_guid
        e_n = self._gs_cmd * math.cos(self._course_cmd) - vn
        e_e = self._gs_cmd * math.sin(self._course_cmd) - ve
        a_n = self._KV_H * e_n + self._int_hn
        a_e = self._KV_H * e_e + self._int_he
        if a_n * a_n + a_e * a_e < self._A_MAX_H * self._A_MAX_H:  # no wind-up when saturated
            self._int_hn = min(max(self._int_hn + self._KVI_H * e_n * dtg, -2.0), 2.0)
            self._int_he = min(max(self._int_he + self._KVI_H * e_e * dtg, -2.0), 2.0)
        self._tilt_for(a_n, a_e, psi)
        self._collective(vz, h, math.cos(phi) * math.cos(theta), 0.0)
        self._set_roll_cmd(self._phi_c)
        self._set_pitch_cmd(self._theta_c)

    def _guide_transition(self) -> None:
        """Forward transition: pusher up, lift rotors hold altitude and track, then fade out."""
        vt = self._get_vt() * _FT
        if vt >= self.TRANSITION_AIRSPEED_MPS:
            # fixed-wing guidance takes over; the lift rotors keep helping while they fade
            self._fading = True
            self._outer = self._guide_fade
            self._set_elev_trim(
                self._trim(self._airspeed_for(self._course_cmd, self._gs_cmd), 0.0)[1]
            )
            self._set_ail_trim(self._ail_trim)
            self._int_gs = self._get_pusher() - self._thr_ff
            self._int_vz = 0.0
            self._yaw_on = 0.0
            self._guide_fade()
            return
        vn = self._get_vn() * _FT
        ve = self._get_ve() * _FT
        vz = -self._get_vd() * _FT
        h = self._get_h() * _FT - self._alt0
        phi, theta, psi = (g() for g in self._get_att_rates[:3])
        c, s = math.cos(self._course_cmd), math.sin(self._course_cmd)
        v_cross = -vn * s + ve * c  # velocity across the commanded track, m/s (right +)
        a_c = -self._KV_H * v_cross
        self._tilt_for(-a_c * s, a_c * c, psi)
        self._theta_c = 0.03  # level, slightly nose-up: the wing starts lifting
        cl = _CL0 + _CL_ALPHA * theta
        cl = min(max(cl, 0.0), 1.2)
        lift = 0.5 * self._rho * vt * vt * _WING_AREA_M2 * cl
        self._collective(vz, h, math.cos(phi) * math.cos(theta), lift)
        self._set_roll_cmd(self._phi_c)
        self._set_pitch_cmd(self._theta_c)
        self._set_elev_trim(0.0)

    def _guide_fade(self) -> None:
        """Fixed-wing guidance with the lift rotors fading out over TRANSITION_FADE_S."""
        self._guide()
        self._phi_c = self._roll_c
        self._theta_c = self._pitch_c
        self._lift_fade -= self._dt_guid / self.TRANSITION_FADE_S
        if self._lift_fade <= 0.0:
            self._lift_fade = 0.0
            self._enter_cruise()

    def command_hover(self, altitude_m: float | None = None) -> CommandResult:
        """Back-transition from cruise: cut the pusher, slow down on the wing, then hover.

        The fixed-wing guidance holds the course and the altitude while the aircraft slows;
        below BACK_TRANSITION_AIRSPEED_MPS the lift rotors take over and bring it to a stop
        over ground. In hover mode this only sets the hover point's altitude.

        Args:
            altitude_m: height above the site to hold, m (default: the current command).

        Returns:
            CommandResult: clipped when the altitude lay outside the envelope.

        Raises:
            AircraftError: before reset(), or a non-finite altitude.
        """
        if not self._initialised:
            raise AircraftError("VtolQuadplane.command_hover() before reset()")
        alt = self._alt_cmd if altitude_m is None else altitude_m
        if not math.isfinite(alt):
            raise AircraftError(f"command_hover: altitude_m must be finite, got {altitude_m!r}")
        msg = ""
        lo, hi = self.ALTITUDE_MIN_M, self.ALTITUDE_MAX_M
        if alt < lo or alt > hi:
            clipped = min(max(alt, lo), hi)
            msg = (
                f"altitude {alt:.1f} m clipped to {clipped:.1f} m "
                f"(allowed {lo:.0f}..{hi:.0f} m above the site)"
            )
            alt = clipped
        self._alt_cmd = float(alt)
        if self._mode == "cruise" or (self._mode == "transition" and self._fading):
            self._mode = "transition"
            self._fading = False
            self._outer = self._guide_back
            self._inner = None
            self._set_pusher(0.0)
            self._set_ail_trim(0.0)
            for set_rotor in self._set_rotor:
                set_rotor(0.0)
        elif self._mode == "transition":  # forward transition not yet on the wing: stop
            self._enter_hover()
        else:
            self._gs_cmd = 0.0
        return CommandResult(clipped=bool(msg), message=msg)

    def _enter_hover(self) -> None:
        """Hand over to the lift rotors and come to a stop over ground at the current heading."""
        self._mode = "hover"
        self._fading = False
        self._outer = self._guide_hover
        self._inner = self._attitude_multirotor
        self._set_pusher(0.0)
        self._set_fw_trigger(-1.0)
        self._set_elev_trim(0.0)
        self._set_ail_trim(0.0)
        self._lift_fade = 1.0
        self._yaw_on = 1.0
        self._psi_c = self._get_att_rates[2]()
        self._gs_cmd = 0.0
        self._int_hn = self._int_he = self._int_hz = 0.0
        self._lift_base = 0.5 * self._hover_command(_MASS_KG * _G)
        self._guide_hover()

    def _guide_back(self) -> None:
        """Back-transition on the wing: altitude and course by the fixed-wing loops, no thrust."""
        vt = self._get_vt() * _FT
        if vt < self.BACK_TRANSITION_AIRSPEED_MPS:
            self._enter_hover()
            return
        alpha, de, _ = self._trim(vt, 0.0)
        self._theta_ff = alpha
        self._set_elev_trim(de)
        self._guide()
        self._int_gs = 0.0
        self._set_pusher(0.0)

    def _attitude_multirotor(self) -> None:
        """Multirotor attitude loop and Quad X mixer, every physics step (hover / transition)."""
        phi, theta, psi, p, q, r = (g() for g in self._get_att_rates)
        kp, kd = self._KP_ATT, self._KD_ATT
        fade = self._lift_fade
        u_r = (kp * (self._phi_c - phi) - kd * p) * fade
        u_p = (kp * (self._theta_c - theta) - kd * q) * fade
        u_y = self._KP_YAW * _wrap_pi(self._psi_c - psi) - self._KD_YAW * r
        umax = self._U_YAW_MAX
        u_y = (umax if u_y > umax else (-umax if u_y < -umax else u_y)) * fade * self._yaw_on
        base = self._lift_base * fade
        for set_rotor, (mr, mp, my) in zip(self._set_rotor, _MIX, strict=True):
            set_rotor(base + mr * u_r + mp * u_p + my * u_y)

    def _guide(self) -> None:
        """Outer loops at the guidance rate: course -> bank, altitude -> pitch, speed -> pusher."""
        vn = self._get_vn() * _FT
        ve = self._get_ve() * _FT
        vz = -self._get_vd() * _FT  # climb rate, m/s
        h = self._get_h() * _FT - self._alt0
        gs = math.sqrt(vn * vn + ve * ve)
        dtg = self._dt_guid
        # course over ground -> bank (coordinated turn: chi_dot = g tan(phi) / V)
        e_chi = _wrap_pi(self._course_cmd - math.atan2(ve, vn))
        bank = math.atan(self._K_COURSE * e_chi * gs / _G)
        bmax = self.BANK_MAX_RAD
        bank = bmax if bank > bmax else (-bmax if bank < -bmax else bank)
        self._set_roll_cmd(bank)
        self._roll_c = bank
        # altitude -> climb rate -> pitch
        vz_cmd = self._K_ALT * (self._alt_cmd - h)
        vmax = self.CLIMB_RATE_MAX_MPS
        vz_cmd = vmax if vz_cmd > vmax else (-vmax if vz_cmd < -vmax else vz_cmd)
        e_vz = vz_cmd - vz
        i_vz = self._int_vz + self._KI_VZ * e_vz * dtg
        i_vz = 0.15 if i_vz > 0.15 else (-0.15 if i_vz < -0.15 else i_vz)
        self._int_vz = i_vz
        gs_air = gs if gs > 10.0 else 10.0
        pitch = self._theta_ff + vz_cmd / gs_air + self._KP_VZ * e_vz + i_vz
        self._set_pitch_cmd(pitch)
        self._pitch_c = pitch
        # ground speed -> pusher
        e_gs = self._gs_cmd - gs
        thr_pi = self._thr_ff + self._KP_GS * e_gs
        i_gs = self._int_gs
        thr = thr_pi + i_gs
        if 0.0 < thr < 1.0 or (thr >= 1.0 and e_gs < 0.0) or (thr <= 0.0 and e_gs > 0.0):
            i_gs += self._KI_GS * e_gs * dtg  # integrate only when not winding up
            self._int_gs = i_gs
            thr = thr_pi + i_gs
        thr = 1.0 if thr > 1.0 else (0.0 if thr < 0.0 else thr)
        self._set_pusher(thr)

    def step(self) -> None:
        """Advance the aircraft by one dt_s (the guidance runs every ``divider``-th step)."""
        if not self._initialised:
            raise AircraftError("VtolQuadplane.step() before reset()")
        if self._tick == 0:
            self._outer()
        if self._inner is not None:
            self._inner()
        self._tick += 1
        if self._tick >= self._divider:
            self._tick = 0
        if not self._run():
            raise AircraftError("JSBSim stopped (run() returned False)")

    def read_state_floats(self) -> tuple[float, ...]:
        """Fast truth read-out: see :meth:`aircraft.jsbsim_base.JSBSimAircraft.read_state_floats`."""
        return self._jsb.read_state_floats()

    def state(self) -> AircraftState:
        """Return the truth state (site NED); rotor speeds are the four lift rotors', rad/s."""
        # One array for everything (the fields are views of it): a third of the cost of six.
        a = np.array([*self._jsb.read_state_floats(), *[g() for g in self._get_rotor]])
        return AircraftState(
            time_s=self._get_state[12](),
            p_ned=a[0:3],
            v_ned=a[3:6],
            euler_rad=a[6:9],
            omega_body=a[9:12],
            rotor_speed_rad_s=a[12:16],
        )
