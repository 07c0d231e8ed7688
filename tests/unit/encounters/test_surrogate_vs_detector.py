"""Surrogate perception against the rendered detector (DESIGN.md section 6): probability of track per size.

The calibration file written by ``visafe-sim eval-detector`` holds, under
``fit.measured_p_track``, every evaluation frame that counts for the probability of track
(size f l / d in px, above or below the horizon, weather preset, tracked or not). The test
places an intruder at each such frame's size and horizon in front of one surrogate camera,
draws ``REPLICAS`` frames of it from the surrogate's sensor model, and compares the fraction of frames
with an image track, per size bin, with the detector's measured fraction.

Rule for the bins compared: bins with at least ``MIN_FRAMES`` measured frames (below that the
measured fraction itself is uncertain by more than about +-0.18 at 95 %, so agreement to
0.05 means nothing); the bins left out are listed in the assertion message.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from aircraft import AircraftState
from encounters.core.perception.rig import rig_cameras
from encounters.core.perception.surrogate import (
    CALIBRATION_PATH,
    PAPER_FOCAL_PX,
    IntruderTruth,
    SurrogateCalibrationError,
    SurrogatePerception,
    TrackProbabilityTable,
    load_surrogate_model,
)
from renderer.rig import CameraRig

TOLERANCE = 0.05
MIN_FRAMES = 30
REPLICAS = 400
L_M = 1.76
OWN = AircraftState(0.0, np.array([0.0, 0.0, -100.0]), np.array([10.0, 0.0, 0.0]),
                    np.zeros(3), np.zeros(3))
CAMERA = rig_cameras(  # one camera looking North, mounted at the body origin
    CameraRig(yaw_offsets_rad=np.zeros(1), active_cameras=(0,), t_body_cam_m=np.zeros(3))
)


def _intruder(size_px: float, above: bool) -> IntruderTruth:
    """An intruder straight ahead of size ``size_px``, just above or below the ownship."""
    dz = -0.5 if above else 0.5
    r = PAPER_FOCAL_PX * L_M / size_px
    p = np.array([math.sqrt(r * r - dz * dz), 0.0, -100.0 + dz])
    return IntruderTruth(AircraftState(0.0, p, np.zeros(3), np.zeros(3), np.zeros(3)), L_M)


@pytest.fixture(scope="module")
def measured() -> dict:
    doc = json.loads(CALIBRATION_PATH.read_text())
    m = doc.get("fit", {}).get("measured_p_track")
    assert m is not None, f"{CALIBRATION_PATH}: fit.measured_p_track missing (rerun eval-detector)"
    return m


@pytest.fixture(scope="module")
def surrogate_hits(measured: dict) -> np.ndarray:
    """Fraction of REPLICAS surrogate frames with an image track, per measured frame.

    The surrogate mode's own geometry gives each target's size and horizon (one camera
    view per frame); its sensor model's probability of track draws the REPLICAS frames.
    """
    model = replace(load_surrogate_model(), false_alarms_per_frame=0.0, sigma_angle_px=0.0)
    rng = np.random.default_rng(20261213)
    sp = SurrogatePerception(CAMERA, model)
    p = np.empty(len(measured["size_px"]))
    for i, (s, a, w) in enumerate(zip(measured["size_px"], measured["above"],
                                      measured["weather"], strict=True)):
        (_, view), = sp.views(OWN, [_intruder(float(s), bool(a))])
        assert abs(view.size_px - s) < 1e-6 * s and view.above_horizon == bool(a)
        p[i] = model.probability_of_track(view.size_px, view.above_horizon,
                                          measured["weather_names"][w])
    return (rng.random((len(p), REPLICAS)) < p[:, None]).mean(axis=1)


def _compare(measured: dict, hits: np.ndarray, select: np.ndarray) -> tuple[list, list]:
    edges = np.array([math.inf if e is None else e for e in measured["size_edges_px"]])
    s = np.asarray(measured["size_px"])
    y = np.asarray(measured["tracked"], float)
    b = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(edges) - 2)
    bad, skipped = [], []
    for k in range(len(edges) - 1):
        sel = select & (b == k)
        name = f"{edges[k]:g}-{edges[k + 1]:g} px"
        if sel.sum() < MIN_FRAMES:
            skipped.append(f"{name} ({int(sel.sum())} frames)")
            continue
        p_det, p_sur = float(y[sel].mean()), float(hits[sel].mean())
        if abs(p_sur - p_det) > TOLERANCE:
            bad.append(f"{name}: detector {p_det:.3f}, surrogate {p_sur:.3f} ({int(sel.sum())})")
    return bad, skipped


@pytest.mark.parametrize("condition", ["all", "above", "below"])
def test_surrogate_p_track_per_size_bin_matches_the_detector(
    measured: dict, surrogate_hits: np.ndarray, condition: str
) -> None:
    above = np.asarray(measured["above"], bool)
    select = {"all": np.ones_like(above), "above": above, "below": ~above}[condition]
    bad, skipped = _compare(measured, surrogate_hits, select)
    n_bins = len(measured["size_edges_px"]) - 1
    assert len(skipped) < n_bins, f"no bin with {MIN_FRAMES} frames ({condition})"
    assert not bad, f"{condition}: bins off by more than {TOLERANCE}: {bad}; skipped: {skipped}"


def test_table_is_piecewise_constant_and_needs_not_rise() -> None:
    t = TrackProbabilityTable((0.0, 5.0, 20.0, math.inf), (-2.0, 3.0, 0.0), (-3.0, 1.0, -1.0),
                              7.0, (("haze", -1.0, 0.0),))
    p = t.probability(np.array([1.0, 4.9, 5.0, 19.0, 50.0, 1e4]), True, "clear_noon")
    sig = 1.0 / (1.0 + np.exp(-np.array([-2.0, -2.0, 3.0, 3.0, 0.0, 0.0])))
    assert np.allclose(p, sig)
    assert t.probability(50.0, True, "clear_noon") < t.probability(10.0, True, "clear_noon")
    assert t.probability(4.0, True, "haze") < t.probability(4.0, True, "clear_noon")
    assert t.probability(10.0, True, "haze") == t.probability(10.0, True, "clear_noon")
    assert t.probability(10.0, False, "x") < t.probability(10.0, True, "x")
    again = TrackProbabilityTable.from_dict(json.loads(json.dumps(t.to_dict())))
    assert again == t


def test_table_rejects_bad_input() -> None:
    with pytest.raises(SurrogateCalibrationError, match="size_edges_px"):
        TrackProbabilityTable((0.0, 5.0, 3.0), (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(SurrogateCalibrationError, match="logit_below"):
        TrackProbabilityTable((0.0, 5.0, 9.0), (0.0, 0.0), (0.0,))
    with pytest.raises(SurrogateCalibrationError, match="unknown key"):
        TrackProbabilityTable.from_dict({"size_edges_px": [0, 1], "logit_above": [0],
                                         "logit_below": [0], "p_max": 1})
