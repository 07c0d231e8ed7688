"""Coasting a confirmed track while its predicted position is outside every camera's view.

A vision tracker loses an intruder for two different reasons: the detector misses it while it
is in view (the ordinary deletion rules of :mod:`visafe.fusion.deleter` handle that: a short
coast, then deletion), or the intruder has left every camera's field of view (the forward
rig of a multirotor loses an intruder it is overtaking 3-11 s before the closest approach).
In the second case no measurement can come, so deleting the track after the ordinary
timeout throws away a threat the avoidance still has to keep clear of. The field's answer
(track maintenance with coasting through known coverage gaps, e.g. Blackman and Popoli,
"Design and analysis of modern tracking systems", 1999, ch. 14; Stone Soup's deleters are
the same roles) is to keep such a track on a prediction for a bounded time and then drop it.

This module does that for :class:`~visafe.fusion.tracker.MultiViewTracker`:

- **Anchor.** At each fusion step where a confirmed track has a new measurement, its
  estimate is turned into a world state: the intruder's NED position (the ownship's position
  plus the line of sight times the range, its height from the elevation) and its horizontal
  ground velocity (:func:`~visafe.fusion.tracker.horizontal_estimate`'s v_int). Intruders
  fly straight: the prediction is constant velocity in the *world* frame (an angle-and-range
  filter predicted at constant angular rate and range rate, as during short gaps, is wrong
  over seconds near the closest approach: its range would run to zero while the true range
  passes through its minimum).
- **Coasting.** A confirmed track with no measurement since its anchor whose predicted
  position lies outside every camera's field of view (behind the image plane or off the
  image, :func:`in_any_view`) coasts: its estimate is the anchor predicted to the fusion
  step, seen from the ownship's position and velocity now, and the ordinary deleters do not
  judge it (not by age, not by its angle covariance, not as a duplicate).
- **Deletion.** A coasting track is deleted once its last measurement is older than
  ``coast_s``. A track whose prediction is back in view is judged by the ordinary deleters
  again (so, not being seen where it should be, it goes at their timeout).

The coasted estimate carries no covariance of its own (the CBF's estimate has none): the
position error of a constant-velocity prediction grows like sigma_v t, which is why the
coast is bounded; the safety filter's margin (``cbf.margin_m``) is what covers it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np

from visafe.fusion.states import FusionError
from visafe.types import CameraModel, Odometry


class CoastAnchor(NamedTuple):
    """A confirmed track's world state at its last measured fusion step.

    Attributes:
        last_update_s: the track's last measurement time when the anchor was taken, s.
        time_s: time of the anchor (the fusion step), s.
        p_ned: (3,) intruder position, NED, m (as three floats).
        v_ne: (2,) intruder horizontal ground velocity North, East, m/s (two floats).
    """

    last_update_s: float
    time_s: float
    p_ned: tuple[float, float, float]
    v_ne: tuple[float, float]


def _rotation_ned_body(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """R_ned_body as 9 row-major floats (ZYX, NED -> body FRD), rad."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr)


def in_any_view(
    cameras: Iterable[CameraModel], p_rel_ned: Sequence[float], euler_rad: Sequence[float]
) -> bool:
    """Whether the point p_rel_ned (3,) (NED, m, from the ownship) projects into some image.

    In view: in front of the camera (z_cam > 0) and inside the image, 0 <= u < width and
    0 <= v < height (pinhole, no distortion), with the ownship's attitude euler_rad (3,)
    (roll, pitch, yaw, rad) and each camera's mounting (R_body_cam, t_body_cam_m).
    """
    r = _rotation_ned_body(float(euler_rad[0]), float(euler_rad[1]), float(euler_rad[2]))
    pn, pe, pd = (float(x) for x in p_rel_ned)
    # body FRD = R_ned_body^T p
    bx = r[0] * pn + r[3] * pe + r[6] * pd
    by = r[1] * pn + r[4] * pe + r[7] * pd
    bz = r[2] * pn + r[5] * pe + r[8] * pd
    for cam in cameras:
        t = cam.t_body_cam_m
        qx, qy, qz = bx - float(t[0]), by - float(t[1]), bz - float(t[2])
        rc = cam.R_body_cam  # camera -> body; body -> camera is its transpose
        x = float(rc[0, 0]) * qx + float(rc[1, 0]) * qy + float(rc[2, 0]) * qz
        y = float(rc[0, 1]) * qx + float(rc[1, 1]) * qy + float(rc[2, 1]) * qz
        z = float(rc[0, 2]) * qx + float(rc[1, 2]) * qy + float(rc[2, 2]) * qz
        if z <= 0.0:
            continue
        u = cam.fx_px * x / z + cam.cx_px
        v = cam.fy_px * y / z + cam.cy_px
        if 0.0 <= u < cam.width_px and 0.0 <= v < cam.height_px:
            return True
    return False


class OutOfViewCoaster:
    """Keeps confirmed tracks on a world constant-velocity prediction while out of view.

    Args:
        cameras: the rig's cameras (the fields of view that decide "out of view").
        coast_s: longest time since a coasting track's last measurement, s (> 0).
    """

    def __init__(self, cameras: Sequence[CameraModel], coast_s: float) -> None:
        if not (math.isfinite(coast_s) and coast_s > 0.0):
            raise FusionError(f"coast_s: {coast_s!r}; allowed: a finite value > 0")
        self.coast_s = float(coast_s)
        self._cameras = tuple(cameras)
        self._anchors: dict[int, CoastAnchor] = {}

    def reset(self) -> None:
        """Forget every anchor."""
        self._anchors.clear()

    def forget(self, track_id: int) -> None:
        """Drop a deleted track's anchor."""
        self._anchors.pop(track_id, None)

    def anchor(self, track_id: int) -> CoastAnchor | None:
        """The track's anchor (None before its first confirmed, measured step)."""
        return self._anchors.get(track_id)

    def set_anchor(
        self,
        track_id: int,
        last_update_s: float,
        time_s: float,
        odometry: Odometry,
        d_m: float,
        theta_rad: float,
        dz_m: float,
        v_int_ne: tuple[float, float],
    ) -> None:
        """Anchor a track at time_s from its horizontal estimate (d m, theta rad, dz m, v_int)."""
        pn, pe, pd = odometry.p_ned.tolist()
        p = (pn + d_m * math.cos(theta_rad), pe + d_m * math.sin(theta_rad), pd - dz_m)
        self._anchors[track_id] = CoastAnchor(last_update_s, time_s, p, v_int_ne)

    def predict(self, track_id: int, time_s: float) -> tuple[float, float, float] | None:
        """The anchored intruder's NED position (3 floats, m) at time_s, or None unanchored."""
        a = self._anchors.get(track_id)
        if a is None:
            return None
        dt = time_s - a.time_s
        return (a.p_ned[0] + a.v_ne[0] * dt, a.p_ned[1] + a.v_ne[1] * dt, a.p_ned[2])

    def out_of_view(self, track_id: int, odometry: Odometry, time_s: float) -> bool:
        """Whether the anchored prediction at time_s is outside every camera's view."""
        p = self.predict(track_id, time_s)
        if p is None:
            return False
        own = odometry.p_ned.tolist()
        rel = (p[0] - own[0], p[1] - own[1], p[2] - own[2])
        return not in_any_view(self._cameras, rel, odometry.euler_rad.tolist())

    def estimate_fields(
        self, track_id: int, odometry: Odometry, time_s: float
    ) -> dict[str, object]:
        """The coasted track's estimate fields at time_s (as IntruderEstimate's, confirmed).

        d, theta from the predicted position relative to the ownship now; d_dot, theta_dot
        from the intruder's velocity relative to the ownship's horizontal velocity now.
        """
        a = self._anchors[track_id]
        p = self.predict(track_id, time_s)
        assert p is not None
        own = odometry.p_ned.tolist()
        vn_own, ve_own = odometry.v_ned[:2].tolist()
        rn, re = p[0] - own[0], p[1] - own[1]
        d = math.hypot(rn, re)
        th = math.atan2(re, rn)
        wn, we = a.v_ne[0] - vn_own, a.v_ne[1] - ve_own
        if d > 0.0:
            d_dot = (rn * wn + re * we) / d
            th_dot = (rn * we - re * wn) / (d * d)
        else:
            d_dot = th_dot = 0.0
        return {
            "track_id": track_id,
            "time_s": time_s,
            "d_m": d,
            "theta_rad": th,
            "d_dot_mps": d_dot,
            "theta_dot_rad_s": th_dot,
            "v_int_ne": np.array(a.v_ne),
            "chi_int_rad": math.atan2(a.v_ne[1], a.v_ne[0]),
            "dz_m": own[2] - p[2],
            "confirmed": True,
        }
