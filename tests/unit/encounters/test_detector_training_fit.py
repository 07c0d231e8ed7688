"""The surrogate's binned probability-of-track fit (encounters.training.evaluation)."""

from __future__ import annotations

import math

import numpy as np

from encounters.training.calibration import TABLE_SIZE_EDGES_PX, fit_track_table
from encounters.training.scoring import FrameRecord


def _rec(size: float, above: bool, weather: str, tracked: bool) -> FrameRecord:
    return FrameRecord(weather=weather, sequence=0, index=5, target=True, platform="vtol",
                       size_px=size, range_m=1000.0 / size, above=above, detected=tracked,
                       tracked=tracked, range_pred_m=math.nan, center_err_px=(0.0, 0.0),
                       false_detections=0, false_track_ids=(), candidates=1, aligned=True)


def test_table_reproduces_a_curve_that_falls_for_large_targets() -> None:
    rng = np.random.default_rng(3)

    def truth(s: float, above: bool) -> float:  # rises to 7 px, then falls (near targets)
        p = 0.95 if 5.0 <= s < 40.0 else (0.4 if s >= 40.0 else 0.3)
        return p if above else 0.6 * p

    recs = []
    for _ in range(6000):
        s = float(np.exp(rng.uniform(np.log(1.5), np.log(120.0))))
        above = bool(rng.random() < 0.5)
        w = str(rng.choice(["clear_noon", "haze"]))
        recs.append(_rec(s, above, w, bool(rng.random() < truth(s, above))))
    table, measured = fit_track_table(recs, ["clear_noon", "haze"])
    assert len(measured["size_px"]) == len(recs)
    for cell in measured["cells"]:
        lo, hi = cell["bin"]
        if cell["frames"] < 100:
            continue
        mid = lo + 0.5 if hi is None else 0.5 * (lo + hi)
        p_tab = table.probability(mid, cell["above"], "clear_noon")
        p_hz = table.probability(mid, cell["above"], "haze")
        assert abs(0.5 * (p_tab + p_hz) - cell["p_measured"]) < 0.05, cell
    assert table.probability(80.0, True, "clear_noon") < table.probability(10.0, True,
                                                                          "clear_noon") - 0.4
    assert len(table.size_edges_px) == len(TABLE_SIZE_EDGES_PX)
