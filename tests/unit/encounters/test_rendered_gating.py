"""The rendered pipeline's view gating: which cameras may see an intruder (no VTK needed)."""

from __future__ import annotations

import math

import numpy as np

from encounters.core.perception.rendered import VIEW_MARGIN_RAD, camera_may_see
from encounters.core.perception.rig import rig_cameras
from renderer.rig import CameraRig
from visafe.fusion.unprojection import rotation_ned_body

RIG = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
LEVEL = rotation_ned_body(np.zeros(3))
STILL = np.zeros(3)


def _axis_ned(camera_id: int) -> np.ndarray:
    return LEVEL @ RIG[camera_id].R_body_cam @ np.array([0.0, 0.0, 1.0])


def _at_angle(camera_id: int, off_rad: float, r: float = 300.0) -> np.ndarray:
    """A point r m away, off_rad to the right of the camera's axis (in its image's x)."""
    c = RIG[camera_id]
    d_cam = np.array([math.sin(off_rad), 0.0, math.cos(off_rad)])
    return LEVEL @ c.R_body_cam @ (r * d_cam)


def test_axis_inside_behind_outside() -> None:
    for cid in (2, 3):
        assert camera_may_see(RIG[cid], LEVEL, 0.0, 300.0 * _axis_ned(cid), STILL, 0.9, 0.125)
        assert not camera_may_see(RIG[cid], LEVEL, 0.0, -300.0 * _axis_ned(cid), STILL, 0.9, 0.125)
    c = RIG[2]
    half_w = math.atan(max(c.cx_px, c.width_px - c.cx_px) / c.fx_px)
    # Just outside the image but inside the margin: still rendered; far outside: not.
    assert camera_may_see(c, LEVEL, 0.0, _at_angle(2, half_w + 0.5 * VIEW_MARGIN_RAD), STILL, 0.9, 0.125)
    assert not camera_may_see(c, LEVEL, 0.0, _at_angle(2, half_w + 2.0 * VIEW_MARGIN_RAD), STILL, 0.9, 0.125)


def test_margin_grows_with_angular_motion() -> None:
    c = RIG[2]
    half_w = math.atan(max(c.cx_px, c.width_px - c.cx_px) / c.fx_px)
    p = _at_angle(2, half_w + 2.0 * VIEW_MARGIN_RAD)
    # The ownship turning at 30 deg/s sweeps 9.4 deg in 2.5 frames at 8 Hz.
    assert camera_may_see(c, LEVEL, math.radians(30.0), p, STILL, 0.9, 0.125)
    # A crossing intruder: 20 m/s across at 300 m is 3.8 deg/s, 1.2 deg in 2.5 frames: not enough.
    v = np.cross(_axis_ned(2), [0.0, 0.0, 1.0]) * 20.0
    assert not camera_may_see(c, LEVEL, 0.0, p, v, 0.9, 0.125)
    assert camera_may_see(c, LEVEL, 0.0, p, 4 * v, 0.9, 0.125)
    # Inside the intruder (r below its radius): always.
    assert camera_may_see(c, LEVEL, 0.0, -0.1 * _axis_ned(2), STILL, 0.9, 0.125)
