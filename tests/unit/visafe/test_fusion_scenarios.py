"""Closed-form encounters through the surrogate sensor model and the multi-view tracker.

Truth: a level ownship at 10 m/s (straight, yaw along the course) and constant-velocity
intruders (hexarotor, l = 1.76 m), 5 m above the ownship (above the horizon, clear noon).
The surrogate (default model: 1 px centre noise, 10 % log-normal range noise, 0.01 false
alarms per frame, 0.125 s latency) feeds the paper's two forward cameras (ids 2 and 3) at
8 Hz; the tracker runs at 24 Hz and its estimate (predicted to the call's time) is
compared with the truth at that time.

Accuracy bounds (RMSE over the "settled" part: from 3 s after confirmation to the end,
the range-rate filter needing that long to forget its zero-rate prior; seeds fixed):

- azimuth < 1.5 mrad: one measurement's 1 px is 0.875 mrad; the estimate is not only
  filtered but extrapolated over the 0.125 s latency and up to one 1/24 s fusion step with
  the estimated rate, which adds rate noise; measured 0.7-1.0 mrad over 8 seeds. 1.5 mrad
  is 0.15 m at 100 m, far below what matters to the CBF.
- relative horizontal range < 0.05: half the single measurement's 10 %; with about 16
  ranges per second (two overlapping cameras) the filter averages several; measured
  0.018-0.036.
- intruder velocity < 4.5 m/s (vector error): it is dominated by the range rate, which
  only the noisy range observes. A straight-line fit to N ranges of 1-sigma s over T
  seconds has a slope 1-sigma s sqrt(12 / (N T^2)): with s = 25 m (10 % at 250 m),
  16 ranges/s and an effective 3 s window that is 4.2 m/s, so 4.5 m/s is the physics of
  10 % range noise at the crossing's 200-380 m, not slack; measured 0.9-2.0 m/s head-on and
  overtake, 2.2-3.9 m/s crossing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest

from aircraft import AircraftState
from encounters.core.perception.rig import rig_cameras
from encounters.core.perception.surrogate import (
    PAPER_ACTIVE_CAMERA_IDS,
    IntruderTruth,
    SurrogatePerception,
    SurrogateSensorModel,
)
from renderer.rig import CameraRig
from visafe.fusion import MultiViewTracker
from visafe.types import ImageTrack, IntruderEstimate, Odometry

FUSION_HZ = 24
L_HEXAROTOR_M = 1.76
AZ_RMSE_BOUND_RAD = 1.5e-3
RANGE_REL_RMSE_BOUND = 0.05
VEL_RMSE_BOUND_MPS = 4.5
SETTLE_S = 3.0


def _state(t: float, p: np.ndarray, v: np.ndarray) -> AircraftState:
    return AircraftState(
        time_s=t,
        p_ned=np.asarray(p, dtype=float),
        v_ned=np.asarray(v, dtype=float),
        euler_rad=np.array([0.0, 0.0, math.atan2(v[1], v[0])]),
        omega_body=np.zeros(3),
    )


@dataclass(frozen=True)
class Scenario:
    """Straight ownship and constant-velocity intruders (NED, m and m/s)."""

    p_own0: tuple[float, float, float]
    v_own: tuple[float, float, float]
    p_int0: tuple[tuple[float, float, float], ...]
    v_int: tuple[tuple[float, float, float], ...]
    duration_s: float

    def truth(self, t: float) -> tuple[AircraftState, list[IntruderTruth]]:
        v_own = np.array(self.v_own)
        own = _state(t, np.array(self.p_own0) + v_own * t, v_own)
        ints = [
            IntruderTruth(_state(t, np.array(p) + np.array(v) * t, np.array(v)), L_HEXAROTOR_M)
            for p, v in zip(self.p_int0, self.v_int, strict=True)
        ]
        return own, ints


# Head-on, 20 m/s closure (E1-like), from 300 m to 30 m.
HEAD_ON = Scenario((0, 0, -100), (10, 0, 0), ((300, 0, -105),), ((-10, 0, 0),), 13.5)
# Crossing with the ownship flying East: the intruder flies West 150 m North of the
# ownship's track and passes 200 m ahead of it, moving from camera 2 into camera 3.
CROSSING = Scenario((0, 0, -100), (0, 10, 0), ((150, 350, -105),), ((-10, 0, 0),), 24.0)
# Overtake, 5 m/s closure (E2-like), 10 m to the side.
OVERTAKE = Scenario((0, 0, -100), (10, 0, 0), ((200, 10, -105),), ((5, 0, 0),), 30.0)


@dataclass
class Step:
    t: float
    own: AircraftState
    intruders: list[IntruderTruth]
    image_tracks: list[ImageTrack]
    estimates: list[IntruderEstimate]


def fly(
    scenario: Scenario | Callable[[float], tuple[AircraftState, list[IntruderTruth]]],
    duration_s: float | None = None,
    seed: int = 0,
    model: SurrogateSensorModel | None = None,
    camera_ids: tuple[int, ...] = PAPER_ACTIVE_CAMERA_IDS,
) -> tuple[list[Step], MultiViewTracker]:
    """Drive surrogate + tracker at 24 Hz; return every step."""
    truth = scenario.truth if isinstance(scenario, Scenario) else scenario
    duration = scenario.duration_s if isinstance(scenario, Scenario) else duration_s
    assert duration is not None
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    model = model if model is not None else SurrogateSensorModel()
    perception = SurrogatePerception(rig, model, active_camera_ids=camera_ids)
    tracker = MultiViewTracker([rig[c] for c in camera_ids], model.fusion_noise())
    rng = np.random.default_rng(seed)
    steps = []
    for k in range(int(duration * FUSION_HZ)):
        t = k / FUSION_HZ
        own, ints = truth(t)
        its = perception.update(own, ints, rng, t)
        odo = Odometry(t, own.p_ned, own.v_ned, own.euler_rad, own.omega_body)
        steps.append(Step(t, own, ints, its, tracker.update(its, odo, t)))
    return steps, tracker


def true_relative(own: AircraftState, intr: AircraftState) -> tuple[float, float]:
    p = intr.p_ned[:2] - own.p_ned[:2]
    return float(np.hypot(p[0], p[1])), math.atan2(p[1], p[0])


def slipped_velocity(e: IntruderEstimate, v_own_ne: np.ndarray) -> np.ndarray:
    """The paper's intruder velocity with its North-component sign slip:
    v_N = v_own_N + d_dot cos th + d th_dot sin th (the corrected one has - d th_dot sin th)."""
    th = e.theta_rad
    return np.array(
        [
            v_own_ne[0] + e.d_dot_mps * math.cos(th) + e.d_m * e.theta_dot_rad_s * math.sin(th),
            v_own_ne[1] + e.d_dot_mps * math.sin(th) + e.d_m * e.theta_dot_rad_s * math.cos(th),
        ]
    )


def errors(steps: list[Step], intruder: int = 0) -> dict[str, float]:
    """RMSE of the confirmed track nearest the intruder over the settled part."""
    t_conf = next((s.t for s in steps if any(e.confirmed for e in s.estimates)), None)
    assert t_conf is not None, "never confirmed"
    az, rr, vv, vs = [], [], [], []
    for s in steps:
        if s.t < t_conf + SETTLE_S:
            continue
        conf = [e for e in s.estimates if e.confirmed]
        assert conf, f"confirmed track lost at t={s.t:.2f}"
        d, th = true_relative(s.own, s.intruders[intruder].state)
        e = min(conf, key=lambda e: abs(math.remainder(e.theta_rad - th, 2 * math.pi)))
        v_true = s.intruders[intruder].state.v_ned[:2]
        az.append(math.remainder(e.theta_rad - th, 2 * math.pi))
        rr.append((e.d_m - d) / d)
        vv.append(float(np.linalg.norm(e.v_int_ne - v_true)))
        vs.append(float(np.linalg.norm(slipped_velocity(e, s.own.v_ned[:2]) - v_true)))

    def rms(a: list[float]) -> float:
        return float(np.sqrt(np.mean(np.square(a))))

    return {
        "az": rms(az),
        "range_rel": rms(rr),
        "vel": rms(vv),
        "vel_slipped": rms(vs),
        "n": float(len(az)),
        "t_confirm": t_conf,
    }


def confirmed_ids(steps: list[Step]) -> set[int]:
    return {e.track_id for s in steps for e in s.estimates if e.confirmed}


@pytest.mark.parametrize(
    ("name", "scenario"), [("head-on", HEAD_ON), ("crossing", CROSSING), ("overtake", OVERTAKE)]
)
@pytest.mark.parametrize("seed", [0, 1])
def test_rmse_within_bounds(name: str, scenario: Scenario, seed: int) -> None:
    steps, _ = fly(scenario, seed=seed)
    err = errors(steps)
    assert err["t_confirm"] < 1.5, name
    assert err["n"] > 5 * FUSION_HZ, name
    assert err["az"] < AZ_RMSE_BOUND_RAD, (name, err)
    assert err["range_rel"] < RANGE_REL_RMSE_BOUND, (name, err)
    assert err["vel"] < VEL_RMSE_BOUND_MPS, (name, err)


def test_paper_sign_slip_fails_the_velocity_test() -> None:
    """On the crossing (ownship East-bound: sin th near 1, d th_dot up to 10 m/s) the slipped
    North component errs by 2 d th_dot sin th: far beyond the bound the correct one meets."""
    steps, _ = fly(CROSSING, seed=0)
    err = errors(steps)
    assert err["vel"] < VEL_RMSE_BOUND_MPS
    assert err["vel_slipped"] > 2.0 * VEL_RMSE_BOUND_MPS, err


def test_crossing_between_cameras_keeps_one_track() -> None:
    steps, tracker = fly(CROSSING, seed=3)
    cams_by_time = [(s.t, it.camera_id) for s in steps for it in s.image_tracks]
    # The intruder (not false alarms: those are single frames) was seen by camera 2 only
    # early on and by camera 3 only at the end: the handover did happen.
    first = [c for t, c in cams_by_time if t < 3.0]
    last = [c for t, c in cams_by_time if t > 20.0]
    assert first.count(2) > 10 * first.count(3)
    assert last.count(3) > 10 * last.count(2)
    assert len(confirmed_ids(steps)) == 1
    assert errors(steps)["az"] < AZ_RMSE_BOUND_RAD


def test_two_intruders_keep_two_tracks() -> None:
    # Head-on intruder dead ahead and a second one 18-25 deg to the right, closing too.
    two = Scenario(
        (0, 0, -100),
        (10, 0, 0),
        ((280, 0, -105), (250, 80, -110)),
        ((-10, 0, 0), (-5, -4, 0)),
        12.0,
    )
    steps, _ = fly(two, seed=0)
    ids = confirmed_ids(steps)
    assert len(ids) == 2, ids
    late = [e for e in steps[-1].estimates if e.confirmed]
    assert len(late) == 2
    for k in (0, 1):
        err = errors(steps, intruder=k)
        assert err["az"] < AZ_RMSE_BOUND_RAD, (k, err)
        assert err["range_rel"] < RANGE_REL_RMSE_BOUND, (k, err)


def test_azimuth_wraps_through_south() -> None:
    """Ownship flying South; the intruder ahead drifts across azimuth +-pi."""
    south = Scenario((0, 0, -100), (-10, 0, 0), ((-250, 6, -105),), ((5, -1.0, 0),), 14.0)
    steps, _ = fly(south, seed=0)
    thetas = [true_relative(s.own, s.intruders[0].state)[1] for s in steps[FUSION_HZ:]]
    assert max(thetas) > 3.1 and min(thetas) < -3.1  # it did cross +-pi
    assert len(confirmed_ids(steps)) == 1
    err = errors(steps)
    assert err["az"] < AZ_RMSE_BOUND_RAD, err
    assert err["vel"] < VEL_RMSE_BOUND_MPS, err


def test_detection_gap_keeps_the_track() -> None:
    """The detector misses the intruder for 1 s (both cameras): the confirmed track coasts
    and picks the intruder up again (no second track)."""
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    model = SurrogateSensorModel()
    perception = SurrogatePerception(rig, model, active_camera_ids=PAPER_ACTIVE_CAMERA_IDS)
    tracker = MultiViewTracker([rig[c] for c in PAPER_ACTIVE_CAMERA_IDS], model.fusion_noise())
    rng = np.random.default_rng(0)
    ids, coasted = set(), False
    for k in range(int(10.0 * FUSION_HZ)):
        t = k / FUSION_HZ
        own, ints = HEAD_ON.truth(t)
        its = perception.update(own, ints, rng, t)
        if 4.0 <= t < 5.0:
            its = []
        odo = Odometry(t, own.p_ned, own.v_ned, own.euler_rad, own.omega_body)
        est = [e for e in tracker.update(its, odo, t) if e.confirmed]
        ids.update(e.track_id for e in est)
        if 4.9 <= t < 5.0:
            assert len(est) == 1  # still coasting
            d, th = true_relative(own, ints[0].state)
            assert abs(est[0].d_m - d) < 0.1 * d and abs(est[0].theta_rad - th) < 0.01
            coasted = True
    assert coasted and len(ids) == 1


def _turning(t: float) -> tuple[AircraftState, list[IntruderTruth]]:
    """Ownship at 10 m/s North, from t = 2 s to 5 s turning right at 15 deg/s banked 15 deg
    (cameras yaw and roll with it); the intruder ahead flies South-West at 6 m/s."""
    v, w, t0, dur = 10.0, math.radians(15.0), 2.0, 3.0
    tau = min(max(t - t0, 0.0), dur)
    chi = w * tau
    radius = v / w
    n = v * min(t, t0) + radius * math.sin(chi) + v * math.cos(chi) * max(t - t0 - dur, 0.0)
    e = radius * (1.0 - math.cos(chi)) + v * math.sin(chi) * max(t - t0 - dur, 0.0)
    roll = math.radians(15.0) if t0 <= t < t0 + dur else 0.0
    own = AircraftState(
        time_s=t,
        p_ned=np.array([n, e, -100.0]),
        v_ned=np.array([v * math.cos(chi), v * math.sin(chi), 0.0]),
        euler_rad=np.array([roll, 0.0, chi]),
        omega_body=np.zeros(3),
    )
    v_int = np.array([-4.0, -4.5, 0.0])
    intr = IntruderTruth(_state(t, np.array([220.0, 60.0, -104.0]) + v_int * t, v_int), 1.76)
    return own, [intr]


def test_turning_banked_ownship() -> None:
    """The cameras turn and roll with the ownship and the image tracks arrive 0.125 s late.
    Unprojected with the odometry at capture the azimuth RMSE stays within 3 mrad (looser
    than the straight-line 1.5 mrad: the constant-rate model lags the manoeuvre, measured
    1.2-1.6 mrad over 3 seeds) and the range within 8 % (measured 3-6.6 %: the range rate
    swings as the ownship's velocity turns); with only the latest odometry the azimuth is
    off by the 1.9 deg the cameras turned during the latency."""
    steps, _ = fly(_turning, duration_s=7.0, seed=0)  # it leaves the cameras at 7.3 s
    assert len(confirmed_ids(steps)) == 1
    err = errors(steps)
    assert err["az"] < 3e-3, err
    assert err["range_rel"] < 0.08, err

    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    cams = [rig[c] for c in PAPER_ACTIVE_CAMERA_IDS]
    latest_only = MultiViewTracker(cams, odometry_history_s=0.0)
    replay = []
    for s in steps:
        odo = Odometry(s.t, s.own.p_ned, s.own.v_ned, s.own.euler_rad, s.own.omega_body)
        replay.append(
            Step(
                s.t,
                s.own,
                s.intruders,
                s.image_tracks,
                latest_only.update(s.image_tracks, odo, s.t),
            )
        )
    in_turn = [
        abs(
            math.remainder(e.theta_rad - true_relative(s.own, s.intruders[0].state)[1], 2 * math.pi)
        )
        for s in replay
        if 3.0 <= s.t < 5.0
        for e in s.estimates
        if e.confirmed
    ]
    assert np.sqrt(np.mean(np.square(in_turn))) > 10 * err["az"]


def _false_alarm_hour(rate_per_frame: float, seed: int) -> tuple[int, int, int]:
    """One hour at 24 Hz with two cameras and only false alarms: (false image tracks,
    tracks started, tracks ever confirmed)."""
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    model = replace(SurrogateSensorModel(), false_alarms_per_frame=rate_per_frame)
    perception = SurrogatePerception(rig, model, active_camera_ids=PAPER_ACTIVE_CAMERA_IDS)
    tracker = MultiViewTracker([rig[c] for c in PAPER_ACTIVE_CAMERA_IDS], model.fusion_noise())
    rng = np.random.default_rng(seed)
    n_fa = 0
    started: set[int] = set()
    confirmed: set[int] = set()
    own0 = _state(0.0, np.array([0.0, 0.0, -100.0]), np.array([10.0, 0.0, 0.0]))
    for k in range(3600 * FUSION_HZ):
        t = k / FUSION_HZ
        # Ownship flying North at 10 m/s (the position does not matter without intruders).
        its = perception.update(own0, [], rng, t)
        n_fa += len(its)
        odo = Odometry(t, own0.p_ned, own0.v_ned, own0.euler_rad, own0.omega_body)
        for e in tracker.update(its, odo, t):
            started.add(e.track_id)
            if e.confirmed:
                confirmed.add(e.track_id)
    return n_fa, len(started), len(confirmed)


def test_false_alarms_confirm_no_track_in_an_hour() -> None:
    """About 576 false image tracks (0.01/frame x 8 Hz x 2 cameras x 3600 s), each starting
    a tentative track that the M-of-N rule (4 hits in 6 frames) never confirms. (Measured:
    still none confirmed at 10x the rate; about 2-3 s of CPU on an idle core.)"""
    rate = SurrogateSensorModel().false_alarms_per_frame
    n_fa, started, n_confirmed = _false_alarm_hour(rate, seed=0)
    expected = rate * 8 * 2 * 3600
    assert abs(n_fa - expected) < 4 * math.sqrt(expected)  # the false alarms were there
    assert started >= 0.9 * n_fa  # and each started a tentative track
    assert n_confirmed == 0
