"""Unprojection of image tracks into the ownship-centred NED frame.

Camera frame: x right, y down, z forward (OpenCV). Body frame: FRD. Euler angles: roll,
pitch, yaw, ZYX, NED -> body FRD, so v_ned = R_ned_body @ v_body with
R_ned_body = Rz(yaw) Ry(pitch) Rx(roll).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from visafe.fusion.states import FusionError, LosMeasurement
from visafe.types import CameraModel, ImageTrack, Odometry

_measurement = LosMeasurement.from_floats


def rotation_ned_body(euler_rad: np.ndarray) -> np.ndarray:
    """R_ned_body (3, 3) from (3,) roll, pitch, yaw (ZYX, NED -> body FRD), rad."""
    roll, pitch, yaw = np.asarray(euler_rad, dtype=float).tolist()
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def azimuth_elevation(v_ned: np.ndarray) -> tuple[float, float]:
    """Azimuth (from North towards East, [-pi, pi)) and elevation (up positive) of (3,) v, rad."""
    n, e, d = float(v_ned[0]), float(v_ned[1]), float(v_ned[2])
    az = math.atan2(e, n)
    if az >= math.pi:
        az -= 2.0 * math.pi
    return az, math.atan2(-d, math.hypot(n, e))


def los_from_angles(azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    """(3,) NED unit line of sight of an azimuth and an elevation, rad."""
    ce = math.cos(elevation_rad)
    return np.array(
        [ce * math.cos(azimuth_rad), ce * math.sin(azimuth_rad), -math.sin(elevation_rad)]
    )


class Unprojector(ABC):
    """Turns one image track into a measurement in the ownship-centred NED frame."""

    @abstractmethod
    def unproject(
        self, image_track: ImageTrack, camera: CameraModel, odometry: Odometry
    ) -> LosMeasurement:
        """Unproject ``image_track`` seen by ``camera`` with the ownship's ``odometry``."""


class PinholeUnprojector(Unprojector):
    """Pinhole unprojection with the detector's range (no lens distortion)."""

    def __init__(self) -> None:
        self._cache_key: tuple[float, ...] | None = None
        self._cache_R = np.eye(3)
        # camera_id -> (camera, (cx, cy, fx, fy), t_body_cam as 3 floats or None,
        #               attitude key, R_ned_cam as 9 floats for that attitude)
        self._cams: dict[int, list] = {}

    def _rotation(self, odometry: Odometry) -> np.ndarray:
        """R_ned_body of ``odometry``, cached for consecutive calls with the same attitude."""
        key = tuple(odometry.euler_rad.tolist())
        if key != self._cache_key:
            self._cache_R = rotation_ned_body(odometry.euler_rad)
            self._cache_key = key
        return self._cache_R

    def _camera(self, camera: CameraModel) -> list:
        """The camera's cached intrinsics and offset (rebuilt if another model has its id)."""
        entry = self._cams.get(camera.camera_id)
        if entry is None or entry[0] is not camera:
            t = tuple(np.asarray(camera.t_body_cam_m, dtype=float).tolist())
            entry = [
                camera,
                (camera.cx_px, camera.cy_px, camera.fx_px, camera.fy_px),
                t if any(v != 0.0 for v in t) else None,
                None,
                [],
            ]
            self._cams[camera.camera_id] = entry
        return entry

    def unproject(
        self, image_track: ImageTrack, camera: CameraModel, odometry: Odometry
    ) -> LosMeasurement:
        """Line of sight, azimuth, elevation, relative position and angle Jacobian.

        The relative position is taken from the ownship's origin (the camera's offset
        t_body_cam_m is added); the range is the detector's range from the camera.
        """
        if image_track.camera_id != camera.camera_id:
            raise FusionError(
                f"image_track.camera_id: {image_track.camera_id}; allowed: {camera.camera_id} "
                "(the camera passed with it)"
            )
        range_m = image_track.range_m
        if not (range_m > 0.0 and math.isfinite(range_m)):
            raise FusionError(f"image_track.range_m: {range_m!r}; allowed: a finite value > 0")
        R_ned_body = self._rotation(odometry)
        entry = self._camera(camera)
        if entry[3] is not self._cache_key:
            # R_ned_cam = R_ned_body R_body_cam, once per camera and attitude.
            entry[4] = (R_ned_body @ camera.R_body_cam).ravel().tolist()
            entry[3] = self._cache_key
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = entry[4]
        cx, cy, fx, fy = entry[1]
        u, v = image_track.center_px.tolist()
        x = (u - cx) / fx
        y = (v - cy) / fy
        # Unnormalised ray n = R_ned_cam [x, y, 1] and the camera's line of sight.
        nn = r00 * x + r01 * y + r02
        ne = r10 * x + r11 * y + r12
        nd = r20 * x + r21 * y + r22
        h2 = nn * nn + ne * ne
        g = h2 + nd * nd
        k = range_m / math.sqrt(g)
        pn, pe, pd = k * nn, k * ne, k * nd
        if entry[2] is not None:
            tn, te, td = (R_ned_body @ camera.t_body_cam_m).tolist()
            pn, pe, pd = pn + tn, pe + te, pd + td
        hp = math.hypot(pn, pe)
        rng = math.sqrt(hp * hp + pd * pd)
        az = math.atan2(pe, pn)
        if az >= math.pi:
            az -= 2.0 * math.pi
        el = math.atan2(-pd, hp)

        # d(az, el)/d(u, v) through n: daz/dn = [-ne, nn, 0] / h^2,
        # del/dn = [nd nn / h, nd ne / h, -h] / g, dn/du = R_ned_cam[:, 0] / fx, etc.
        h = math.sqrt(h2)
        a_n, a_e = -ne / h2, nn / h2
        e_n, e_e, e_d = nd * nn / (h * g), nd * ne / (h * g), -h / g
        return _measurement(
            image_track.camera_id,
            image_track.track_id,
            image_track.time_s,
            (pn / rng, pe / rng, pd / rng),
            az,
            el,
            rng,
            (pn, pe, pd),
            (
                (a_n * r00 + a_e * r10) / fx,
                (a_n * r01 + a_e * r11) / fy,
                (e_n * r00 + e_e * r10 + e_d * r20) / fx,
                (e_n * r01 + e_e * r11 + e_d * r21) / fy,
            ),
            image_track.confidence,
        )
