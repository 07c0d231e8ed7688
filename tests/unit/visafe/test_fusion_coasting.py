"""Out-of-view coasting of confirmed tracks (visafe.fusion.coasting, MultiViewTracker)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visafe.fusion import FusionError, MultiViewTracker
from visafe.fusion.coasting import OutOfViewCoaster, in_any_view
from visafe.types import ImageTrack, Odometry

from .test_fusion_roles import camera, project

V_OWN = np.array([10.0, 0.0, 0.0])  # ownship flies North at 10 m/s, level, nose North
V_INT = np.array([5.0, 0.0, 0.0])  # the intruder it overtakes, North at 5 m/s
P_INT0 = np.array([60.0, 20.0, -5.0])  # 60 m ahead, 20 m right, 5 m above


def _odometry(t: float) -> Odometry:
    return Odometry(t, V_OWN * t, V_OWN.copy(), np.zeros(3), np.zeros(3))


def _fly(coast_s: float, stop_measuring_s: float = math.inf, end_s: float = 14.0):
    """Fly the overtake with one forward camera: exact image tracks at 8 Hz while in view.

    Returns the per-fusion-step (time, estimates, coasting ids) and the last measurement time.
    """
    cam = camera(0)
    trk = MultiViewTracker([cam], coast_out_of_view_s=coast_s)
    out, last_seen = [], -math.inf
    for k in range(int(end_s * 24) + 1):
        t = k / 24.0
        odo = _odometry(t)
        its = []
        if k % 3 == 0 and t < stop_measuring_s:
            p_rel = P_INT0 + V_INT * t - odo.p_ned
            uv, r_cam = project(cam, odo, p_rel) if p_rel[0] > 0.0 else (np.full(2, -1.0), 0.0)
            if 0.0 <= uv[0] < cam.width_px and 0.0 <= uv[1] < cam.height_px:
                its.append(ImageTrack(0, t, 1, uv, np.array([6.0, 6.0]), 0.9, r_cam))
                last_seen = t
        est = trk.update(its, odo, t)
        out.append((t, [e for e in est if e.confirmed], trk.coasting_ids))
    return out, last_seen


def test_in_any_view_is_the_pinhole_image() -> None:
    cam = camera(0)  # forward: half field of view atan(612 / 1142.4) = 28.2 deg
    euler = (0.0, 0.0, 0.0)
    assert in_any_view([cam], (100.0, 0.0, 0.0), euler)
    assert not in_any_view([cam], (-100.0, 0.0, 0.0), euler)  # behind
    assert in_any_view([cam], (100.0, 100.0 * math.tan(math.radians(27.0)), 0.0), euler)
    assert not in_any_view([cam], (100.0, 100.0 * math.tan(math.radians(29.5)), 0.0), euler)
    # the ownship yawed 90 deg right: a point East is ahead of the nose
    assert in_any_view([cam], (0.0, 100.0, 0.0), (0.0, 0.0, math.pi / 2))
    assert in_any_view([camera(0), camera(1, yaw_deg=-90.0)], (0.0, -100.0, 0.0), euler)


def test_confirmed_track_out_of_view_coasts_then_is_dropped() -> None:
    steps, last_seen = _fly(coast_s=6.0)
    assert 4.0 < last_seen < 5.0  # the intruder leaves the 28 deg half-view at about 4.5 s
    present = [t for t, est, _ in steps if est]
    coasting = [t for t, _, ids in steps if ids]
    # kept through the coast (longer than the ordinary 2 s timeout), dropped after 6 s
    assert max(present) == pytest.approx(last_seen + 6.0, abs=0.05)
    assert coasting and min(coasting) <= last_seen + 0.2 and max(coasting) == max(present)
    # the coasted estimate follows the true constant-velocity intruder from the ownship now
    checked = 0
    for t, est, ids in steps:
        if ids and t > last_seen + 1.0:
            checked += 1
            (e,) = est
            rel = P_INT0 + V_INT * t - V_OWN * t
            assert e.track_id in ids and e.confirmed
            assert e.d_m == pytest.approx(math.hypot(rel[0], rel[1]), abs=1.5)
            assert math.remainder(e.theta_rad - math.atan2(rel[1], rel[0]), 2 * math.pi) == \
                pytest.approx(0.0, abs=0.06)
            assert e.v_int_ne == pytest.approx(V_INT[:2], abs=0.4)
            assert e.dz_m == pytest.approx(5.0, abs=0.5)
            d_dot = (rel[0] * (V_INT - V_OWN)[0] + rel[1] * (V_INT - V_OWN)[1]) / \
                math.hypot(rel[0], rel[1])
            assert e.d_dot_mps == pytest.approx(d_dot, abs=0.4)
    assert checked > 100  # 5 s of fusion steps at 24 Hz


def test_without_coasting_the_track_goes_at_the_ordinary_timeout() -> None:
    steps, last_seen = _fly(coast_s=0.0)
    present = [t for t, est, _ in steps if est]
    assert max(present) <= last_seen + 2.0 + 0.05  # UpdateTimeDeleter (or the covariance rule)
    assert not any(ids for _, _, ids in steps)


def test_a_gap_in_view_is_not_coasted() -> None:
    # measurements stop at 2 s while the intruder is still well inside the view: the ordinary
    # deleters judge the track, coasting or not
    with_coast, _ = _fly(coast_s=6.0, stop_measuring_s=2.0, end_s=8.0)
    without, _ = _fly(coast_s=0.0, stop_measuring_s=2.0, end_s=8.0)
    assert [(t, [e.track_id for e in est]) for t, est, _ in with_coast] == \
        [(t, [e.track_id for e in est]) for t, est, _ in without]
    assert not any(ids for _, _, ids in with_coast)
    assert max(t for t, est, _ in with_coast if est) <= 2.0 + 2.0 + 0.05


def test_coasting_off_gives_the_same_estimates_bit_for_bit() -> None:
    # coast 0 is the tracker as before; with coasting on, the estimates are the same numbers
    # until the track first coasts
    a, _ = _fly(coast_s=0.0, end_s=4.0)
    b, _ = _fly(coast_s=6.0, end_s=4.0)
    for (ta, ea, _), (tb, eb, ids) in zip(a, b, strict=True):
        assert ta == tb and not ids
        assert [vars(e) for e in ea].__repr__() == [vars(e) for e in eb].__repr__()


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_bad_coast_time_is_refused(bad: float) -> None:
    with pytest.raises(FusionError, match="coast_out_of_view_s"):
        MultiViewTracker([camera(0)], coast_out_of_view_s=bad)
    with pytest.raises(FusionError, match="coast_s"):
        OutOfViewCoaster([camera(0)], bad if bad != -1.0 else 0.0)
