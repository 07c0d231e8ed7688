"""u_safe -> the GUIDED velocity + yaw-rate setpoint (DESIGN.md section 5).

    v_cmd = v + u1 T,  chi_cmd = chi + u2 T        (T: the control period)
    v_ned = [v_cmd cos chi_cmd, v_cmd sin chi_cmd, v_down]

The basis (v, chi) is selectable:

- ``"odometry"``: the measured ground speed and course. The autopilot's velocity loop then
  sees only the small step u T against its own state, so with ArduCopter's slow response
  (4.6 s to 90 % of a speed step) the achieved v_dot is far below u1.
- ``"command"``: the previous command's speed and course (initialised from the odometry on
  the first call after ``reset``): the setpoint integrates u like the unicycle model, and the
  autopilot tracks a setpoint that moves at the requested rate. v_cmd is held inside
  [v_min, v_max] of the limits so it cannot wind up beyond what the airframe flies.
- ``"lead"``: the measured speed and course, stepped over the autopilot's response time
  instead of T: v_cmd = v + u1 tau_v, chi_cmd = chi + u2 tau_chi. For a velocity loop that
  answers like a first-order lag of time constant tau (v_dot = (v_cmd - v) / tau), this
  makes the achieved rate equal u. Defaults from the ArduCopter reference: a speed step's
  10-90 % rise of 3.8 s gives tau_v ~= 1.7 s; the course lags the command by 0.9-1.4 s in
  turns, tau_chi = 1.0 s.

Vertical: v_down = k_alt (z_ref - z), clipped to +-vz_max (z down, m); 0 without z_ref.

Yaw. The heading should follow the course so that the cameras look ahead: the wanted heading
rate is psi_dot* = u2 + k_yaw wrap(chi_cmd - psi). ArduCopter applies the yaw-rate command as
a rate r about the body z axis (the thrust axis), which leaves the thrust vector where it is.
For a rotation purely about body z (p = q = 0), the ZYX Euler kinematics give
psi_dot = (q sin phi + r cos phi) / cos theta = r cos phi / cos theta, so the command that
turns the heading at psi_dot* is

    r_cmd = psi_dot* cos(theta) / cos(phi)

(at the cruise pitch of -29.6 deg: 0.87 psi_dot*, i.e. the 1/cos(pitch) = 1.14 overshoot of
the reference data removed). |cos(phi)| is floored at 0.5 against a degenerate attitude.

Fail safe. An odometry with a non-finite number in what the setpoint is built from (velocity,
attitude, and the down position when holding an altitude) cannot give a trustworthy setpoint:
the converter then commands a hover, v_ned = 0 and yaw rate 0, with ``fail_safe`` True. The
autopilot brakes to a stop on its own state estimate, which is the same brake-and-hold the
safety filter falls back to; the command basis restarts from the next good odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from visafe.control.errors import ControlError
from visafe.control.nominal import ActuationLimits, course_of, wrap_pi
from visafe.types import Odometry

SetpointBasis = Literal["odometry", "command", "lead"]
SETPOINT_BASES: tuple[str, ...] = ("odometry", "command", "lead")


@dataclass(frozen=True)
class SetpointCommand:
    """A velocity + yaw-rate setpoint for the autopilot.

    Attributes:
        v_ned: (3,) commanded velocity, NED, m/s.
        yaw_rate_rad_s: commanded yaw rate about the body z axis, positive N->E, rad/s.
        v_cmd_mps: commanded horizontal speed, m/s.
        chi_cmd_rad: commanded course, rad (the last good one on a fail-safe hover; 0 if none).
        fail_safe: True when the odometry was not finite and this is the hover command.
    """

    v_ned: np.ndarray
    yaw_rate_rad_s: float
    v_cmd_mps: float
    chi_cmd_rad: float
    fail_safe: bool = False


class SetpointConverter:
    """Turns the certified unicycle input u_safe into a velocity + yaw-rate setpoint."""

    def __init__(
        self,
        period_s: float,
        basis: SetpointBasis = "odometry",
        limits: ActuationLimits | None = None,
        z_ref_m: float | None = None,
        k_alt_per_s: float = 0.5,
        vz_max_mps: float = 1.5,
        k_yaw_per_s: float = 1.0,
        yaw_rate_max_rad_s: float = math.radians(90.0),
        compensate_pitch: bool = True,
        tau_v_s: float = 1.7,
        tau_chi_s: float = 1.0,
    ) -> None:
        """Build the converter.

        Args:
            period_s: control period T, s (> 0).
            basis: "odometry" or "command" (see the module docstring).
            limits: actuation limits (their v_min/v_max bound v_cmd); default ActuationLimits().
            z_ref_m: route altitude as the NED down coordinate, m; None = v_down 0.
            k_alt_per_s: altitude P gain, 1/s.
            vz_max_mps: |v_down| cap, m/s.
            k_yaw_per_s: heading-to-course P gain, 1/s (0 = pure feed-forward u2).
            yaw_rate_max_rad_s: |yaw-rate command| cap, rad/s.
            compensate_pitch: apply the body-z factor cos(theta)/cos(phi).
            tau_v_s: speed response time of the "lead" basis, s (> 0).
            tau_chi_s: course response time of the "lead" basis, s (> 0).
        """
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ControlError(f"SetpointConverter: period_s must be > 0, got {period_s}")
        if basis not in SETPOINT_BASES:
            raise ControlError(
                f"SetpointConverter: basis must be one of {SETPOINT_BASES}, got {basis!r}"
            )
        for name, val in (
            ("k_alt_per_s", k_alt_per_s),
            ("vz_max_mps", vz_max_mps),
            ("k_yaw_per_s", k_yaw_per_s),
            ("yaw_rate_max_rad_s", yaw_rate_max_rad_s),
            ("tau_v_s", tau_v_s),
            ("tau_chi_s", tau_chi_s),
        ):
            if not (math.isfinite(val) and val >= 0.0):
                raise ControlError(f"SetpointConverter: {name} must be >= 0, got {val}")
        self.period_s = float(period_s)
        self.basis: SetpointBasis = basis
        self.limits = limits if limits is not None else ActuationLimits()
        self.z_ref_m = z_ref_m
        self.k_alt_per_s = k_alt_per_s
        self.vz_max_mps = vz_max_mps
        self.k_yaw_per_s = k_yaw_per_s
        self.yaw_rate_max_rad_s = yaw_rate_max_rad_s
        self.compensate_pitch = compensate_pitch
        self.tau_v_s = float(tau_v_s)
        self.tau_chi_s = float(tau_chi_s)
        self._prev: tuple[float, float] | None = None  # v_cmd, chi_cmd of the last command

    def reset(self, v_mps: float | None = None, chi_rad: float | None = None) -> None:
        """Restart the command basis: from (v_mps, chi_rad) if given, else the next odometry."""
        if v_mps is None or chi_rad is None:
            self._prev = None
        else:
            self._prev = (float(v_mps), float(chi_rad))

    def convert(self, u_safe: np.ndarray, odometry: Odometry) -> SetpointCommand:
        """Return the setpoint for u_safe (2,) = [v_dot m/s^2, chi_dot rad/s] at this odometry."""
        u = np.asarray(u_safe, dtype=float)
        if u.shape != (2,):
            raise ControlError(f"SetpointConverter: u_safe must be finite, shape (2,), got {u}")
        u_v, u_chi = u.tolist()
        if not (math.isfinite(u_v) and math.isfinite(u_chi)):
            raise ControlError(f"SetpointConverter: u_safe must be finite, shape (2,), got {u}")
        if not self._odometry_is_finite(odometry):
            chi_last = self._prev[1] if self._prev is not None else 0.0
            self._prev = None
            return SetpointCommand(
                v_ned=np.zeros(3), yaw_rate_rad_s=0.0, v_cmd_mps=0.0, chi_cmd_rad=chi_last,
                fail_safe=True,
            )
        if self.basis == "command" and self._prev is not None:
            v0, chi0 = self._prev
        else:
            v0, chi0 = odometry.ground_speed_mps, course_of(odometry)
        if self.basis == "lead":
            t_v, t_chi = max(self.tau_v_s, self.period_s), max(self.tau_chi_s, self.period_s)
        else:
            t_v = t_chi = self.period_s
        v_cmd = v0 + u_v * t_v
        v_cmd = min(max(v_cmd, self.limits.v_min_mps), self.limits.v_max_mps)
        chi_cmd = wrap_pi(chi0 + u_chi * t_chi)
        self._prev = (v_cmd, chi_cmd)

        v_down = 0.0
        if self.z_ref_m is not None:
            v_down = self.k_alt_per_s * (self.z_ref_m - float(odometry.p_ned[2]))
            v_down = min(max(v_down, -self.vz_max_mps), self.vz_max_mps)

        roll, pitch, yaw = odometry.euler_rad.tolist()
        psi_dot = u_chi + self.k_yaw_per_s * wrap_pi(chi_cmd - yaw)
        r_cmd = psi_dot
        if self.compensate_pitch:
            r_cmd = psi_dot * math.cos(pitch) / max(abs(math.cos(roll)), 0.5)
        r_cmd = min(max(r_cmd, -self.yaw_rate_max_rad_s), self.yaw_rate_max_rad_s)
        v_ned = np.array([v_cmd * math.cos(chi_cmd), v_cmd * math.sin(chi_cmd), v_down])
        return SetpointCommand(
            v_ned=v_ned, yaw_rate_rad_s=r_cmd, v_cmd_mps=v_cmd, chi_cmd_rad=chi_cmd
        )

    def _odometry_is_finite(self, odometry: Odometry) -> bool:
        values = odometry.v_ned.tolist() + odometry.euler_rad.tolist()
        if self.z_ref_m is not None:
            values.append(float(odometry.p_ned[2]))
        return all(math.isfinite(v) for v in values)
