"""Geometry: the nominal plan's closest approach is where the card says; seeding is per run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from encounters.core.cards import load_card
from encounters.core.geometry import initial_conditions
from encounters.core.seeding import randomise, run_seeds


def _cpa(ic):  # straight-line closest approach of the nominal velocities
    p = ic.p_int_ned[:2] - ic.p_own_ned[:2]
    v = ic.v_int_ned[:2] - ic.v_own_ned[:2]
    t = -float(p @ v) / float(v @ v)
    return t, float(np.linalg.norm(p + v * t))


@pytest.mark.parametrize("card_id", ["E1", "E2", "E3-below", "E4", "E5"])
def test_nominal_cpa_matches_card(card_id: str) -> None:
    card = load_card(card_id)
    ic = initial_conditions(card)
    t, miss = _cpa(ic)
    assert math.isclose(t, card.intruder.time_to_cpa_s, rel_tol=1e-9)
    assert math.isclose(miss, card.intruder.miss_distance_m, rel_tol=1e-9)
    offset = -ic.p_int_ned[2] - (-ic.p_own_ned[2])
    assert offset == pytest.approx(10.0 if card.intruder.horizon == "above" else -10.0)
    # starts outside the intruder's reliable detection range d_max = 163.2 l
    d_max = 163.2 * (3.22 if card.intruder.platform == "vtol" else 1.76)
    assert np.linalg.norm(ic.p_int_ned[:2] - ic.p_own_ned[:2]) > d_max


def test_geometry_courses() -> None:
    head_on = initial_conditions(load_card("E1"))
    assert math.isclose(abs(head_on.chi_int_rad), math.pi)
    overtake = initial_conditions(load_card("E2"))
    assert overtake.chi_int_rad == pytest.approx(0.0)
    assert overtake.p_int_ned[0] > 0  # ahead on the corridor
    crossing = initial_conditions(load_card("E3"))
    assert crossing.chi_int_rad == pytest.approx(math.pi / 2)
    assert crossing.p_int_ned[1] < 0  # comes from the left (west) of a north-bound ownship


def test_miss_side() -> None:
    left = initial_conditions(load_card("E1", ["intruder.miss_side=left"]))
    right = initial_conditions(load_card("E1", ["intruder.miss_side=right"]))
    assert left.p_int_ned[1] < 0 < right.p_int_ned[1]


def test_randomisation_is_per_run_and_reproducible() -> None:
    card = load_card("E1")
    a = [randomise(card, run_seeds(card.seed, i).randomise).intruder.miss_distance_m for i in range(50)]
    b = [randomise(card, run_seeds(card.seed, i).randomise).intruder.miss_distance_m for i in range(50)]
    assert a == b
    assert len(set(a)) == 50
    assert min(a) >= 14.0 and max(a) <= 26.0
    assert np.mean(a) == pytest.approx(20.0, abs=1.0)
    other = randomise(card, run_seeds(card.seed + 1, 0).randomise).intruder.miss_distance_m
    assert other != a[0]
