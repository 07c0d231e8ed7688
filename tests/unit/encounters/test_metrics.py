"""Metrics: separation minimum, NMAC cylinder, HROC window, result JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from encounters.core.metrics import SeparationMetrics
from encounters.core.results import EncounterResult, Outcome


def _fly(metrics: SeparationMetrics, miss: float, dz: float, closure: float = 20.0) -> None:
    v_own, v_int = np.array([10.0, 0, 0]), np.array([closure - 10.0, 0, 0]) * -1
    for k in range(0, 601):
        t = k * 0.1
        p_own = v_own * t
        p_int = np.array([600.0, miss, -dz]) + v_int * t
        metrics.update(t, p_own, v_own, p_int, v_int)


def test_separation_minimum_and_cpa() -> None:
    m = SeparationMetrics(30.0, 30.0, 287.0)
    _fly(m, miss=20.0, dz=10.0)
    s = m.summary()
    assert s.separation_min_m == pytest.approx(20.0, abs=1e-9)
    assert s.t_cpa_s == pytest.approx(30.0)
    assert s.vertical_separation_at_cpa_m == pytest.approx(10.0)
    assert s.nmac
    assert not s.closing_at_end


def test_nmac_needs_both_dimensions() -> None:
    m = SeparationMetrics(30.0, 5.0, 287.0)
    _fly(m, miss=20.0, dz=10.0)
    assert not m.summary().nmac
    m = SeparationMetrics(15.0, 30.0, 287.0)
    _fly(m, miss=20.0, dz=10.0)
    assert not m.summary().nmac


def test_hroc_is_mean_closing_rate_inside_window() -> None:
    m = SeparationMetrics(30.0, 30.0, 287.0)
    _fly(m, miss=0.5, dz=0.0)
    assert m.summary().hroc_mps == pytest.approx(-20.0, abs=0.3)  # d_dot falls to 0 at CPA
    m = SeparationMetrics(30.0, 30.0, 287.0)
    _fly(m, miss=100.0, dz=0.0)
    hroc = m.summary().hroc_mps
    assert -18.0 < hroc < -10.0  # a 100 m offset pass closes slower near CPA
    never = SeparationMetrics(30.0, 30.0, 5.0)
    _fly(never, miss=100.0, dz=0.0)
    assert never.summary().hroc_mps is None


def test_result_json_round_trip_and_determinism() -> None:
    r = EncounterResult(
        card_id="E1-above", run_index=0, seed=1, policy="nominal", perception="truth",
        autopilot="embedded", outcome=Outcome.NMAC, separation_min_m=19.5, t_cpa_s=26.0,
        vertical_separation_at_cpa_m=10.0, p_own_cpa_ned=[1.0, 2.0, -30.0],
        p_int_cpa_ned=[1.0, 21.0, -40.0], nmac=True, loss_of_separation=True, hroc_mps=None,
        d_thr_m=30.0, nmac_horizontal_m=30.0, nmac_vertical_m=30.0, encounter_window_m=287.2,
        miss_distance_nominal_m=20.0, t_cpa_nominal_s=26.0, duration_s=36.0,
        cbf_active_fraction=0.0, qp_infeasible_steps=0, h_max=math.nan, setpoint_clips=0,
    )
    text = r.to_json()
    assert text == r.to_json()
    data = json.loads(text)
    assert data["outcome"] == "NMAC" and data["h_max"] is None
    back = EncounterResult.from_dict(data)
    assert back.outcome is Outcome.NMAC and back.separation_min_m == 19.5
