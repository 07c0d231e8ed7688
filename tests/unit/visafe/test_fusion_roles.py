"""Unit tests of the fusion's roles: unprojection, predictors, updaters, associator,
initiator, deleters, the horizontal estimate and the tracker's input handling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visafe.fusion import FusionError, FusionNoise, GaussianState, MultiViewTracker
from visafe.fusion.associator import AngularGatingAssociator
from visafe.fusion.deleter import (
    CompositeDeleter,
    CovarianceDeleter,
    DuplicateDeleter,
    UpdateTimeDeleter,
)
from visafe.fusion.initiator import MOfNInitiator
from visafe.fusion.predictor import AnglePredictor, RangePredictor
from visafe.fusion.tracker import horizontal_estimate
from visafe.fusion.unprojection import (
    PinholeUnprojector,
    azimuth_elevation,
    los_from_angles,
    rotation_ned_body,
)
from visafe.fusion.updater import AngleUpdater, LogRangeUpdater
from visafe.types import CameraModel, ImageTrack, Odometry

F_PX = 1142.4
R_BODY_CAM_FWD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def camera(camera_id: int = 0, yaw_deg: float = 0.0, t=(0.0, 0.0, 0.0)) -> CameraModel:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return CameraModel(
        camera_id, 1224, 1024, F_PX, F_PX, 612.0, 512.0, Rz @ R_BODY_CAM_FWD, np.array(t, float)
    )


def odometry(t: float = 0.0, euler=(0.0, 0.0, 0.0), v=(10.0, 0.0, 0.0)) -> Odometry:
    return Odometry(t, np.zeros(3), np.array(v, float), np.array(euler, float), np.zeros(3))


def project(cam: CameraModel, odo: Odometry, p_rel_ned: np.ndarray) -> tuple[np.ndarray, float]:
    """Pixel and camera range of a relative NED point (independent of the unprojector)."""
    R_ned_body = rotation_ned_body(odo.euler_rad)
    p_cam = cam.R_body_cam.T @ (R_ned_body.T @ p_rel_ned - cam.t_body_cam_m)
    uv = np.array(
        [cam.fx_px * p_cam[0] / p_cam[2] + cam.cx_px, cam.fy_px * p_cam[1] / p_cam[2] + cam.cy_px]
    )
    return uv, float(np.linalg.norm(p_cam))


def image_track(cam_id: int, t: float, tid: int, uv, rng_m: float) -> ImageTrack:
    return ImageTrack(cam_id, t, tid, np.asarray(uv, float), np.array([5.0, 5.0]), 0.9, rng_m)


# --- unprojection -------------------------------------------------------------------


def test_rotation_ned_body_is_zyx() -> None:
    R = rotation_ned_body(np.array([0.0, 0.0, math.pi / 2]))
    assert np.allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])  # nose East at yaw 90 deg
    R = rotation_ned_body(np.array([0.0, math.radians(30.0), 0.0]))
    assert np.allclose(R @ [1.0, 0.0, 0.0], [math.cos(0.5236), 0.0, -math.sin(0.5236)], atol=1e-4)
    R = rotation_ned_body(np.array([0.3, -0.2, 2.5]))
    assert np.allclose(R.T @ R, np.eye(3)) and math.isclose(np.linalg.det(R), 1.0)


def test_angles_roundtrip_and_wrap() -> None:
    for az, el in [(0.3, 0.1), (-3.1, -0.2), (math.pi - 1e-9, 0.0)]:
        a, e = azimuth_elevation(los_from_angles(az, el))
        assert math.isclose(math.remainder(a - az, 2 * math.pi), 0.0, abs_tol=1e-12)
        assert math.isclose(e, el, abs_tol=1e-12)
        assert -math.pi <= a < math.pi


@pytest.mark.parametrize("euler", [(0.0, 0.0, 0.0), (0.1, -0.25, 2.0), (-0.3, 0.4, -3.0)])
def test_unprojection_inverts_projection(euler) -> None:
    cam = camera(3, yaw_deg=16.4, t=(0.2, -0.1, 0.3))
    odo = odometry(euler=euler)
    R_ned_body = rotation_ned_body(odo.euler_rad)
    # A point 5 deg right of and 2 deg below the camera's axis, 180 m away.
    d_cam = np.array([math.tan(math.radians(5.0)), math.tan(math.radians(2.0)), 1.0])
    p_rel = R_ned_body @ (
        cam.R_body_cam @ (180.0 * d_cam / np.linalg.norm(d_cam)) + cam.t_body_cam_m
    )
    uv, r_cam = project(cam, odo, p_rel)
    m = PinholeUnprojector().unproject(image_track(3, 1.0, 7, uv, r_cam), cam, odo)
    assert np.allclose(m.p_rel_ned, p_rel, atol=1e-9)
    assert math.isclose(m.range_m, float(np.linalg.norm(p_rel)), rel_tol=1e-12)
    az, el = azimuth_elevation(p_rel)
    assert math.isclose(m.azimuth_rad, az, abs_tol=1e-12)
    assert math.isclose(m.elevation_rad, el, abs_tol=1e-12)
    assert (m.camera_id, m.image_track_id, m.time_s) == (3, 7, 1.0)


def test_angle_jacobian_matches_finite_differences() -> None:
    cam = camera(0, yaw_deg=-49.1)
    odo = odometry(euler=(0.2, 0.1, 1.0))
    unp = PinholeUnprojector()
    uv = np.array([800.0, 300.0])
    m0 = unp.unproject(image_track(0, 0.0, 1, uv, 200.0), cam, odo)
    h = 1e-3
    J = np.zeros((2, 2))
    for j in range(2):
        duv = np.zeros(2)
        duv[j] = h
        mp = unp.unproject(image_track(0, 0.0, 1, uv + duv, 200.0), cam, odo)
        mm = unp.unproject(image_track(0, 0.0, 1, uv - duv, 200.0), cam, odo)
        J[0, j] = math.remainder(mp.azimuth_rad - mm.azimuth_rad, 2 * math.pi) / (2 * h)
        J[1, j] = (mp.elevation_rad - mm.elevation_rad) / (2 * h)
    assert np.allclose(m0.J_angles_px, J, rtol=1e-5, atol=1e-10)
    # About 1 / f rad per px near the image centre of a level camera.
    mc = unp.unproject(image_track(0, 0.0, 1, (612.0, 512.0), 200.0), camera(0), odometry())
    assert np.allclose(np.abs(mc.J_angles_px), np.eye(2) / F_PX, rtol=1e-9, atol=1e-12)


def test_unprojection_rejects_bad_input() -> None:
    cam = camera(1)
    with pytest.raises(FusionError, match="camera_id"):
        PinholeUnprojector().unproject(image_track(2, 0.0, 1, (600, 500), 100.0), cam, odometry())
    with pytest.raises(FusionError, match="range_m"):
        PinholeUnprojector().unproject(image_track(1, 0.0, 1, (600, 500), -1.0), cam, odometry())


# --- predictors and updaters ----------------------------------------------------------


def test_constant_velocity_prediction() -> None:
    pred = AnglePredictor(1e-4)
    prior = GaussianState(np.array([0.1, -0.05, 0.02, 0.01]), np.eye(4) * 1e-6, 1.0)
    post = pred.predict(prior, 1.5)
    assert np.allclose(post.x, [0.11, -0.045, 0.02, 0.01])
    assert post.time_s == 1.5
    assert np.all(np.linalg.eigvalsh(post.P) > 0) and post.P[0, 0] > prior.P[0, 0]
    assert pred.predict(prior, 0.5) is prior  # no backwards prediction
    # The azimuth wraps.
    wrap = pred.predict(GaussianState(np.array([3.1, 0, 0.2, 0]), np.eye(4), 0.0), 1.0)
    assert math.isclose(wrap.x[0], 3.3 - 2 * math.pi, abs_tol=1e-12)
    # The range stays positive.
    r = RangePredictor(2.0).predict(GaussianState(np.array([5.0, -20.0]), np.eye(2), 0.0), 1.0)
    assert r.x[0] >= 1.0


def test_process_noise_is_white_acceleration() -> None:
    dt, q = 0.2, 3.0
    Q = RangePredictor(q).process_noise(dt)
    assert np.allclose(Q, q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]))


def test_angle_filter_is_consistent() -> None:
    """Monte Carlo on a true constant-rate target: mean NEES near 4 (state dim) and mean
    NIS near 2 (measurement dim) when the filter's noise is the truth's."""
    rng = np.random.default_rng(1)
    sigma = 1e-3
    J = np.eye(2) / F_PX
    upd = AngleUpdater(sigma_angle_px=sigma * F_PX)
    pred = AnglePredictor(1e-12)  # the truth has no process noise
    nees, nis = [], []
    from visafe.fusion.states import LosMeasurement

    for _ in range(40):
        x_true = np.array([2.0, 0.05, 0.03, -0.01])
        est = GaussianState(
            x_true + rng.normal(0, [sigma, sigma, 0.02, 0.02]),
            np.diag([sigma**2] * 2 + [0.02**2] * 2),
            0.0,
        )
        for k in range(1, 60):
            t = k / 16
            truth = x_true + np.array([x_true[2], x_true[3], 0, 0]) * t
            z = truth[:2] + rng.normal(0, sigma, 2)
            m = LosMeasurement(
                0,
                1,
                t,
                los_from_angles(z[0], z[1]),
                float(z[0]),
                float(z[1]),
                100.0,
                np.zeros(3),
                J,
                1.0,
            )
            p = pred.predict(est, t)
            nis.append(upd.normalised_innovation(p, m))
            est = upd.update(p, m)
        err = est.x - truth
        err[0] = math.remainder(err[0], 2 * math.pi)
        nees.append(float(err @ np.linalg.solve(est.P, err)))
    assert 2.5 < np.mean(nees) < 6.0
    assert 1.7 < np.mean(nis) < 2.3


def test_angle_update_wraps_azimuth_innovation() -> None:
    from visafe.fusion.states import LosMeasurement

    upd = AngleUpdater(1.0)
    prior = GaussianState(np.array([math.pi - 0.001, 0.0, 0.0, 0.0]), np.eye(4) * 1e-4, 0.0)
    z_az = -math.pi + 0.001  # 0.002 rad away across the wrap
    J = np.eye(2) / F_PX
    m = LosMeasurement(0, 1, 0.0, los_from_angles(z_az, 0.0), z_az, 0.0, 100.0, np.zeros(3), J, 1.0)
    assert upd.normalised_innovation(prior, m) < 1.0
    post = upd.update(prior, m)
    assert abs(math.remainder(post.x[0] - math.pi, 2 * math.pi)) < 0.0011


def test_log_range_filter_converges_to_the_median() -> None:
    from visafe.fusion.states import LosMeasurement

    rng = np.random.default_rng(2)
    upd = LogRangeUpdater(0.1)
    pred = RangePredictor(1e-3)
    est = GaussianState(np.array([300.0, 0.0]), np.diag([60.0**2, 5.0**2]), 0.0)
    J = np.eye(2)
    for k in range(1, 400):
        t = k / 16
        r_true = 250.0 - 5.0 * t
        r_meas = r_true * math.exp(0.1 * rng.standard_normal())
        m = LosMeasurement(0, 1, t, np.array([1.0, 0, 0]), 0.0, 0.0, r_meas, np.zeros(3), J, 1.0)
        est = upd.update(pred.predict(est, t), m)
    assert abs(est.x[0] - r_true) < 0.03 * r_true
    assert abs(est.x[1] + 5.0) < 1.0


# --- associator, initiator, deleter ---------------------------------------------------


def _measurement(az: float, t: float, cam: int = 0, tid: int = 1, el: float = 0.0, r=200.0):
    from visafe.fusion.states import LosMeasurement

    return LosMeasurement(
        cam,
        tid,
        t,
        los_from_angles(az, el),
        az,
        el,
        r,
        r * los_from_angles(az, el),
        np.eye(2) / F_PX,
        0.9,
    )


def test_initiator_m_of_n() -> None:
    ini = MOfNInitiator(FusionNoise(), m_hits=4, n_frames=6, frame_period_s=0.125)
    tr = ini.initiate(_measurement(0.2, 0.0), track_id=5)
    assert tr.track_id == 5 and not tr.confirmed
    assert np.allclose(tr.angle.x, [0.2, 0.0, 0.0, 0.0]) and tr.range.x[0] == 200.0
    ini.record_hit(tr, 0.125)
    ini.record_hit(tr, 0.125)  # a second camera, same frame: one hit
    ini.record_hit(tr, 0.25)
    assert not tr.confirmed
    ini.record_hit(tr, 0.375)
    assert tr.confirmed
    sparse = ini.initiate(_measurement(0.2, 0.0), track_id=6)
    for t in (0.5, 1.0, 1.5, 2.0, 2.5):  # one hit every 4 frames
        ini.record_hit(sparse, t)
    assert not sparse.confirmed
    with pytest.raises(FusionError, match="m_hits"):
        MOfNInitiator(FusionNoise(), m_hits=7, n_frames=6)


def test_associator_gates_and_prefers_nearest() -> None:
    pred = AnglePredictor(1e-4)
    ini = MOfNInitiator(FusionNoise())
    asc = AngularGatingAssociator(pred, sigma_angle_rad=1.0 / F_PX)
    a = ini.initiate(_measurement(0.00, 0.0, tid=1), 1)
    b = ini.initiate(_measurement(0.03, 0.0, tid=2), 2)
    hyp = asc.associate([a, b], _measurement(0.025, 0.125, cam=1, tid=9))
    assert hyp is not None and hyp.track is b
    assert math.isclose(hyp.distance_rad, 0.005, rel_tol=1e-6)
    assert asc.associate([a, b], _measurement(0.5, 0.125, cam=1, tid=9)) is None
    # A camera's frame feeds a track once.
    a.last_frame_by_camera[1] = 0.125
    b.last_frame_by_camera[1] = 0.125
    assert asc.associate([a, b], _measurement(0.025, 0.125, cam=1, tid=10)) is None


def test_associator_follows_image_track_links() -> None:
    pred = AnglePredictor(1e-4)
    ini = MOfNInitiator(FusionNoise())
    asc = AngularGatingAssociator(pred, sigma_angle_rad=1.0 / F_PX)
    a = ini.initiate(_measurement(0.00, 0.0, tid=1), 1)
    b = ini.initiate(_measurement(0.04, 0.0, tid=2), 2)
    m = _measurement(0.025, 0.125, cam=0, tid=1)  # nearer b, but image track 1 belongs to a
    asc.link(_measurement(0.0, 0.0, tid=1), a)
    hyp = asc.associate([a, b], m)
    assert hyp is not None and hyp.track is a
    asc.forget(a)
    hyp = asc.associate([a, b], m)
    assert hyp is not None and hyp.track is b


def test_deleters() -> None:
    ini = MOfNInitiator(FusionNoise())
    tent = ini.initiate(_measurement(0.0, 0.0), 1)
    conf = ini.initiate(_measurement(0.5, 0.0), 2)
    conf.confirmed = True
    d = UpdateTimeDeleter(tentative_timeout_s=0.5, confirmed_timeout_s=2.0)
    assert d.delete_tracks([tent, conf], 0.4) == []
    assert d.delete_tracks([tent, conf], 1.0) == [tent]
    assert d.delete_tracks([tent, conf], 2.5) == [tent, conf]
    cov = CovarianceDeleter(AnglePredictor(1e-4), max_sigma_rad=math.radians(3.0))
    assert cov.delete_tracks([conf], 0.1) == []
    assert cov.delete_tracks([conf], 2.0) == [conf]  # rate sigma 0.1 rad/s x 2 s > 3 deg
    loose = CovarianceDeleter(AnglePredictor(1e-4), max_sigma_rad=math.radians(10.0))
    both = CompositeDeleter([d, loose])
    assert both.delete_tracks([tent, conf], 1.0) == [tent]  # by time
    assert both.delete_tracks([conf], 1.9) == [conf]  # by covariance (0.19 rad > 10 deg)


def test_duplicate_deleter_keeps_the_better_track() -> None:
    ini = MOfNInitiator(FusionNoise())
    old = ini.initiate(_measurement(0.100, 0.0, r=200.0), 1)
    old.n_updates, old.confirmed = 40, True
    dup = ini.initiate(_measurement(0.103, 0.0, r=215.0), 2)  # 0.17 deg, 7 % away
    far = ini.initiate(_measurement(0.100, 0.0, r=400.0), 3)  # same bearing, twice the range
    other = ini.initiate(_measurement(0.200, 0.0, r=200.0), 4)
    d = DuplicateDeleter(AnglePredictor(1e-4))
    assert d.delete_tracks([old, dup, far, other], 0.0) == [dup]
    assert d.delete_tracks([old], 0.0) == []


# --- the horizontal estimate -----------------------------------------------------------


def test_horizontal_estimate_matches_finite_differences() -> None:
    """theta, d, their rates and v_int against the truth of two straight trajectories."""
    p_own0, v_own = np.array([10.0, -5.0, -100.0]), np.array([3.0, 9.0, 0.0])
    p_int0, v_int = np.array([120.0, 80.0, -112.0]), np.array([-6.0, 8.0, 1.0])

    def rel(t: float) -> np.ndarray:
        return (p_int0 + v_int * t) - (p_own0 + v_own * t)

    p, v_rel = rel(0.0), v_int - v_own
    r = float(np.linalg.norm(p))
    az, el = azimuth_elevation(p)
    h = 1e-6
    az_dot = math.remainder(
        azimuth_elevation(rel(h))[0] - azimuth_elevation(rel(-h))[0], 2 * math.pi
    ) / (2 * h)
    el_dot = (azimuth_elevation(rel(h))[1] - azimuth_elevation(rel(-h))[1]) / (2 * h)
    r_dot = float(p @ v_rel) / r
    est = horizontal_estimate(
        GaussianState(np.array([az, el, az_dot, el_dot]), np.eye(4), 0.0),
        GaussianState(np.array([r, r_dot]), np.eye(2), 0.0),
        v_own[:2],
        track_id=3,
        time_s=0.0,
        confirmed=True,
    )
    d = float(np.hypot(p[0], p[1]))
    assert math.isclose(est.d_m, d, rel_tol=1e-12)
    assert math.isclose(est.theta_rad, math.atan2(p[1], p[0]), abs_tol=1e-12)
    d_dot_fd = (np.hypot(*rel(h)[:2]) - np.hypot(*rel(-h)[:2])) / (2 * h)
    assert math.isclose(est.d_dot_mps, d_dot_fd, rel_tol=1e-6)
    assert math.isclose(est.theta_dot_rad_s, az_dot, rel_tol=1e-9)
    assert np.allclose(est.v_int_ne, v_int[:2], atol=1e-5)
    assert math.isclose(est.chi_int_rad, math.atan2(v_int[1], v_int[0]), abs_tol=1e-6)
    assert math.isclose(est.dz_m, 12.0, rel_tol=1e-12)
    # The paper's North component (+ d th_dot sin th) is wrong here (sin th, th_dot != 0).
    slipped_n = v_own[0] + est.d_dot_mps * math.cos(az) + d * az_dot * math.sin(az)
    assert abs(slipped_n - v_int[0]) > 1.0


# --- tracker input handling ----------------------------------------------------------


def test_tracker_rejects_unknown_camera_and_ignores_replayed_frames() -> None:
    cams = [camera(2, -16.4), camera(3, 16.4)]
    tracker = MultiViewTracker(cams)
    odo = odometry()
    with pytest.raises(FusionError, match=r"camera_id: 5; allowed: \[2, 3\]"):
        tracker.update([image_track(5, 0.0, 1, (600, 500), 100.0)], odo, 0.0)
    batch = [image_track(3, 0.0, 1, (400, 500), 150.0)]
    out = tracker.update(batch, odo, 0.0)
    assert len(out) == 1 and not out[0].confirmed
    n0 = tracker.tracks[0].n_updates
    tracker.update(batch, odometry(1 / 24), 1 / 24)  # the same frame again: ignored
    assert tracker.tracks[0].n_updates == n0
    with pytest.raises(FusionError, match="cameras"):
        MultiViewTracker([camera(1), camera(1)])
    with pytest.raises(FusionError, match="q_angle_rad2_s3"):
        FusionNoise(q_angle_rad2_s3=-1.0)


def test_tracker_unprojects_late_tracks_with_the_odometry_at_capture() -> None:
    """The ownship yawed 30 deg between capture and delivery: the history is used."""
    cam = camera(0)
    tracker = MultiViewTracker([cam])
    p_rel = np.array([200.0, 0.0, -5.0])  # truth: straight North
    for k in range(5):
        t = k / 24
        yaw = math.radians(30.0) * k / 4
        odo = odometry(t, euler=(0.0, 0.0, yaw))
        its = []
        if k == 4:  # delivered now, captured at k = 0 (yaw 0)
            uv, r = project(cam, odometry(0.0), p_rel)
            its = [image_track(0, 0.0, 1, uv, r)]
        out = tracker.update(its, odo, t)
    assert len(out) == 1
    assert abs(out[0].theta_rad) < 1e-3  # would be 30 deg off with the latest odometry


def test_tracker_resets_when_time_goes_backwards() -> None:
    tracker = MultiViewTracker([camera(0)])
    tracker.update([image_track(0, 5.0, 1, (600, 500), 150.0)], odometry(5.0), 5.0)
    assert len(tracker.tracks) == 1
    # A new encounter restarting at t = 0: no stale track, and its frames are not ignored.
    out = tracker.update([image_track(0, 0.0, 1, (700, 500), 150.0)], odometry(0.0), 0.0)
    assert len(out) == 1 and out[0].track_id == 1
    assert math.isclose(out[0].theta_rad, math.atan2(700 - 612, F_PX), abs_tol=1e-9)


def test_angle_predictor_matches_the_generic_matrix_form() -> None:
    from visafe.fusion.predictor import ConstantVelocityPredictor

    rng = np.random.default_rng(8)
    A = rng.normal(size=(4, 4))
    prior = GaussianState(np.array([3.0, 0.1, 0.5, -0.02]), A @ A.T * 1e-3, 2.0)
    fast = AnglePredictor(3e-4).predict(prior, 2.37)
    generic = ConstantVelocityPredictor(2, 3e-4).predict(prior, 2.37)
    assert np.allclose(fast.P, generic.P, rtol=1e-12, atol=1e-15)
    assert math.isclose(fast.x[0], generic.x[0] - 2 * math.pi, abs_tol=1e-12)  # wrapped
    assert np.allclose(fast.x[1:], generic.x[1:])


def test_angle_update_matches_the_matrix_form() -> None:
    from visafe.fusion.states import LosMeasurement

    rng = np.random.default_rng(9)
    A = rng.normal(size=(4, 4))
    P = A @ A.T * 1e-5
    prior = GaussianState(np.array([0.3, -0.1, 0.01, 0.002]), P, 1.0)
    J = np.array([[0.9, 0.2], [-0.1, 1.1]]) / F_PX
    m = LosMeasurement(
        0, 1, 1.0, los_from_angles(0.302, -0.099), 0.302, -0.099, 90.0, np.zeros(3), J, 1.0
    )
    upd = AngleUpdater(1.5)
    post = upd.update(prior, m)
    R = upd.measurement_noise(m)
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    nu = np.array([0.002, 0.001])
    assert np.allclose(post.x, prior.x + K @ nu, rtol=1e-9, atol=1e-15)
    assert np.allclose(post.P, P - K @ H @ P, rtol=1e-9, atol=1e-18)
    assert math.isclose(
        upd.normalised_innovation(prior, m), nu @ np.linalg.solve(S, nu), rel_tol=1e-9
    )


def test_range_predictor_matches_the_generic_matrix_form() -> None:
    from visafe.fusion.predictor import ConstantVelocityPredictor

    prior = GaussianState(np.array([250.0, -12.0]), np.array([[400.0, 30.0], [30.0, 25.0]]), 0.5)
    fast = RangePredictor(2.0).predict(prior, 0.6666)
    generic = ConstantVelocityPredictor(1, 2.0).predict(prior, 0.6666)
    assert np.allclose(fast.P, generic.P, rtol=1e-12) and np.allclose(fast.x, generic.x)


# --- the float-backed states ----------------------------------------------------------


def test_states_are_immutable_float_tuples_with_array_views() -> None:
    from visafe.fusion.states import LosMeasurement

    s = GaussianState(np.array([1.0, 2.0]), np.array([[4.0, 1.0], [1.0, 9.0]]), 0.5)
    assert s.xt == (1.0, 2.0) and s.Pt == (4.0, 1.0, 1.0, 9.0) and s.time_s == 0.5
    assert s.P.shape == (2, 2) and s.P[1, 1] == 9.0 and np.array_equal(s.x, [1.0, 2.0])
    with pytest.raises(ValueError, match="read-only"):
        s.x[0] = 3.0
    with pytest.raises(AttributeError):
        s.time_s = 1.0  # type: ignore[misc]
    assert GaussianState.from_floats(s.xt, s.Pt, 0.5) == s
    with pytest.raises(FusionError, match="GaussianState.P"):
        GaussianState(np.zeros(4), np.eye(2), 0.0)
    m = _measurement(0.2, 1.0)
    assert isinstance(m, LosMeasurement) and m.J_angles_px.shape == (2, 2)
    assert np.array_equal(m.u_los_ned, los_from_angles(0.2, 0.0))
    assert m.J_t == tuple((np.eye(2) / F_PX).ravel())
    with pytest.raises(AttributeError):
        m.range_m = 1.0  # type: ignore[misc]
    with pytest.raises(FusionError, match="J_angles_px"):
        LosMeasurement(0, 1, 0.0, np.ones(3), 0.0, 0.0, 1.0, np.ones(3), np.eye(3), 1.0)


def test_fast_estimate_is_the_dataclass_constructor() -> None:
    import dataclasses

    from visafe.fusion import tracker as tracker_module
    from visafe.types import IntruderEstimate

    assert tracker_module._PLAIN_ESTIMATE  # the fast path is the one in use
    a = GaussianState(np.array([0.3, 0.05, 0.01, -0.002]), np.eye(4), 2.0)
    r = GaussianState(np.array([180.0, -12.0]), np.eye(2), 2.0)
    fast = horizontal_estimate(a, r, np.array([10.0, 1.0]), 4, 2.0, True)
    ref = IntruderEstimate(**{f.name: getattr(fast, f.name) for f in dataclasses.fields(fast)})
    assert type(fast) is IntruderEstimate and vars(fast).keys() == vars(ref).keys()
    assert repr(fast) == repr(ref)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.d_m = 1.0  # type: ignore[misc]
