"""The nominal controller (the paper's PD on the route) and the ownship's actuation box.

The control input is the unicycle's u = [v_dot (m/s^2), chi_dot (rad/s)]: the rate of the
horizontal ground speed and of the course over ground (from North towards East).

Actuation box (platform: ArduCopter hexa, default parameters, measured in
``tests/data/arducopter-sitl-guided/summary.txt``):

- speed change: +-2.5 m/s^2 (WPNAV_ACCEL; the SITL peaks at 2.8 m/s^2 with jerk shaping);
- speed: the lean limit caps level speed at about 10.15 m/s, so at the paper's 10 m/s the
  ownship can slow down but hardly speed up. The speed bounds enter the box as acceleration
  bounds over a horizon ``tau_v_s``: v_dot <= (v_max - v) / tau_v_s, v_dot >= (v_min - v) / tau_v_s;
- course rate: a turn is acceleration-limited, chi_dot ~= a_lat / v. We model it speed
  dependent, |chi_dot| <= min(chi_dot_max, a_lat_max / v), with a_lat_max = 2.83 m/s^2, the
  value that reproduces the measured 16.2 deg/s course rate (linear fit, 20 deg/s commanded
  turn) at 10 m/s; chi_dot_max = 45 deg/s caps it at low speed (and at v -> 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visafe.control.errors import ControlError
from visafe.types import Odometry

_SPEED_FOR_COURSE_MPS = 0.5
"""Below this ground speed the course is taken from the heading (the velocity has none)."""


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi), rad."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def course_of(odometry: Odometry) -> float:
    """Course over ground from the odometry, rad; the heading when nearly hovering."""
    if odometry.ground_speed_mps < _SPEED_FOR_COURSE_MPS:
        return float(odometry.euler_rad[2])
    return odometry.course_rad


@dataclass(frozen=True)
class ActuationLimits:
    """The actuation box of the unicycle input u = [v_dot, chi_dot] (see the module docstring).

    Attributes:
        v_dot_min_mps2: most negative speed rate, m/s^2 (< 0).
        v_dot_max_mps2: largest speed rate, m/s^2 (> 0).
        chi_dot_max_rad_s: cap on |course rate| at any speed, rad/s.
        a_lat_max_mps2: lateral acceleration that limits the course rate, |chi_dot| <= a / v,
            m/s^2; ``math.inf`` makes the course-rate bound the constant chi_dot_max_rad_s.
        v_min_mps: lowest ground speed the filter may command, m/s.
        v_max_mps: highest achievable ground speed, m/s.
        tau_v_s: horizon over which the speed bounds become acceleration bounds, s.
    """

    v_dot_min_mps2: float = -2.5
    v_dot_max_mps2: float = 2.5
    chi_dot_max_rad_s: float = math.radians(45.0)
    a_lat_max_mps2: float = 2.83
    v_min_mps: float = 1.0
    v_max_mps: float = 10.15
    tau_v_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.v_dot_min_mps2 < 0.0 < self.v_dot_max_mps2:
            raise ControlError(
                "ActuationLimits: need v_dot_min_mps2 < 0 < v_dot_max_mps2, got "
                f"{self.v_dot_min_mps2}, {self.v_dot_max_mps2}"
            )
        if not self.chi_dot_max_rad_s > 0.0:
            raise ControlError(
                f"ActuationLimits: chi_dot_max_rad_s must be > 0, got {self.chi_dot_max_rad_s}"
            )
        if not self.a_lat_max_mps2 > 0.0:
            raise ControlError(
                f"ActuationLimits: a_lat_max_mps2 must be > 0, got {self.a_lat_max_mps2}"
            )
        if not 0.0 <= self.v_min_mps < self.v_max_mps:
            raise ControlError(
                "ActuationLimits: need 0 <= v_min_mps < v_max_mps, got "
                f"{self.v_min_mps}, {self.v_max_mps}"
            )
        if not self.tau_v_s > 0.0:
            raise ControlError(f"ActuationLimits: tau_v_s must be > 0, got {self.tau_v_s}")

    def chi_dot_limit(self, v_mps: float) -> float:
        """Largest |course rate| at ground speed v_mps, rad/s."""
        v = max(v_mps, 1e-6)
        return min(self.chi_dot_max_rad_s, self.a_lat_max_mps2 / v)

    def box_scalars(self, v_mps: float) -> tuple[float, float, float]:
        """Return the box at speed v_mps: (v_dot_lo, v_dot_hi, chi_dot_max), [m/s^2, rad/s].

        |chi_dot| <= chi_dot_max. Always non-empty: when the speed lies outside
        [v_min, v_max] the speed-rate interval is the one that brings it back (at most
        v_dot_max / v_dot_min).
        """
        lo = max(self.v_dot_min_mps2, (self.v_min_mps - v_mps) / self.tau_v_s)
        hi = min(self.v_dot_max_mps2, (self.v_max_mps - v_mps) / self.tau_v_s)
        lo = min(lo, self.v_dot_max_mps2)
        hi = max(hi, self.v_dot_min_mps2)
        return lo, hi, self.chi_dot_limit(v_mps)

    def box(self, v_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """Return the box at ground speed v_mps: (u_min (2,), u_max (2,)), [m/s^2, rad/s]."""
        lo, hi, w = self.box_scalars(v_mps)
        return np.array([lo, -w]), np.array([hi, w])


class NominalController:
    """The paper's nominal PD on the route: holds the route's course and speed.

    u_nom = [kp_v e_v + kd_v de_v/dt,  kp_chi e_chi + kd_chi de_chi/dt], clipped to the box,
    with e_v = v_ref - v (m/s) and e_chi = wrap(chi_ref' - chi) (rad). The error rates are
    backward differences between successive calls (zero on the first call after ``reset``).

    With a route point ``p_route_ne`` the course reference bends towards the route line
    (a look-ahead guidance law): chi_ref' = chi_ref - atan(e_ct / lookahead_m), e_ct the
    cross-track distance (positive right of the route, m); without one it is chi_ref.
    """

    def __init__(
        self,
        chi_ref_rad: float,
        v_ref_mps: float,
        limits: ActuationLimits | None = None,
        kp_v: float = 0.8,
        kd_v: float = 0.0,
        kp_chi: float = 1.0,
        kd_chi: float = 0.1,
        p_route_ne: np.ndarray | None = None,
        lookahead_m: float = 100.0,
    ) -> None:
        """Build the controller.

        Args:
            chi_ref_rad: route course from North towards East, rad.
            v_ref_mps: route ground speed, m/s (>= 0).
            limits: actuation box (default: the platform's ActuationLimits()).
            kp_v: speed P gain, 1/s.
            kd_v: speed D gain, dimensionless.
            kp_chi: course P gain, 1/s.
            kd_chi: course D gain, dimensionless.
            p_route_ne: (2,) a point of the route line, m (NED North, East); None = course hold.
            lookahead_m: look-ahead distance of the cross-track law, m (> 0).
        """
        if not (math.isfinite(v_ref_mps) and v_ref_mps >= 0.0):
            raise ControlError(f"NominalController: v_ref_mps must be >= 0, got {v_ref_mps}")
        if not math.isfinite(chi_ref_rad):
            raise ControlError(f"NominalController: chi_ref_rad must be finite, got {chi_ref_rad}")
        for name, gain in (("kp_v", kp_v), ("kd_v", kd_v), ("kp_chi", kp_chi), ("kd_chi", kd_chi)):
            if not (math.isfinite(gain) and gain >= 0.0):
                raise ControlError(f"NominalController: {name} must be >= 0, got {gain}")
        if not lookahead_m > 0.0:
            raise ControlError(f"NominalController: lookahead_m must be > 0, got {lookahead_m}")
        self.chi_ref_rad = float(chi_ref_rad)
        self.v_ref_mps = float(v_ref_mps)
        self.limits = limits if limits is not None else ActuationLimits()
        self.kp_v, self.kd_v, self.kp_chi, self.kd_chi = kp_v, kd_v, kp_chi, kd_chi
        self.p_route_ne = None if p_route_ne is None else np.asarray(p_route_ne, float).copy()
        if self.p_route_ne is not None and self.p_route_ne.shape != (2,):
            raise ControlError(
                f"NominalController: p_route_ne must have shape (2,), got {self.p_route_ne.shape}"
            )
        if self.p_route_ne is not None:
            self._route_n, self._route_e = (float(x) for x in self.p_route_ne)
        self.lookahead_m = float(lookahead_m)
        self._last: tuple[float, float, float] | None = None  # time, e_v, e_chi

    def reset(self) -> None:
        """Forget the previous errors (the D terms restart at zero)."""
        self._last = None

    def course_reference(self, p_ne: np.ndarray) -> float:
        """Course to steer at position p_ne (2,) m (North, East; a (3,) NED works too), rad."""
        if self.p_route_ne is None:
            return self.chi_ref_rad
        c, s = math.cos(self.chi_ref_rad), math.sin(self.chi_ref_rad)
        dn = float(p_ne[0]) - self._route_n
        de = float(p_ne[1]) - self._route_e
        e_ct = -s * dn + c * de  # right of the route > 0
        return self.chi_ref_rad - math.atan(e_ct / self.lookahead_m)

    def command(self, odometry: Odometry) -> np.ndarray:
        """u_nom (2,) = [v_dot m/s^2, chi_dot rad/s], clipped to the box at the current speed."""
        v = odometry.ground_speed_mps
        chi = course_of(odometry)
        e_v = self.v_ref_mps - v
        e_chi = wrap_pi(self.course_reference(odometry.p_ned) - chi)
        de_v = de_chi = 0.0
        t = float(odometry.time_s)
        if self._last is not None and t > self._last[0]:
            dt = t - self._last[0]
            de_v = (e_v - self._last[1]) / dt
            de_chi = wrap_pi(e_chi - self._last[2]) / dt
        self._last = (t, e_v, e_chi)
        lo, hi, w = self.limits.box_scalars(v)
        u_v = min(max(self.kp_v * e_v + self.kd_v * de_v, lo), hi)
        u_chi = min(max(self.kp_chi * e_chi + self.kd_chi * de_chi, -w), w)
        return np.array([u_v, u_chi])
