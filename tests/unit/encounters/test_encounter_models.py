"""Encounter models: densities, draws, cards (checked by the card loader), bad files, ``sample``."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from encounters.campaign import importance as imp
from encounters.campaign.encounter_model import (
    CLIMB_LAG_S,
    Marginal,
    builtin_model_ids,
    card_toml,
    load_model,
    validate_card,
)
from encounters.cli import main
from encounters.core.cards import INTRUDER_PLATFORMS, card_from_mapping
from encounters.core.errors import CardError

DATA = Path(__file__).parent / "data"
SHORT = DATA / "suas_short.toml"


def test_shipped_models_name_their_sources_and_reasons():
    assert {"suas", "crewed_fixed_wing"} <= set(builtin_model_ids())
    for name in ("suas", "crewed_fixed_wing"):
        m = load_model(name)
        assert m.sources and m.nmac
        assert all(v.reason.strip() for v in m.variables)


@pytest.mark.parametrize("marginal", [
    Marginal("uniform", low=2.0, high=7.0),
    Marginal("normal", low=0.0, high=500.0, mean=0.0, std=30.0),
    Marginal("normal", low=18.0, high=30.0, mean=24.0, std=3.0),
])
def test_densities_integrate_to_one(marginal):
    x = np.linspace(marginal.low, marginal.high, 20_001)
    pdf = np.exp([marginal.log_pdf(v) for v in x])
    assert np.trapezoid(pdf, x) == pytest.approx(1.0, abs=1e-4)
    assert marginal.log_pdf(marginal.high + 1.0) == -math.inf


def test_proposal_mixture_density_integrates_to_one_and_bounds_weights():
    v = load_model("suas").variable("intruder.miss_distance_m")
    x = np.linspace(0.0, 500.0, 20_001)
    q = np.exp([v.log_pdf({v.name: t}, proposal=True) for t in x])
    p = np.exp([v.log_pdf({v.name: t}) for t in x])
    assert np.trapezoid(q, x) == pytest.approx(1.0, abs=1e-4)
    assert np.max(p / q) <= 1.0 / (1.0 - v.mix) + 1e-9


def test_truncated_normal_draws_have_the_truncated_mean():
    m = Marginal("normal", low=20.0, high=40.0, mean=24.0, std=6.0)
    rng = np.random.default_rng(3)
    xs = np.array([m.draw(rng) for _ in range(8_000)])
    a, b = (20.0 - 24.0) / 6.0, (40.0 - 24.0) / 6.0
    phi = lambda z: math.exp(-z * z / 2) / math.sqrt(2 * math.pi)  # noqa: E731
    cdf = lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2)))  # noqa: E731
    mass = cdf(b) - cdf(a)
    mean = 24.0 + 6.0 * (phi(a) - phi(b)) / mass
    var = 36.0 * (1 + (a * phi(a) - b * phi(b)) / mass - ((phi(a) - phi(b)) / mass) ** 2)
    assert abs(xs.mean() - mean) < 5 * math.sqrt(var / xs.size)
    assert xs.var() == pytest.approx(var, rel=0.1)
    assert xs.min() >= 20.0 and xs.max() <= 40.0


def test_every_drawn_card_is_valid_and_round_trips():
    m = load_model("suas")
    samples = imp.draw_samples(m, 30, seed=11) + imp.draw_samples(m, 30, seed=12, proposal=True)
    geometries = set()
    for s in samples:
        data = m.card_mapping(s.draw, s.card_id, s.seed)
        card = card_from_mapping(data, "<test>")
        assert tomllib.loads(card_toml(data, "header")) == data
        assert card.intruder.miss_distance_m == s.draw["intruder.miss_distance_m"]
        # the card's offset is the start's: the vertical miss at CPA minus rate x (time to CPA
        # less the platform's climb lag)
        lag = CLIMB_LAG_S[str(s.draw["intruder.platform"])]
        t_ramp = s.draw["intruder.time_to_cpa_s"] - lag
        dz = s.draw["vertical_miss_m"] - s.draw["vertical_rate_mps"] * t_ramp
        assert card.intruder.vertical_offset_m == pytest.approx(abs(dz), abs=1e-6)
        assert card.intruder.horizon == ("above" if dz >= 0 else "below")
        geometries.add(card.intruder.geometry)
    assert geometries == {"head-on", "overtake", "crossing"}


def test_draws_are_deterministic_and_independent_of_n():
    m = load_model("suas")
    a = imp.draw_samples(m, 5, seed=4, proposal=True)
    b = imp.draw_samples(m, 9, seed=4, proposal=True)
    assert [s.draw for s in a] == [s.draw for s in b[:5]]
    assert [s.weight for s in a] == [s.weight for s in b[:5]]


def test_set_holds_a_variable_and_refuses_derived_keys():
    m = load_model("suas", ["intruder.time_to_cpa_s=40.0", "perception.mode=truth"])
    s = imp.draw_samples(m, 3, seed=0)
    assert all(x.draw["intruder.time_to_cpa_s"] == 40.0 for x in s)
    assert m.card["perception"]["mode"] == "truth"
    with pytest.raises(CardError, match="approach_angle_deg"):
        load_model("suas", ["intruder.geometry=head-on"])
    with pytest.raises(CardError, match=r"outside the model's support.*allowed: \[\d"):
        load_model("suas", ["intruder.time_to_cpa_s=5.0"])
    with pytest.raises(CardError, match=r"allowed: \[3, 18\] \(multirotor\), \[22, 30\] \(vtol\)"):
        load_model("suas", ["intruder.speed_mps=999"])
    with pytest.raises(CardError, match="allowed: 'multirotor', 'vtol'"):
        load_model("suas", ['intruder.platform="jet"'])


def _bad_model(tmp_path: Path, old: str, new: str) -> Path:
    text = (DATA / "suas_short.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(("old", "new", "key"), [
    ('reason = "Symmetric: either side', 'resn = "Symmetric: either side', "variable[7].resn"),
    ("std = 50.0, low = 0.0, high = 180.0", "std = 50.0, low = -10.0, high = 180.0",
     "variable[4].proposal"),
    ('[model]\nname = "suas-short"', '[proposal]\nmix = 1.5\n\n[model]\nname = "suas-short"',
     "proposal.mix"),
    ('kind = "uniform"\nlow = 5.0', 'kind = "beta"\nlow = 5.0', "variable[2].kind"),
    ("low = 60.0\nhigh = 120.0", "low = 1.0\nhigh = 120.0", "ownship.altitude_m"),
    ('[model]\nname = "suas-short"', '[model]\nname = "a/b"', "model.name"),
])
def test_bad_model_files_are_refused_by_key(tmp_path, old, new, key):
    with pytest.raises(CardError) as err:
        load_model(_bad_model(tmp_path, old, new))
    assert err.value.key == key and str(tmp_path / "bad.toml") in str(err.value)


def test_sample_cli_bad_model_one_line_exit_2_nothing_written(tmp_path, capsys):
    bad = _bad_model(tmp_path, "weights = [0.5, 0.5]", "weights = [0.5]")
    out = tmp_path / "out"
    assert main(["sample", str(bad), "--n", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.toml" in err and "weights" in err
    assert not out.exists()
    (tmp_path / "not.toml").write_text("[model\n")
    assert main(["sample", str(tmp_path / "not.toml"), "--n", "3", "--out", str(out)]) == 2
    assert "not valid TOML" in capsys.readouterr().err and not out.exists()


def test_sample_cli_writes_valid_cards_and_weights(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sample", "suas", "--n", "12", "--proposal", "--seed", "5", "--out", str(out)]) == 0
    cards = sorted((out / "cards").glob("*.toml"))
    assert len(cards) == 12
    from encounters.core.cards import load_card

    rows = (out / "samples.csv").read_text().splitlines()
    assert len(rows) == 13 and rows[0].endswith("log_target,log_proposal,weight")
    for path, row in zip(cards, rows[1:], strict=True):
        card = load_card(path)
        assert row.split(",")[1] == card.id
        assert card.runs == 1 and not card.randomise
    again = tmp_path / "t"
    assert main(["sample", "suas", "--n", "12", "--proposal", "--seed", "5", "--out", str(again)]) == 0
    assert [p.read_bytes() for p in cards] == [p.read_bytes() for p in sorted((again / "cards").glob("*"))]
    # the same directory with other arguments is refused
    assert main(["sample", "suas", "--n", "13", "--out", str(out)]) == 2


def test_crewed_model_cards_are_written_and_fly_once_c172_exists(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["sample", "crewed_fixed_wing", "--n", "4", "--out", str(out)]) == 0
    cards = sorted((out / "cards").glob("*.toml"))
    assert len(cards) == 4
    data = tomllib.loads(cards[0].read_text())
    assert data["intruder"]["platform"] == "c172" and 45.0 <= data["intruder"]["speed_mps"] <= 60.0
    if "c172" not in INTRUDER_PLATFORMS:
        assert validate_card(data, "<test>") is None
        pytest.skip("platform c172 is not registered with the card loader in this build: the "
                    "crewed cards are written but cannot be flown")
    from encounters.core.loop import run_encounter

    card = card_from_mapping(data, str(cards[0]))
    card = dataclasses.replace(card, perception=dataclasses.replace(card.perception, mode="truth"),
                               intruder=dataclasses.replace(card.intruder, time_to_cpa_s=6.0),
                               thresholds=dataclasses.replace(card.thresholds, run_after_cpa_s=1.0))
    result = run_encounter(card, policy="nominal").result
    assert result.outcome.value != "ERROR"
    miss = data["intruder"]["miss_distance_m"]
    assert result.separation_min_m == pytest.approx(miss, abs=30.0 + 0.1 * miss)


def test_crewed_model_cards_are_judged_by_the_crewed_traffic_standards():
    from encounters.core.cards import card_from_mapping

    m = load_model("crewed_fixed_wing")
    s = imp.draw_samples(m, 3, seed=2)
    for x in s:
        card = card_from_mapping(m.card_mapping(x.draw, x.card_id, x.seed), m.source)
        assert (card.standards.well_clear, card.standards.nmac) == ("astm-f3442", "astm-f3442")
    # the small-drone model keeps the UA-vs-UA volumes
    small = load_model("suas")
    card = card_from_mapping(small.card_mapping(imp.draw_samples(small, 1, seed=2)[0].draw, "a", 1),
                             small.source)
    assert (card.standards.well_clear, card.standards.nmac) == ("ua-ua", "ua-ua")
