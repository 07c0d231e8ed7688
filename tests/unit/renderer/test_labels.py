"""Ground-truth labels (pure numpy)."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.labels import IntruderGeometry, compute_labels
from renderer.rig import CameraRig, camera_pose

L = 1.76
CUBE = np.array([[x, y, z] for x in (-0.8, 0.8) for y in (-0.8, 0.8) for z in (-0.35, 0.35)])


def _geo(p, platform="multirotor"):
    return IntruderGeometry(platform, np.asarray(p, float), np.zeros(3), L, CUBE)


def _setup():
    rig = CameraRig()
    cam = rig.camera(3)
    pose = camera_pose(cam, np.array([0.0, 0.0, -50.0]), np.zeros(3))
    return cam, pose


def test_target_ahead_is_visible_with_consistent_box():
    cam, pose = _setup()
    fwd = pose.R_ned_cam[:, 2]
    p = pose.p_ned_m + 200.0 * fwd
    (lab,) = compute_labels(cam, pose, [_geo(p)], 1.0, 8000.0)
    assert lab.visible and lab.in_frame and lab.center_in_frame and not lab.occluded
    assert np.allclose(lab.center_px, [cam.cx_px, cam.cy_px])
    assert lab.range_m == pytest.approx(200.0)
    assert lab.size_px == pytest.approx(1142.4 * L / 200.0)
    u0, v0, u1, v1 = lab.box_px
    assert u0 < lab.center_px[0] < u1 and v0 < lab.center_px[1] < v1


def test_behind_camera_is_not_visible():
    cam, pose = _setup()
    p = pose.p_ned_m - 100.0 * pose.R_ned_cam[:, 2]
    (lab,) = compute_labels(cam, pose, [_geo(p)], 1.0, 8000.0)
    assert not lab.in_front and not lab.visible and not lab.in_frame
    assert np.all(np.isnan(lab.center_px)) and np.all(np.isnan(lab.box_px))


def test_beyond_far_plane_is_not_visible():
    cam, pose = _setup()
    p = pose.p_ned_m + 9000.0 * pose.R_ned_cam[:, 2]
    (lab,) = compute_labels(cam, pose, [_geo(p)], 1.0, 8000.0)
    assert lab.in_front and lab.beyond_far and not lab.visible and not lab.in_frame


def test_outside_field_of_view_is_not_in_frame():
    cam, pose = _setup()
    side = pose.R_ned_cam @ np.array([np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))])
    (lab,) = compute_labels(cam, pose, [_geo(pose.p_ned_m + 100.0 * side)], 1.0, 8000.0)
    assert lab.in_front and not lab.in_frame and not lab.visible


def test_nearer_intruder_occludes_farther_one():
    cam, pose = _setup()
    fwd = pose.R_ned_cam[:, 2]
    near = _geo(pose.p_ned_m + 100.0 * fwd)
    far = _geo(pose.p_ned_m + 300.0 * fwd + np.array([0.0, 0.0, 0.3]))
    lab_near, lab_far = compute_labels(cam, pose, [near, far], 1.0, 8000.0)
    assert lab_far.occluded and not lab_far.visible
    assert not lab_near.occluded and lab_near.visible


def test_below_ground_is_occluded():
    cam, pose = _setup()
    p = pose.p_ned_m + np.array([0.0, 0.0, 0.0]) + 300.0 * pose.R_ned_cam[:, 2]
    p[2] = 5.0  # 5 m below the ground (D = 0)
    (lab,) = compute_labels(cam, pose, [_geo(p)], 1.0, 8000.0)
    assert lab.occluded and not lab.visible


def test_horizon_flag_follows_line_of_sight_elevation():
    cam, pose = _setup()
    fwd = pose.R_ned_cam[:, 2]
    above = _geo(pose.p_ned_m + 300.0 * fwd + np.array([0.0, 0.0, -10.0]))
    below = _geo(pose.p_ned_m + 300.0 * fwd + np.array([0.0, 0.0, 10.0]))
    la, lb = compute_labels(cam, pose, [above, below], 1.0, 8000.0)
    assert la.above_horizon and la.elevation_rad == pytest.approx(np.arctan2(10.0, 300.0))
    assert not lb.above_horizon and lb.elevation_rad < 0.0


def test_partly_out_of_frame_box_is_clipped():
    cam, pose = _setup()
    k = cam.intrinsics
    # Put the centre exactly on the right edge of the image at 20 m.
    x = (k.width_px - 0.5 - k.cx_px) / k.fx_px * 20.0
    p = pose.p_ned_m + pose.R_ned_cam @ np.array([x, 0.0, 20.0])
    (lab,) = compute_labels(cam, pose, [_geo(p)], 1.0, 8000.0)
    assert lab.in_frame and lab.box_px[2] == pytest.approx(k.width_px - 0.5)
    assert lab.box_unclipped_px[2] > k.width_px


def test_tree_line_occludes_a_low_target_but_not_a_high_one():
    from renderer.textures import TreeWalls

    cam, pose = _setup()  # camera 50 m up, looking along its axis
    fwd = pose.R_ned_cam[:, 2]
    target_low = pose.p_ned_m + 300.0 * fwd
    target_low[2] = -5.0  # 5 m above the ground, 15 m behind a 15 m high tree line
    n_wall = target_low[0] - 15.0
    walls = TreeWalls(np.array([[n_wall, -1000.0]]), np.array([[n_wall, 1000.0]]), np.array([15.0]))
    target_high = target_low.copy()
    target_high[2] = -60.0
    lo, hi = compute_labels(
        cam, pose, [_geo(target_low), _geo(target_high)], 1.0, 8000.0, walls=walls
    )
    assert lo.occluded and not lo.visible
    assert not hi.occluded and hi.visible
