"""State and description types shared by every airframe.

Frames: local NED at the card's site origin (see :mod:`aircraft.geodesy`), body FRD.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class AircraftState:
    """Truth state of one aircraft at one instant.

    Attributes:
        time_s: simulation time, s.
        p_ned: (3,) position in the site's local NED frame, m.
        v_ned: (3,) ground velocity in NED, m/s.
        euler_rad: (3,) roll, pitch, yaw (ZYX Euler, NED -> body FRD), rad.
        omega_body: (3,) body angular rate p, q, r (FRD), rad/s.
        rotor_speed_rad_s: (n_rotors,) rotor angular speeds, rad/s (empty if none).
    """

    time_s: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    euler_rad: np.ndarray
    omega_body: np.ndarray
    rotor_speed_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def ground_speed_mps(self) -> float:
        """Horizontal ground speed, m/s."""
        return float(np.hypot(self.v_ned[0], self.v_ned[1]))

    @property
    def course_rad(self) -> float:
        """Course over ground from North towards East, rad in (-pi, pi]."""
        return float(np.arctan2(self.v_ned[1], self.v_ned[0]))

    @property
    def altitude_m(self) -> float:
        """Height above the site origin, m (= -p_ned[2])."""
        return float(-self.p_ned[2])


@dataclass(frozen=True)
class AirframeDimensions:
    """Geometry of an airframe, for the renderer and the reaction-time profile.

    Attributes:
        name: airframe id (e.g. "multirotor").
        frontal_diagonal_m: diagonal of the frontal silhouette l, m (d_max = 163.2 l).
        span_m: tip-to-tip width, m.
        length_m: nose-to-tail length, m.
        height_m: overall height, m.
        rotor_positions_body_m: (n_rotors, 3) rotor hub positions, body FRD, m.
        rotor_radius_m: propeller radius, m.
        rotor_spin_dir: (n_rotors,) +1 for clockwise seen from above, -1 otherwise.
        mass_kg: take-off mass, kg.
    """

    name: str
    frontal_diagonal_m: float
    span_m: float
    length_m: float
    height_m: float
    rotor_positions_body_m: np.ndarray
    rotor_radius_m: float
    rotor_spin_dir: np.ndarray
    mass_kg: float

    @property
    def reliable_detection_range_m(self) -> float:
        """Range of 95 % probability of track from the paper, d_max = 163.2 l, m."""
        return 163.2 * self.frontal_diagonal_m
