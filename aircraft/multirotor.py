"""JSBSim hexarotors flown at the motor level: the M600-class intruder and the X6-class ownship.

Each airframe is a JSBSim FDM: aircraft/models/aircraft/<model>/<model>.xml (mass, inertia,
body drag, external_reactions) plus aircraft/models/systems/<model>_rotors.xml (body-rate PI
loops, hexa mixer, six rotors with first-order spin-up, thrust and drag torque from each motor
command), generated from the parameters here by
:func:`aircraft.multirotor_control.hexa_system_xml` (``python3 -m aircraft.multirotor
write-systems``; a unit test checks the files are current).

On top, :class:`aircraft.multirotor_control.GuidedVelocityController` (ArduCopter GUIDED
cascade: shaping, position/velocity loops, lean limit, attitude) runs in Python every
``divisor`` physics steps (GuidedParams.guidance_hz = 60 Hz: every 2nd step at 120 Hz) and
writes thrust + body-rate commands (4 property nodes); JSBSim's FCS runs the rate loops,
mixer and rotors at every physics step. Measured (benchmarks/bench_airframes.py): about
15-20 us of CPU per 120 Hz step, >= 400x real time (wall clock: less on a loaded machine).

Motor order and spin follow ArduCopter's hexa-X (FRAME_CLASS 2, FRAME_TYPE 1), so the lockstep
SITL can hand ArduCopter's six motor outputs straight to :meth:`_Hexarotor.step_motors`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import ClassVar

import numpy as np

from aircraft.base import AircraftError, CommandResult
from aircraft.geodesy import Site
from aircraft.jsbsim_base import MODELS_ROOT, JSBSimAircraft
from aircraft.multirotor_control import (
    G_MSS,
    HEXA_X_SPIN_DIR,
    GuidedParams,
    GuidedVelocityController,
    HexaRotorParams,
    command_for_thrust,
    hexa_system_xml,
    hexa_x_positions,
)
from aircraft.state import AircraftState, AirframeDimensions
from aircraft.wind import Wind

_FT = 0.3048
_SLUG_FT3_TO_KG_M3 = 515.378818
_SQFT_TO_M2 = 0.3048**2
_SLUG_FT2_TO_KG_M2 = 1.3558179483314


def _wrap_pi(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise AircraftError(f"{name} must be finite, got {values}")


class _Hexarotor(JSBSimAircraft):
    """Common body of the JSBSim hexarotors (see the module docstring).

    Subclasses set MODEL, DIMENSIONS, ROTORS, GUIDED and MAX_AIRSPEED_MPS.
    """

    MODEL: ClassVar[str]
    DIMENSIONS: ClassVar[AirframeDimensions]
    ROTORS: ClassVar[HexaRotorParams]
    GUIDED: ClassVar[GuidedParams]
    MAX_AIRSPEED_MPS: ClassVar[float]
    CLIP_GROUND_SPEED_FOR_WIND: ClassVar[bool] = False

    MAX_DT_S: ClassVar[float] = 1.0 / 60.0
    """Longest physics step the FCS rate loops and rotor lags stay stable at, s."""

    def __init__(self, site: Site, wind: Wind, dt_s: float, turbulence_seed: int = 0) -> None:
        if not (0.0 < dt_s <= self.MAX_DT_S * (1.0 + 1e-9)):
            raise AircraftError(
                f"dt_s={dt_s!r} s not allowed for {self.MODEL}: the physics rate must be at "
                f"least {1.0 / self.MAX_DT_S:.0f} Hz (0 < dt_s <= {self.MAX_DT_S:.6f})"
            )
        super().__init__(self.MODEL, site, wind, dt_s, turbulence_seed)
        self.name = self.DIMENSIONS.name
        self.dimensions = self.DIMENSIONS
        self._wind_ne = tuple(float(x) for x in self.wind.v_ned[:2])  # steady wind, m/s
        g = self._get
        # mass properties are only evaluated by JSBSim's initial-condition run
        self.initialise(np.zeros(3), np.zeros(3), 0.0)
        self.mass_kg = float(g("inertia/mass-slugs")) * 14.5939029372
        inertia = (
            float(g("inertia/ixx-slugs_ft2")) * _SLUG_FT2_TO_KG_M2,
            float(g("inertia/iyy-slugs_ft2")) * _SLUG_FT2_TO_KG_M2,
            float(g("inertia/izz-slugs_ft2")) * _SLUG_FT2_TO_KG_M2,
        )
        if min(inertia) <= 0.0 or self.mass_kg <= 0.0:
            raise AircraftError(f"model {self.MODEL!r} has no mass/inertia: {inertia}")
        self.cd_area_m2 = float(g("aero/cd-area-sqft")) * _SQFT_TO_M2
        # linear drag, N per m/s (lbf per ft/s -> N s/m)
        self.drag_linear_n_s_m = float(g("aero/drag-linear-lbf_fps")) * 4.4482216152605 / 0.3048
        self.inertia_kgm2 = inertia
        self.divisor = max(1, int(round(1.0 / (self.GUIDED.guidance_hz * self.dt_s))))
        self.controller = GuidedVelocityController(
            self.GUIDED, self.mass_kg, self.dt_s * self.divisor
        )
        self._set_thrust = self.node("fcs/hexa/thrust-cmd-n").set_double_value
        self._set_p = self.node("fcs/hexa/p-cmd-rad_sec").set_double_value
        self._set_q = self.node("fcs/hexa/q-cmd-rad_sec").set_double_value
        self._set_r = self.node("fcs/hexa/r-cmd-rad_sec").set_double_value
        set_ext = self.node("fcs/hexa/external-motors").set_double_value
        set_int = self.node("fcs/hexa/internal-motors").set_double_value

        def set_external(flag: float) -> None:
            set_ext(flag)
            set_int(1.0 - flag)

        self._set_external = set_external
        self._motor_ext = [
            self.node(f"fcs/hexa/rotor[{i}]/motor-ext").set_double_value for i in range(6)
        ]
        self._omega = [
            self.node(f"fcs/hexa/rotor[{i}]/omega-rad_sec").get_double_value for i in range(6)
        ]
        self._omega_ss = [
            self.node(f"fcs/hexa/rotor[{i}]/omega-ss-rad_sec").get_double_value for i in range(6)
        ]
        self._rho_getter = self.node("atmosphere/rho-slugs_ft3").get_double_value
        self._specific_force = [
            self.node(f"accelerations/a-pilot-{c}-ft_sec2").get_double_value for c in "xyz"
        ]
        self._external = False
        self._phase = 0
        self._course_mode = False
        self._course_rad = 0.0
        self._yaw_rate_cmd = 0.0
        self._initialised = False

    # ------------------------------------------------------------------ set-up
    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float) -> None:
        """Place the aircraft at p_ned (3,) m flying v_ned (3,) m/s, heading yaw_rad, trimmed.

        Trimmed: leaning into the steady drag of the air velocity v_ned - wind, rotors at the
        thrust that holds altitude, controller states (integrators, shaping) at that flight.
        It then holds v_ned (and the altitude) until commanded otherwise.
        """
        p = np.asarray(p_ned, dtype=float).reshape(3)
        v = np.asarray(v_ned, dtype=float).reshape(3)
        _finite("p_ned", *p)
        _finite("v_ned", *v)
        _finite("yaw_rad", yaw_rad)
        self.reset_models()
        self.initialise(p, v, yaw_rad)
        rho = self._rho_getter() * _SLUG_FT3_TO_KG_M3
        air = v - self.wind.v_ned
        speed = float(np.linalg.norm(air))
        k = (0.5 * rho * self.cd_area_m2 * speed + self.drag_linear_n_s_m) / self.mass_kg
        lean_n = k * float(air[0])
        lean_e = k * float(air[1])
        lean_max = G_MSS * math.tan(self.GUIDED.angle_max_rad)
        ll = math.hypot(lean_n, lean_e)
        if ll > lean_max:
            lean_n *= lean_max / ll
            lean_e *= lean_max / ll
        cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
        a_fwd = lean_n * cy + lean_e * sy
        a_rgt = -lean_n * sy + lean_e * cy
        pitch = math.atan(-a_fwd / G_MSS)
        roll = math.atan(a_rgt * math.cos(pitch) / G_MSS)
        # the FCS filters start at their first input: rotors spin at the trim thrust
        thrust = self.mass_kg * G_MSS / (math.cos(roll) * math.cos(pitch))
        self._command_fcs(thrust, 0.0, 0.0, 0.0)
        self._set_external(0.0)
        self._external = False
        settle = int(math.ceil(8.0 * self.ROTORS.tau_s / self.dt_s))
        self.initialise(p, v, yaw_rad, roll_rad=roll, pitch_rad=pitch, settle_fcs_steps=settle)
        s = self.read_state_floats()
        self.controller.reset(s[0], s[1], s[2], v[0], v[1], v[2], s[6], s[7], s[8], lean_n, lean_e)
        self._phase = 0
        self._course_mode = False
        self._yaw_rate_cmd = 0.0
        self._initialised = True

    # ------------------------------------------------------------------ commands
    def _clip_horizontal(
        self, vn: float, ve: float, msgs: list[str], notes: list[str]
    ) -> tuple[float, float]:
        speed = math.hypot(vn, ve)
        vmax = self.GUIDED.max_speed_mps
        if speed > vmax:
            msgs.append(f"horizontal speed {speed:.2f} m/s clipped to {vmax:.2f} m/s")
            vn *= vmax / speed
            ve *= vmax / speed
        # air velocity needed against the steady wind
        wn, we = self._wind_ne
        an, ae = vn - wn, ve - we
        air = math.hypot(an, ae)
        amax = self.MAX_AIRSPEED_MPS
        if air > amax:
            if self.CLIP_GROUND_SPEED_FOR_WIND and math.hypot(vn, ve) > 0.0:
                # largest ground speed along the same course with airspeed <= amax
                speed = math.hypot(vn, ve)
                un, ue = vn / speed, ve / speed
                b = un * wn + ue * we
                disc = b * b - (wn * wn + we * we - amax * amax)
                new = max(0.0, b + math.sqrt(disc)) if disc >= 0.0 else 0.0
                msgs.append(
                    f"ground speed {speed:.2f} m/s needs airspeed {air:.2f} m/s > "
                    f"{amax:.2f} m/s in this wind; clipped to {new:.2f} m/s"
                )
                vn, ve = un * new, ue * new
            else:
                notes.append(
                    f"airspeed {air:.2f} m/s needed exceeds the lean-limited "
                    f"{amax:.2f} m/s (flown lean-limited, as ArduCopter does)"
                )
        return vn, ve

    def command_velocity(self, v_ned: np.ndarray, yaw_rate_rad_s: float) -> CommandResult:
        """Fly v_ned (3,) m/s NED with yaw rate yaw_rate_rad_s about body z (positive N->E).

        Horizontal speed beyond GUIDED.max_speed_mps, vertical speed beyond the climb/descent
        limits and yaw rate beyond GUIDED.max_yaw_rate_rad_s are clipped and reported.
        """
        vn, ve, vd = np.asarray(v_ned, dtype=float).reshape(3).tolist()
        yr = float(yaw_rate_rad_s)
        _finite("v_ned", vn, ve, vd)
        _finite("yaw_rate_rad_s", yr)
        msgs: list[str] = []
        notes: list[str] = []
        vn, ve = self._clip_horizontal(vn, ve, msgs, notes)
        gp = self.GUIDED
        if vd < -gp.climb_max_mps or vd > gp.descent_max_mps:
            new = max(-gp.climb_max_mps, min(gp.descent_max_mps, vd))
            msgs.append(f"vertical speed {vd:.2f} m/s clipped to {new:.2f} m/s")
            vd = new
        ymax = gp.max_yaw_rate_rad_s
        if abs(yr) > ymax:
            new = math.copysign(ymax, yr)
            msgs.append(
                f"yaw rate {math.degrees(yr):.1f} deg/s clipped to {math.degrees(new):.1f} deg/s"
            )
            yr = new
        self.controller.set_velocity(vn, ve, vd, yr)
        self._course_mode = False
        self._yaw_rate_cmd = yr
        return self._result(msgs, notes)

    def command_course(
        self, course_rad: float, ground_speed_mps: float, altitude_m: float
    ) -> CommandResult:
        """Hold a course over ground (rad from North), ground speed (m/s), altitude (m).

        The nose is turned onto the course (heading P, yaw rate at most half the envelope).
        """
        course = float(course_rad)
        gs = float(ground_speed_mps)
        alt = float(altitude_m)
        _finite("course/ground speed/altitude", course, gs, alt)
        msgs: list[str] = []
        notes: list[str] = []
        if gs < 0.0:
            msgs.append(f"ground speed {gs:.2f} m/s clipped to 0")
            gs = 0.0
        vn, ve = self._clip_horizontal(gs * math.cos(course), gs * math.sin(course), msgs, notes)
        self.controller.set_course(vn, ve, -alt)
        self._course_mode = True
        self._course_rad = course
        return self._result(msgs, notes)

    @staticmethod
    def _result(msgs: list[str], notes: list[str]) -> CommandResult:
        """Build the result: clipped when a limit changed the command; notes only inform."""
        return CommandResult(clipped=bool(msgs), message="; ".join(msgs + notes))

    # ------------------------------------------------------------------ stepping
    def _command_fcs(self, thrust_n: float, p_c: float, q_c: float, r_c: float) -> None:
        self._set_thrust(thrust_n)
        self._set_p(p_c)
        self._set_q(q_c)
        self._set_r(r_c)

    def step(self) -> None:
        """Advance one dt_s: (every divisor-th step) guidance -> FCS rate loops/mixer/rotors."""
        if not self._initialised:
            raise AircraftError("call reset() before step()")
        if self._external:
            self._set_external(0.0)
            self._external = False
            self._phase = 0
        if self._phase == 0:
            s = self.read_state_floats()
            if self._course_mode:
                ymax = 0.5 * self.GUIDED.max_yaw_rate_rad_s
                yr = self.GUIDED.course_yaw_p * _wrap_pi(self._course_rad - s[8])
                yr = -ymax if yr < -ymax else (ymax if yr > ymax else yr)
            else:
                yr = self._yaw_rate_cmd
            t, p_c, q_c, r_c = self.controller.update(s, yr)
            self._set_thrust(t)
            self._set_p(p_c)
            self._set_q(q_c)
            self._set_r(r_c)
        self._phase += 1
        if self._phase >= self.divisor:
            self._phase = 0
        self.run()

    def step_motors(self, commands: list[float]) -> None:
        """Advance one dt_s with six motor commands (0..1, ArduCopter order) given directly.

        For the lockstep SITL: the external autopilot replaces the built-in controller (rate
        loops and mixer included); the next :meth:`step` hands control back.
        """
        if not self._initialised:
            raise AircraftError("call reset() before step_motors()")
        if len(commands) != 6:
            raise AircraftError(f"step_motors needs 6 motor commands, got {len(commands)}")
        for setter, c in zip(self._motor_ext, commands, strict=True):
            c = float(c)
            setter(0.0 if c < 0.0 else (1.0 if c > 1.0 else c))
        self._set_external(1.0)
        self._external = True
        self.run()

    def motor_command_for_thrust(self, thrust_n: float) -> float:
        """Motor command (0..1) whose steady thrust is thrust_n per rotor, N."""
        return command_for_thrust(thrust_n, self.ROTORS)

    def rotor_speeds_rad_s(self) -> list[float]:
        """Return the six rotor speeds, rad/s (motor order)."""
        return [g() for g in self._omega]

    def motor_commands(self) -> list[float]:
        """Return the six motor commands in force, 0..1 (motor order).

        From the rotors' steady speeds: u with f(u) = (w_ss / w_max)^2 (inverse thrust curve).
        """
        rp = self.ROTORS
        t_max = rp.thrust_max_n
        w_max = rp.omega_max_rad_s
        return [command_for_thrust(t_max * (g() / w_max) ** 2, rp) for g in self._omega_ss]

    def imu(self) -> tuple[np.ndarray, np.ndarray]:
        """Return what an IMU at the CG measures: (gyro (3,) rad/s, specific force (3,) m/s^2).

        Body FRD; the specific force excludes gravity (hovering: about (0, 0, -9.81)). For the
        lockstep SITL's JSON physics frames.
        """
        v = self.read_state_floats()
        return np.array(v[9:12]), np.array(self.specific_force_floats())

    def specific_force_floats(self) -> tuple[float, float, float]:
        """Specific force at the CG, body FRD, m/s^2, as plain floats.

        :meth:`imu`'s second array as floats (the lockstep SITL reads it every physics frame).
        """
        fx, fy, fz = self._specific_force
        return fx() * _FT, fy() * _FT, fz() * _FT

    def state(self) -> AircraftState:
        """Return the truth state, with the six rotor speeds (rad/s, motor order)."""
        v = self.read_state_floats()
        return AircraftState(
            time_s=self._time_getter(),
            p_ned=np.array(v[0:3]),
            v_ned=np.array(v[3:6]),
            euler_rad=np.array(v[6:9]),
            omega_body=np.array(v[9:12]),
            rotor_speed_rad_s=np.array(self.rotor_speeds_rad_s()),
        )


def _dims(
    name: str,
    arm_m: float,
    prop_radius_m: float,
    height_m: float,
    frontal_diagonal_m: float,
    mass_kg: float,
) -> AirframeDimensions:
    pos = np.array(hexa_x_positions(arm_m))
    span = float(2.0 * (np.max(np.abs(pos[:, 1])) + prop_radius_m))
    length = float(2.0 * (np.max(np.abs(pos[:, 0])) + prop_radius_m))
    return AirframeDimensions(
        name=name,
        frontal_diagonal_m=frontal_diagonal_m,
        span_m=span,
        length_m=length,
        height_m=height_m,
        rotor_positions_body_m=pos,
        rotor_radius_m=prop_radius_m,
        rotor_spin_dir=np.array(HEXA_X_SPIN_DIR, dtype=float),
        mass_kg=mass_kg,
    )


class M600Intruder(_Hexarotor):
    """DJI M600-class hexarotor intruder: 12 kg, 1.13 m wheelbase, 21 in props, up to 18 m/s.

    Lean limit 35 deg, horizontal accel 3 m/s^2, top airspeed about 21 m/s (ground speed
    commands that would need more airspeed in the card's wind are clipped and reported).
    """

    MODEL = "m600"
    DIMENSIONS = _dims("multirotor", 0.5665, 0.2667, 0.727, 1.76, 12.0)
    ROTORS = HexaRotorParams(
        positions_body_m=hexa_x_positions(0.5665),
        spin_dir=HEXA_X_SPIN_DIR,
        thrust_max_n=65.0,
        torque_per_thrust_m=0.035,
        omega_max_rad_s=650.0,
        tau_s=0.05,
    )
    GUIDED = GuidedParams(
        accel_max_mss=3.0,
        angle_max_rad=math.radians(35.0),
        max_speed_mps=18.0,
        max_yaw_rate_rad_s=math.radians(150.0),
    )
    MAX_AIRSPEED_MPS = 21.0
    CLIP_GROUND_SPEED_FOR_WIND = True


class X6Ownship(_Hexarotor):
    """Aurelia X6-class ownship hexarotor: 10 kg, 1.2 m wheelbase, 22 in props.

    Flown with ArduCopter's default copter/hexa GUIDED parameters (WPNAV_ACCEL 2.5 m/s^2,
    PSC_JERK_XY 5 m/s^3, ANGLE_MAX 30 deg): top level speed about 10.15 m/s in still air.
    Commands up to 15 m/s are accepted (ArduCopter accepts them too and flies lean-limited).
    """

    MODEL = "x6"
    DIMENSIONS = _dims("x6", 0.6, 0.2794, 0.5, 1.83, 10.0)
    ROTORS = HexaRotorParams(
        positions_body_m=hexa_x_positions(0.6),
        spin_dir=HEXA_X_SPIN_DIR,
        thrust_max_n=69.5,
        torque_per_thrust_m=0.04,
        omega_max_rad_s=630.0,
        tau_s=0.04,
    )
    GUIDED = GuidedParams()
    MAX_AIRSPEED_MPS = 10.15


def _systems_xml(cls: type[_Hexarotor], inertia: tuple[float, float, float]) -> str:
    return hexa_system_xml(
        f"{cls.MODEL}_rotors", cls.ROTORS, cls.GUIDED, inertia, cls.DIMENSIONS.mass_kg * G_MSS
    )


AIRFRAME_INERTIA_KGM2: dict[str, tuple[float, float, float]] = {
    "m600": (0.35, 0.35, 0.65),
    "x6": (0.42, 0.42, 0.80),
}
"""Design inertias (must equal the models' mass_balance; checked by the unit tests)."""


def systems_files() -> dict[Path, str]:
    """Return the generated rotor systems files (path -> XML text) of every hexarotor."""
    out = {}
    for cls in (M600Intruder, X6Ownship):
        path = MODELS_ROOT / "systems" / f"{cls.MODEL}_rotors.xml"
        out[path] = _systems_xml(cls, AIRFRAME_INERTIA_KGM2[cls.MODEL])
    return out


if __name__ == "__main__":
    import sys

    if "write-systems" in sys.argv[1:]:
        for path, text in systems_files().items():
            path.write_text(text)
            print(f"wrote {path}")
    else:
        print("usage: python3 -m aircraft.multirotor write-systems")
