"""Messages of the onboard stack.

``visafe`` is flight software: these hold only what the payload computer sees (camera
frames, odometry, a clock), never the simulator's truth.

Frames: NED at the ownship's local origin; camera x right, y down, z forward (OpenCV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Odometry:
    """Ownship odometry from the autopilot.

    Attributes:
        time_s: time of the sample, s.
        p_ned: (3,) position, m.
        v_ned: (3,) velocity, m/s.
        euler_rad: (3,) roll, pitch, yaw, rad.
        omega_body: (3,) body rates, rad/s.
    """

    time_s: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    euler_rad: np.ndarray
    omega_body: np.ndarray

    @property
    def ground_speed_mps(self) -> float:
        """Horizontal speed, m/s."""
        return math.hypot(float(self.v_ned[0]), float(self.v_ned[1]))

    @property
    def course_rad(self) -> float:
        """Course over ground from North towards East, rad."""
        return math.atan2(float(self.v_ned[1]), float(self.v_ned[0]))


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera on the ownship.

    Attributes:
        camera_id: index in the rig.
        width_px, height_px: image size, px.
        fx_px, fy_px, cx_px, cy_px: intrinsics, px.
        R_body_cam: (3, 3) rotation taking camera-frame vectors to body FRD.
        t_body_cam_m: (3,) camera centre in the body frame, m.
    """

    camera_id: int
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    R_body_cam: np.ndarray
    t_body_cam_m: np.ndarray


@dataclass(frozen=True)
class ImageTrack:
    """An intruder seen by one camera (a detection with an image-level track id).

    Attributes:
        camera_id: camera that saw it.
        time_s: capture time of the frame, s.
        track_id: image-level track id (unique per camera).
        center_px: (2,) u, v of the target centre, px.
        box_wh_px: (2,) box width and height, px.
        confidence: detector confidence in [0, 1].
        range_m: predicted range, m.
    """

    camera_id: int
    time_s: float
    track_id: int
    center_px: np.ndarray
    box_wh_px: np.ndarray
    confidence: float
    range_m: float


@dataclass(frozen=True)
class IntruderEstimate:
    """The fused estimate the CBF needs, horizontal plane (DESIGN.md section 5).

    Attributes:
        track_id: fused 3D track id.
        time_s: time of the estimate, s.
        d_m: horizontal distance ownship -> intruder, m.
        theta_rad: azimuth of the intruder from the ownship, from North towards East, rad.
        d_dot_mps: rate of d, m/s (negative = closing).
        theta_dot_rad_s: rate of theta, rad/s.
        v_int_ne: (2,) intruder ground velocity North, East, m/s.
        chi_int_rad: intruder course, rad.
        dz_m: intruder height above the ownship, m (positive = above).
        confirmed: True once the track is confirmed (the CBF acts on confirmed tracks only).
    """

    track_id: int
    time_s: float
    d_m: float
    theta_rad: float
    d_dot_mps: float
    theta_dot_rad_s: float
    v_int_ne: np.ndarray
    chi_int_rad: float
    dz_m: float = 0.0
    confirmed: bool = True

    @property
    def v_int_mps(self) -> float:
        """Intruder ground speed, m/s."""
        return float(np.hypot(self.v_int_ne[0], self.v_int_ne[1]))
