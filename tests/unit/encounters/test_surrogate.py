"""The surrogate sensor model and perception: probability of track, noise, false alarms,
latency, image-track ids, the rig and the calibration file."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from aircraft import AircraftState
from encounters.core.perception.rig import rig_cameras
from encounters.core.perception.surrogate import (
    PAPER_FOCAL_PX,
    DetectabilityAdjustment,
    IntruderTruth,
    SurrogateCalibrationError,
    SurrogatePerception,
    SurrogateSensorModel,
    load_surrogate_model,
    write_surrogate_calibration,
)
from renderer.rig import CameraRig
from visafe.fusion.unprojection import rotation_ned_body

L_M = 1.76


def state(p, v=(0.0, 0.0, 0.0), yaw: float = 0.0) -> AircraftState:
    return AircraftState(
        time_s=0.0,
        p_ned=np.array(p, float),
        v_ned=np.array(v, float),
        euler_rad=np.array([0.0, 0.0, yaw]),
        omega_body=np.zeros(3),
    )


OWN = state((0.0, 0.0, -100.0), (10.0, 0.0, 0.0))
SINGLE = rig_cameras(  # one camera looking North, mounted at the body origin
    CameraRig(yaw_offsets_rad=np.zeros(1), active_cameras=(0,), t_body_cam_m=np.zeros(3))
)


def at_size(size_px: float, dz_m: float = -0.5) -> IntruderTruth:
    """An intruder straight ahead whose size is ``size_px``; dz < 0 is above the ownship."""
    r = PAPER_FOCAL_PX * L_M / size_px
    return IntruderTruth(state((math.sqrt(r * r - dz_m * dz_m), 0.0, -100.0 + dz_m)), L_M)


def empirical_pot(
    model: SurrogateSensorModel, size_px: float, n: int, rng, weather="clear_noon", dz=-0.5
) -> float:
    model = replace(model, false_alarms_per_frame=0.0)
    sp = SurrogatePerception(SINGLE, model, weather=weather)
    intr = [at_size(size_px, dz)]
    hits = sum(len(sp.capture(OWN, intr, rng, k * 0.125)) for k in range(n))
    return hits / n


def test_default_curve_is_the_papers_figure() -> None:
    m = SurrogateSensorModel()
    assert math.isclose(m.probability_of_track(7.0), 0.95, abs_tol=1e-9)
    p = m.probability_of_track(np.array([2.0, 4.0, 7.0, 14.0, 30.0]))
    assert np.all(np.diff(p) > 0) and p[0] < 0.2 and p[-1] <= m.p_max
    # d_max = f l / 7 px = 163.2 l (DESIGN.md section 6): 287 m for the hexarotor.
    assert math.isclose(PAPER_FOCAL_PX * L_M / 7.0, 163.2 * L_M, rel_tol=1e-3)


@pytest.mark.parametrize("size_px", [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 9.0, 12.0])
def test_probability_of_track_reproduces_the_model(size_px: float) -> None:
    """2000 frames per size: the binomial 1-sigma is at most 0.011, the tolerance 0.05."""
    m = SurrogateSensorModel()
    rng = np.random.default_rng(int(size_px * 10))
    emp = empirical_pot(m, size_px, 2000, rng)
    assert abs(emp - m.probability_of_track(size_px)) < 0.05


def test_horizon_and_weather_lower_the_probability() -> None:
    m = SurrogateSensorModel()
    rng = np.random.default_rng(7)
    above = empirical_pot(m, 7.0, 2000, rng, dz=-0.5)
    below = empirical_pot(m, 7.0, 2000, rng, dz=+3.0)
    haze = empirical_pot(m, 7.0, 2000, rng, weather="haze")
    assert abs(below - m.probability_of_track(7.0, above_horizon=False)) < 0.05
    assert abs(haze - m.probability_of_track(7.0, weather="haze")) < 0.05
    assert below < above - 0.3 and haze < above - 0.3
    # Every preset of the cards is known and none is easier than clear noon.
    from encounters.core.cards import WEATHERS

    assert set(m.weather_names) == set(WEATHERS)
    for w in WEATHERS:
        assert m.probability_of_track(7.0, weather=w) <= m.probability_of_track(7.0) + 1e-12
    with pytest.raises(SurrogateCalibrationError, match="allowed: clear_noon"):
        m.probability_of_track(7.0, weather="sandstorm")


def test_noise_statistics_and_geometry() -> None:
    """Centre noise 1 px per axis about the true projection, log-range noise 0.1 about the
    true range, box diagonal f l / r."""
    m = replace(SurrogateSensorModel(), false_alarms_per_frame=0.0)
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    sp = SurrogatePerception(rig, m, active_camera_ids=(3,))
    intr = [IntruderTruth(state((150.0, 40.0, -108.0)), L_M)]
    rng = np.random.default_rng(3)
    own = state((0.0, 0.0, -100.0), yaw=0.1)
    (view,) = [v for _, v in sp.views(own, intr)]
    # Independent projection of the truth into camera 3.
    p_cam = rig[3].R_body_cam.T @ (
        rotation_ned_body(own.euler_rad).T @ (intr[0].state.p_ned - own.p_ned)
    )
    centre_px = np.array([(1224 - 1) / 2, (1024 - 1) / 2])  # OpenCV: pixel centres at integers
    uv = PAPER_FOCAL_PX * p_cam[:2] / p_cam[2] + centre_px
    assert np.allclose(view.center_px, uv) and view.above_horizon is True
    centers, logr = [], []
    for k in range(3000):
        for it in sp.capture(own, intr, rng, k * 0.125):
            centers.append(it.center_px - uv)
            logr.append(math.log(it.range_m / view.range_m))
            assert math.isclose(float(np.hypot(*it.box_wh_px)), view.size_px, rel_tol=1e-9)
    c = np.array(centers)
    assert len(c) > 1000
    assert np.all(np.abs(c.mean(axis=0)) < 0.1) and np.allclose(c.std(axis=0), 1.0, atol=0.1)
    assert abs(np.mean(logr)) < 0.01 and abs(np.std(logr) - 0.1) < 0.01


def test_false_alarm_rate_and_ids() -> None:
    m = replace(SurrogateSensorModel(), false_alarms_per_frame=0.2)
    sp = SurrogatePerception(rig_cameras(CameraRig(t_body_cam_m=np.zeros(3))), m, active_camera_ids=(2, 3))
    rng = np.random.default_rng(4)
    fas = [it for k in range(5000) for it in sp.capture(OWN, [], rng, k * 0.125)]
    assert abs(len(fas) - 0.2 * 2 * 5000) < 4 * math.sqrt(0.2 * 2 * 5000)
    for cam in (2, 3):
        ids = [it.track_id for it in fas if it.camera_id == cam]
        assert len(set(ids)) == len(ids)  # every false alarm is a new image track
    r = np.array([it.range_m for it in fas])
    assert r.min() >= 30.0 and r.max() <= 800.0
    assert all(0 <= it.center_px[0] < 1224 and 0 <= it.center_px[1] < 1024 for it in fas)


def test_image_track_ids_persist_and_restart_after_misses() -> None:
    m = replace(SurrogateSensorModel(), false_alarms_per_frame=0.0, max_missed_frames=2)
    sp = SurrogatePerception(SINGLE, m)
    rng = np.random.default_rng(5)
    seen = [at_size(20.0)]
    gone = [IntruderTruth(state((-200.0, 0.0, -100.0)), L_M)]  # behind the camera
    ids = [sp.capture(OWN, seen, rng, k * 0.125)[0].track_id for k in range(5)]
    assert len(set(ids)) == 1
    for k in range(2):  # two missed frames: the id survives
        assert sp.capture(OWN, gone, rng, (5 + k) * 0.125) == []
    assert sp.capture(OWN, seen, rng, 7 * 0.125)[0].track_id == ids[0]
    for k in range(3):  # three: a new id
        sp.capture(OWN, gone, rng, (8 + k) * 0.125)
    assert sp.capture(OWN, seen, rng, 11 * 0.125)[0].track_id != ids[0]


@pytest.mark.parametrize("latency_s", [0.0, 0.125, 0.3])
def test_latency(latency_s: float) -> None:
    """Driven at 24 Hz, image tracks come out latency_s after capture (to the next step)."""
    m = replace(SurrogateSensorModel(), false_alarms_per_frame=0.0, latency_s=latency_s)
    sp = SurrogatePerception(SINGLE, m, frame_rate_hz=8.0)
    rng = np.random.default_rng(6)
    delays, captures = [], set()
    for k in range(48):
        t = k / 24
        for it in sp.update(OWN, [at_size(20.0)], rng, t):
            delays.append(t - it.time_s)
            captures.add(it.time_s)
    assert len(delays) > 10
    assert all(latency_s - 1e-9 <= d < latency_s + 1 / 24 + 1e-9 for d in delays)
    gaps = np.diff(sorted(captures))
    assert np.allclose(gaps, 0.125)  # frames at 8 Hz


def test_rig_covers_220_degrees() -> None:
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    assert len(rig) == 6 and all(c.fx_px == PAPER_FOCAL_PX for c in rig)
    yaws = [math.degrees(math.atan2(c.R_body_cam[1, 2], c.R_body_cam[0, 2])) for c in rig]
    assert np.allclose(yaws, np.linspace(-81.8, 81.8, 6), atol=0.05)
    assert all(np.allclose(c.R_body_cam @ c.R_body_cam.T, np.eye(3)) for c in rig)
    sp = SurrogatePerception(rig, SurrogateSensorModel())

    def seen(az_deg: float) -> int:
        a = math.radians(az_deg)
        intr = [IntruderTruth(state((300 * math.cos(a), 300 * math.sin(a), -100.0)), L_M)]
        return len(sp.views(state((0.0, 0.0, -100.0)), intr))

    assert seen(0.0) == 2 and seen(109.5) == 1 and seen(-109.5) == 1
    assert seen(111.0) == 0 and seen(-111.0) == 0 and seen(180.0) == 0


def test_calibration_roundtrip_and_errors(tmp_path) -> None:
    assert load_surrogate_model(tmp_path / "absent.json") == SurrogateSensorModel()
    fitted = replace(
        SurrogateSensorModel(),
        px50_px=5.1,
        scale_px=1.3,
        below_horizon=DetectabilityAdjustment(4.0, 0.7),
        weather=(
            ("clear_noon", DetectabilityAdjustment()),
            ("haze", DetectabilityAdjustment(2.5, 0.8)),
        ),
        sigma_angle_px=0.7,
        false_alarm_range_m=(50.0, 600.0),
        source="eval-detector seed 3",
    )
    path = write_surrogate_calibration(fitted, tmp_path / "cal.json", fit={"frames": 1000})
    assert load_surrogate_model(path) == fitted
    doc = json.loads(path.read_text())
    assert doc["fit"] == {"frames": 1000} and doc["model"]["px50_px"] == 5.1

    doc["model"]["px50"] = 3.0
    path.write_text(json.dumps(doc))
    with pytest.raises(SurrogateCalibrationError, match=r"px50: unknown key; allowed: px50_px"):
        load_surrogate_model(path)
    del doc["model"]["px50"]
    doc["model"]["weather"]["haze"]["p_max_factor"] = 1.5
    path.write_text(json.dumps(doc))
    with pytest.raises(SurrogateCalibrationError, match="p_max_factor"):
        load_surrogate_model(path)
    doc["model"]["weather"]["haze"]["p_max_factor"] = 0.8
    doc["version"] = 99
    path.write_text(json.dumps(doc))
    with pytest.raises(SurrogateCalibrationError, match="version"):
        load_surrogate_model(path)
    # A partial fit keeps the defaults of what it does not give.
    path.write_text(json.dumps({"format": doc["format"], "version": 1, "model": {"px50_px": 4.5}}))
    partial = load_surrogate_model(path)
    assert partial.px50_px == 4.5 and partial.latency_s == SurrogateSensorModel().latency_s


def test_fusion_noise_follows_the_model() -> None:
    m = replace(SurrogateSensorModel(), sigma_angle_px=0.6, sigma_log_range=0.2)
    n = m.fusion_noise()
    assert (n.sigma_angle_px, n.sigma_log_range) == (0.6, 0.2)


def test_bad_parameters_raise_with_the_key() -> None:
    with pytest.raises(SurrogateCalibrationError, match="scale_px"):
        SurrogateSensorModel(scale_px=0.0)
    with pytest.raises(SurrogateCalibrationError, match="active_camera_ids: 9"):
        SurrogatePerception(rig_cameras(CameraRig(t_body_cam_m=np.zeros(3))), active_camera_ids=(9,))


def test_noise_free_surrogate_through_fusion_matches_truth_mode() -> None:
    """With the noise, misses, false alarms and latency switched off, the fused estimate
    equals the ``truth`` perception mode's exact relative state (same conventions)."""
    from encounters.core.perception.truth import relative_estimate
    from visafe.fusion import MultiViewTracker
    from visafe.types import Odometry

    exact = replace(
        SurrogateSensorModel(),
        px50_px=0.0,
        p_max=1.0,
        sigma_angle_px=0.0,
        sigma_log_range=0.0,
        false_alarms_per_frame=0.0,
        latency_s=0.0,
    )
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    sp = SurrogatePerception(rig, exact, active_camera_ids=(2, 3))
    tracker = MultiViewTracker([rig[2], rig[3]], exact.fusion_noise())
    rng = np.random.default_rng(0)
    v_own, v_int = np.array([8.0, 6.0, 0.0]), np.array([-5.0, -2.0, 0.5])
    yaw = math.atan2(6.0, 8.0)
    for k in range(24 * 6):
        t = k / 24
        own = AircraftState(
            t,
            np.array([0.0, 0.0, -100.0]) + v_own * t,
            v_own,
            np.array([0.0, 0.0, yaw]),
            np.zeros(3),
        )
        intr = AircraftState(
            t, np.array([200.0, 120.0, -110.0]) + v_int * t, v_int, np.zeros(3), np.zeros(3)
        )
        its = sp.update(own, [IntruderTruth(intr, L_M)], rng, t)
        odo = Odometry(t, own.p_ned, own.v_ned, own.euler_rad, own.omega_body)
        est = [e for e in tracker.update(its, odo, t) if e.confirmed]
    truth = relative_estimate(own, intr, 0, t)
    (e,) = est
    assert math.isclose(e.d_m, truth.d_m, rel_tol=1e-3)
    assert math.isclose(e.theta_rad, truth.theta_rad, abs_tol=1e-5)
    assert math.isclose(e.d_dot_mps, truth.d_dot_mps, abs_tol=0.05)
    assert math.isclose(e.theta_dot_rad_s, truth.theta_dot_rad_s, abs_tol=1e-4)
    assert math.isclose(e.dz_m, truth.dz_m, abs_tol=0.05)
    assert np.allclose(e.v_int_ne, truth.v_int_ne, atol=0.05)
    assert math.isclose(e.chi_int_rad, truth.chi_int_rad, abs_tol=0.01)
