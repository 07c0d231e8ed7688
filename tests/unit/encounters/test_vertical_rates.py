"""Vertical rates and manoeuvres drawn by encounter models: the path rule, exact densities,
cards that validate and fly, refusals of bad model files."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from encounters.campaign import importance as imp
from encounters.campaign.encounter_model import (
    CLIMB_LAG_S,
    Marginal,
    Variable,
    card_toml,
    load_model,
    models_dir,
)
from encounters.cli import main
from encounters.core.cards import card_from_mapping
from encounters.core.errors import CardError

SUAS = (models_dir() / "suas.toml").read_text()


def _rate_variable(floor: float, ceiling: float, after: float, marginal: Marginal | None = None,
                   proposal: Marginal | None = None, mix: float = 0.0) -> Variable:
    m = marginal or Marginal("uniform", low=-50.0, high=50.0)
    return Variable("vertical_rate_mps", "", (("", m),), (("", proposal or m),), "test", mix,
                    floor_m=floor, ceiling_m=ceiling, after_cpa_s=after)


@settings(max_examples=300, deadline=None)
@given(own=st.floats(20.0, 300.0), dz=st.floats(-15.0, 15.0), t_cpa=st.floats(1.0, 120.0),
       after=st.floats(0.0, 60.0), floor=st.floats(0.0, 4.9), height=st.floats(1.0, 400.0),
       u=st.floats(0.0, 1.0))
def test_every_rate_in_the_bounds_keeps_the_whole_path_in_the_band(own, dz, t_cpa, after, floor,
                                                                    height, u):
    """Any rate the truncation allows keeps start, CPA and end inside [floor, ceiling]; a rate
    just beyond a bound leaves it (the bounds are the exact set, not a subset)."""
    ceiling = own + 15.0 + height
    v = _rate_variable(floor, ceiling, after)
    draw = {"ownship.altitude_m": own, "vertical_miss_m": dz, "intruder.time_to_cpa_s": t_cpa}
    lo, hi = v.bounds(draw)
    h_cpa = own + dz
    assert lo < 0.0 < hi

    def inside(rate: float, tol: float) -> bool:
        return all(floor - tol <= h <= ceiling + tol
                   for h in (h_cpa - rate * t_cpa, h_cpa, h_cpa + rate * after))

    for rate in (lo, hi, lo + u * (hi - lo)):
        assert inside(rate, 1e-9)
    assert not inside(hi + 1e-6, 0.0)
    assert not inside(lo - 1e-6, 0.0)


def _start_and_end(data: dict) -> tuple[float, float]:
    intr = data["intruder"]
    own = data["ownship"]["altitude_m"]
    start = own + (intr["vertical_offset_m"] if intr["horizon"] == "above" else -intr["vertical_offset_m"])
    climbs = [s for s in intr.get("manoeuvre", []) if s["kind"] == "climb"]
    return start, climbs[0]["altitude_m"] if climbs else start


@pytest.mark.parametrize(("model", "proposal", "floor", "ceiling"), [
    ("suas", "default", 10.0, 200.0), ("suas", "nmac", 10.0, 200.0),
    ("crewed_fixed_wing", "default", 30.0, 250.0)])
def test_every_drawn_start_and_end_stays_in_the_band(model, proposal, floor, ceiling):
    m = load_model(model).with_proposal(proposal)
    samples = imp.draw_samples(m, 1500, seed=21, proposal=proposal != "default")
    rates = []
    for k, s in enumerate(samples):
        data = m.card_mapping(s.draw, s.card_id, s.seed)
        start, end = _start_and_end(data)
        assert floor <= start <= ceiling and floor <= end <= ceiling
        # the start lies on the straight line through the CPA point at the drawn rate, less
        # the platform's climb lag (the airframe flies level that long before it follows)
        h_cpa = s.draw["ownship.altitude_m"] + s.draw["vertical_miss_m"]
        rate, t_cpa = s.draw["vertical_rate_mps"], s.draw["intruder.time_to_cpa_s"]
        lag = CLIMB_LAG_S[str(s.draw["intruder.platform"])]
        assert start == pytest.approx(h_cpa - rate * (t_cpa - lag), abs=1e-6)
        rates.append(rate)
        if k < 40:  # the card loader accepts them (segments inside the platform's limits)
            card_from_mapping(data, "<test>")
            assert tomllib.loads(card_toml(data, "h")) == data
    # the truncation binds (low CPA points cannot climb far) but most draws keep their spread
    assert np.std(rates) > 0.5


def test_truncated_rate_density_integrates_to_one_and_matches_scipy():
    m = Marginal("normal", low=-1.5, high=2.5, mean=0.0, std=1.0)
    q = Marginal("normal", low=-1.5, high=2.5, mean=1.0, std=0.3)
    v = _rate_variable(10.0, 200.0, 10.0, m, q, mix=0.6)
    for own, dz, t_cpa in ((60.0, -45.0, 45.0), (90.0, 0.0, 30.0), (120.0, 55.0, 38.0)):
        draw = {"ownship.altitude_m": own, "vertical_miss_m": dz, "intruder.time_to_cpa_s": t_cpa}
        lo, hi = v.bounds(draw)
        a, b = max(lo, -1.5), min(hi, 2.5)
        for proposal in (False, True):
            total, _ = integrate.quad(lambda x, p=proposal, d=draw: math.exp(
                v.log_pdf({**d, "vertical_rate_mps": x}, p)), a, b, limit=200)
            assert total == pytest.approx(1.0, abs=1e-7)
        ref = stats.truncnorm((a - 0.0) / 1.0, (b - 0.0) / 1.0, loc=0.0, scale=1.0)
        for x in np.linspace(a, b, 7):
            assert v.log_pdf({**draw, "vertical_rate_mps": x}) == pytest.approx(ref.logpdf(x), abs=1e-9)
        assert v.log_pdf({**draw, "vertical_rate_mps": b + 1e-3}) == -math.inf
        # draws follow the truncated distribution (one uniform per draw, inverse CDF)
        rng = np.random.default_rng(5)
        xs = [float(v.draw_value(draw, rng)) for _ in range(3000)]
        assert min(xs) >= a and max(xs) <= b
        assert stats.kstest(xs, ref.cdf).pvalue > 1e-3


def test_model_log_density_carries_the_truncated_normaliser():
    """The rate's factor of a whole draw is the truncated normal's density, normalised over the
    rates allowed for that draw's CPA height and time (not over the marginal's support)."""
    m = load_model("suas")
    s = imp.draw_samples(m, 1, seed=3)[0]
    rate_var = m.variable("vertical_rate_mps")
    others = sum(v.log_pdf(s.draw) for v in m.variables if v.name != "vertical_rate_mps")
    lo, hi = rate_var.bounds(s.draw)
    marg = dict(rate_var.marginals)[str(s.draw["intruder.platform"])]
    a, b = max(lo, marg.low), min(hi, marg.high)
    ref = stats.truncnorm(a / marg.std, b / marg.std, scale=marg.std).logpdf(s.draw["vertical_rate_mps"])
    assert m.log_density(s.draw) == pytest.approx(others + ref, abs=1e-9)
    assert (a, b) != (marg.low, marg.high)  # this draw's truncation is narrower than the marginal


def test_a_drawn_card_with_a_climb_and_a_turn_validates_and_flies():
    """One short truth flight: the intruder climbs at the drawn rate through its drawn CPA point
    (the cards lead its altitude loop's lag) and turns onto the drawn course."""
    from encounters.core.geometry import intruder_course_rad
    from encounters.core.loop import run_encounter

    m = load_model("suas", ["perception.mode=truth", "intruder.platform=multirotor",
                            "manoeuvre=turn", "intruder.time_to_cpa_s=30.0"])
    s = next(x for x in imp.draw_samples(m, 60, seed=8) if abs(x.draw["vertical_rate_mps"]) > 0.5)
    data = m.card_mapping(s.draw, s.card_id, s.seed)
    kinds = [seg["kind"] for seg in data["intruder"]["manoeuvre"]]
    assert kinds == ["climb", "turn"]
    card = card_from_mapping(data, "<test>")
    run = run_encounter(card, policy="nominal")
    assert run.result.outcome.value != "ERROR"
    rows = run.log.as_array()
    log = {c: rows[:, k] for k, c in enumerate(run.log.columns)}
    t = np.asarray(log["t_s"])
    h = -np.asarray(log["int_d"])
    vz = -np.asarray(log["int_vd"])
    rate = s.draw["vertical_rate_mps"]
    h_cpa = s.draw["ownship.altitude_m"] + s.draw["vertical_miss_m"]
    i_cpa = int(np.argmin(abs(t - 30.0)))
    steady = (t > 5.0) & (t < 30.0)
    assert np.all(abs(vz[steady] - rate) < 0.05)
    assert abs(h[i_cpa] - h_cpa) < 0.3  # without the lead: 1 s x rate below it
    turn = data["intruder"]["manoeuvre"][1]
    assert turn["at_s"] == pytest.approx(30.0 - s.draw["manoeuvre_start_s"], abs=1e-3)
    course0 = math.degrees(intruder_course_rad(card))
    assert turn["heading_deg"] == pytest.approx(
        (course0 + s.draw["manoeuvre_heading_change_deg"] + 180.0) % 360.0 - 180.0, abs=1e-3)
    vn, ve = np.asarray(log["int_vn"])[-1], np.asarray(log["int_ve"])[-1]
    end_course = math.degrees(math.atan2(ve, vn))
    assert abs((end_course - turn["heading_deg"] + 180.0) % 360.0 - 180.0) < 2.0


def _bad(tmp_path: Path, old: str, new: str) -> Path:
    assert old in SUAS
    path = tmp_path / "bad.toml"
    path.write_text(SUAS.replace(old, new, 1))
    return path


RATE = "variable[9]"


@pytest.mark.parametrize(("old", "new", "key", "says"), [
    # a climb rate above the multirotor's 2.5 m/s (aircraft/manoeuvres.py LIMITS)
    ("std = 1.0\nlow = -1.5\nhigh = 2.5", "std = 1.0\nlow = -1.5\nhigh = 3.0",
     f"{RATE}.by.multirotor.high", "climbs faster than the multirotor"),
    ("std = 1.0\nlow = -1.5\nhigh = 2.5", "std = 1.0\nlow = -2.0\nhigh = 2.5",
     f"{RATE}.by.multirotor.low", "descends faster than the multirotor"),
    # rates of at least 0.5 m/s: a CPA point 15 m up, 45 s away, allows at most 0.11 m/s of climb
    ("std = 1.0\nlow = -1.5\nhigh = 2.5", "std = 1.0\nlow = 0.5\nhigh = 2.5",
     f"{RATE}.by.multirotor", "truncation can leave nothing"),
    # CPA points from 15 m: a floor at 20 m leaves some draws no path at all
    ("floor_m = 10.0", "floor_m = 20.0", f"{RATE}.floor_m", "strictly between"),
    ("floor_m = 10.0", "floor_m = 6.0", f"{RATE}.floor_m", "below the vtol's lowest altitude"),
    ("floor_m = 10.0\n", "", f"{RATE}.floor_m", "missing"),
    ('values = ["none", "turn"]', 'values = ["none", "loop"]', "variable[10].values", "not a manoeuvre"),
    ("low = 2.0\nhigh = 9.0", "low = 2.0\nhigh = 12.0", "variable[13]", "turns at most"),
    ("low = 5.0\nhigh = 20.0\nreason = \"The turn", "low = 5.0\nhigh = 35.0\nreason = \"The turn",
     "variable[11]", "least time to CPA"),
])
def test_bad_path_rules_are_refused_naming_the_key(tmp_path, old, new, key, says):
    with pytest.raises(CardError) as err:
        load_model(_bad(tmp_path, old, new))
    assert err.value.key == key and says in str(err.value)
    assert str(tmp_path / "bad.toml") in str(err.value)


def test_a_ceiling_that_lets_the_start_offset_pass_200_m_is_refused(tmp_path):
    """The crewed model descends at up to 5 m/s for 45 s: only the ceiling keeps its start
    within the card's 200 m of the ownship."""
    text = (models_dir() / "crewed_fixed_wing.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("ceiling_m = 250.0", "ceiling_m = 300.0", 1))
    with pytest.raises(CardError) as err:
        load_model(path)
    assert err.value.key == "variable[9].ceiling_m" and "at most 200 m" in str(err.value)


def test_sample_cli_refuses_a_climb_beyond_the_platform_one_line_exit_2(tmp_path, capsys):
    bad = _bad(tmp_path, "std = 1.5\nlow = -3.0\nhigh = 3.0", "std = 1.5\nlow = -3.0\nhigh = 4.0")
    out = tmp_path / "out"
    assert main(["sample", str(bad), "--n", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.toml" in err and f"{RATE}.by.vtol.high" in err
    assert "climbs faster than the vtol" in err and not out.exists()


def test_holding_the_rate_is_allowed_only_where_every_draw_allows_it():
    m = load_model("suas", ["vertical_rate_mps=0.0"])
    assert all(s.draw["vertical_rate_mps"] == 0.0 for s in imp.draw_samples(m, 5, seed=1))
    with pytest.raises(CardError, match="some draws allow only"):
        load_model("suas", ["vertical_rate_mps=2.0"])


def test_a_blunder_category_writes_a_blunder_segment_the_card_loader_accepts(tmp_path):
    path = _bad(tmp_path, 'values = ["none", "turn"]\nweights = [0.75, 0.25]',
                'values = ["none", "turn", "blunder"]\nweights = [0.5, 0.25, 0.25]')
    m = load_model(path, ["manoeuvre=blunder", "intruder.time_to_cpa_s=40.0"])
    for s in imp.draw_samples(m, 5, seed=2):
        data = m.card_mapping(s.draw, s.card_id, s.seed)
        segment = data["intruder"]["manoeuvre"][-1]
        assert segment["kind"] == "blunder" and "heading_deg" not in segment
        assert segment["at_s"] == pytest.approx(40.0 - s.draw["manoeuvre_start_s"], abs=1e-3)
        card = card_from_mapping(data, "<test>")
        assert card.intruder.manoeuvre[-1].kind == "blunder"


def test_a_named_proposal_of_the_rate_that_can_leave_nothing_is_refused(tmp_path):
    extra = ('\n[proposals.climbers]\nmix = 0.5\nreason = "test"\n'
             '[proposals.climbers.variables.vertical_rate_mps.multirotor]\n'
             'kind = "uniform"\nlow = 0.5\nhigh = 2.5\n'
             '[proposals.climbers.variables.vertical_rate_mps.vtol]\n'
             'kind = "uniform"\nlow = -3.0\nhigh = 3.0\n')
    path = tmp_path / "bad.toml"
    path.write_text(SUAS + extra)
    with pytest.raises(CardError) as err:
        load_model(path)
    assert err.value.key == "proposals.climbers.variables.vertical_rate_mps.multirotor"
    assert "truncation can leave nothing" in str(err.value)
