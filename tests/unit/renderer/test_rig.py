"""Camera rig and pinhole model (pure numpy)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from renderer.errors import RendererError
from renderer.rig import (
    CameraIntrinsics,
    CameraRig,
    camera_pose,
    euler_to_R_ned_body,
    ned_to_camera,
    project_camera_points,
    project_ned_points,
)


def test_imx264_intrinsics_match_design():
    k = CameraIntrinsics()
    assert (k.width_px, k.height_px) == (1224, 1024)
    assert k.fx_px == pytest.approx(1142.4)
    assert np.degrees(k.vertical_fov_rad) == pytest.approx(48.3, abs=0.1)
    assert np.degrees(k.horizontal_fov_rad) == pytest.approx(56.4, abs=0.1)
    assert (k.cx_px, k.cy_px) == (611.5, 511.5)


def test_rig_spans_220_degrees_with_even_offsets():
    rig = CameraRig()
    assert rig.n_cameras == 6
    yaw = np.asarray(rig.yaw_offsets_rad)
    half = 0.5 * rig.intrinsics.horizontal_fov_rad
    span = np.degrees((yaw[-1] + half) - (yaw[0] - half))
    assert span == pytest.approx(220.0, abs=1e-9)
    assert np.allclose(np.diff(yaw), np.diff(yaw)[0])
    assert np.allclose(yaw, -yaw[::-1])  # symmetric about the nose
    assert rig.active_cameras == (2, 3) and rig.rate_hz == 8.0


def test_camera_export_has_camera_model_fields():
    rig = CameraRig()
    cam = rig.camera(3)
    fields = {f.name for f in dataclasses.fields(cam)}
    assert fields == {
        "camera_id",
        "width_px",
        "height_px",
        "fx_px",
        "fy_px",
        "cx_px",
        "cy_px",
        "R_body_cam",
        "t_body_cam_m",
    }
    R = cam.R_body_cam
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    # Camera z (optical axis) yawed right of the nose by the offset, level.
    yaw = rig.yaw_offsets_rad[3]
    assert np.allclose(R[:, 2], [np.cos(yaw), np.sin(yaw), 0.0])
    assert np.allclose(R[:, 1], [0.0, 0.0, 1.0])  # image down = body down
    assert cam.t_body_cam_m[2] > 0.0  # under the ownship


def test_bad_camera_ids_raise_with_allowed_range():
    with pytest.raises(RendererError, match="0..5"):
        CameraRig(active_cameras=(6,))
    with pytest.raises(RendererError, match="0..5"):
        CameraRig().camera(-1)


def test_projection_of_known_points():
    k = CameraIntrinsics()
    p_cam = np.array([[0.0, 0.0, 10.0], [1.0, -2.0, 10.0], [0.0, 0.0, -5.0]])
    uv, z = project_camera_points(k, p_cam)
    assert np.allclose(uv[0], [611.5, 511.5])
    assert np.allclose(uv[1], [611.5 + 114.24, 511.5 - 228.48])
    assert np.all(np.isnan(uv[2])) and z[2] < 0


def test_ned_projection_follows_ownship_attitude():
    rig = CameraRig()
    cam = rig.camera(2)
    p_own = np.array([10.0, -20.0, -50.0])
    euler = np.array([0.1, -0.05, 0.7])
    pose = camera_pose(cam, p_own, euler)
    # A point straight down the optical axis projects to the principal point.
    p = pose.p_ned_m + 80.0 * pose.R_ned_cam[:, 2]
    uv, z = project_ned_points(cam, pose, p)
    assert np.allclose(uv[0], [cam.cx_px, cam.cy_px]) and z[0] == pytest.approx(80.0)
    # Round trip through the body frame.
    R_nb = euler_to_R_ned_body(euler)
    p_body = R_nb.T @ (p - p_own)
    p_cam = cam.R_body_cam.T @ (p_body - cam.t_body_cam_m)
    assert np.allclose(ned_to_camera(pose, p)[0], p_cam)


def test_euler_zyx_convention():
    R = euler_to_R_ned_body(np.array([0.0, 0.0, np.pi / 2]))
    assert np.allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])  # nose East at yaw 90 deg
    R = euler_to_R_ned_body(np.array([0.0, 0.2, 0.0]))
    assert (R @ [1.0, 0.0, 0.0])[2] < 0.0  # nose up at positive pitch


def test_scaled_intrinsics_keep_the_field_of_view():
    k = CameraIntrinsics()
    s = k.scaled(0.25)
    assert (s.width_px, s.height_px) == (306, 256)
    assert s.vertical_fov_rad == pytest.approx(k.vertical_fov_rad)
    assert (s.cx_px, s.cy_px) == ((306 - 1) / 2, (256 - 1) / 2)


def test_camera_rate_must_divide_the_600_hz_tick():
    assert CameraRig(rate_hz=24.0).rate_hz == 24.0
    with pytest.raises(RendererError, match="600"):
        CameraRig(rate_hz=7.0)
    with pytest.raises(RendererError, match="rate_hz"):
        CameraRig(rate_hz=0.0)
