"""The multi-rate loop against a kinematic ownship double (the embedded ownship has its own tests)."""

from __future__ import annotations

import pytest

from encounters.core.cards import load_card
from encounters.core.loop import run_encounter
from encounters.core.results import Outcome
from tests.unit.encounters.doubles import KinematicOwnshipDouble


def _double_factory(**kwargs):
    made = []

    def factory(card, seeds):
        made.append(KinematicOwnshipDouble(**kwargs))
        return made[-1]

    factory.made = made
    return factory


def test_nominal_e1_loses_separation_and_rates_are_exact() -> None:
    factory = _double_factory()
    card = load_card("E1")
    run = run_encounter(card, policy="nominal", run_index=0, ownship_factory=factory)
    r = run.result
    assert r.outcome is Outcome.NMAC
    assert r.separation_min_m < card.cbf.d_thr_m
    assert abs(r.separation_min_m - r.miss_distance_nominal_m) < 2.0
    assert r.hroc_mps == pytest.approx(-20.0, abs=1.5)
    ticks = [t for t, _ in factory.made[0].setpoints]
    # 50 Hz control on the 600 Hz tick
    assert all(b - a == 12 for a, b in zip(ticks, ticks[1:], strict=False))
    assert factory.made[0].closed
    t = run.log.column("t_s")
    assert t[1] - t[0] == pytest.approx(1 / 50)


def test_same_seed_same_result_bytes() -> None:
    card = load_card("E3")
    a = run_encounter(card, "nominal", 3, ownship_factory=_double_factory()).result.to_json()
    b = run_encounter(card, "nominal", 3, ownship_factory=_double_factory()).result.to_json()
    c = run_encounter(card, "nominal", 4, ownship_factory=_double_factory()).result.to_json()
    assert a == b
    assert a != c


def test_autopilot_fault_ends_the_run_with_an_outcome() -> None:
    factory = _double_factory(fail_at_tick=600)
    run = run_encounter(load_card("E1"), "nominal", 0, ownship_factory=factory)
    assert run.result.outcome is Outcome.AUTOPILOT_FAULT
    assert "link_lost" in run.result.message
    assert factory.made[0].closed
