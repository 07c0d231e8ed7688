"""Named, joint defensive proposals of an encounter model: densities, weights, estimates, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from encounters.campaign import importance as imp
from encounters.campaign.encounter_model import load_model
from encounters.cli import main
from encounters.core.errors import CardError

DATA = Path(__file__).resolve().parent / "data"
SHORT = DATA / "suas_short.toml"


def _draws(name: str, n: int, seed: int) -> tuple[list[imp.Sample], np.ndarray]:
    model = load_model(SHORT).with_proposal(name)
    samples = imp.draw_samples(model, n, seed=seed, proposal=True)
    return samples, np.array([s.weight for s in samples])


def test_named_proposal_keeps_the_target_and_bounds_every_weight():
    base = load_model(SHORT)
    nmac = base.with_proposal("nmac")
    assert nmac.proposal_mix == 0.95
    samples, w = _draws("nmac", 3000, seed=21)
    for s in samples[:50]:  # the target density is the model's, whichever proposal drew it
        assert nmac.log_density(s.draw) == base.log_density(s.draw) == s.log_target
    assert w.max() <= 1.0 / (1.0 - 0.95) + 1e-9
    assert w.mean() == pytest.approx(1.0, abs=0.08)  # E_q[p / q] = 1: q is normalised
    # the joint mixture's density by hand for one draw
    d = samples[0].draw
    lq = sum(v.log_pdf(d, proposal=True) for v in nmac.variables)
    assert samples[0].log_proposal == pytest.approx(
        float(np.logaddexp(math.log(0.95) + lq, math.log(0.05) + base.log_density(d))))
    # the variables it does not name are drawn from the model
    assert nmac.variable("approach_angle_deg").mix == 0.0
    assert base.variable("approach_angle_deg").mix == 0.5


def test_nmac_proposal_estimates_exact_probabilities_near_and_far():
    """Without flying: events with exact target probabilities (uniform miss distances). Inside
    the concentrated region the standard error is far below plain Monte Carlo's; a region the
    proposal thins out (60-100 m) and one it leaves to the model (beyond 100 m) are unbiased."""
    samples, w = _draws("nmac", 4000, seed=22)
    miss = np.array([s.draw["intruder.miss_distance_m"] for s in samples])
    vert = np.abs(np.array([s.draw["vertical_miss_m"] for s in samples]))
    near = (miss < 30.0) & (vert < 30.0)
    far = (miss > 60.0) & (miss < 100.0) & (vert < 30.0)
    for event, exact, gain in ((near, 30.0 / 500 * 60.0 / 110, 9.0), (far, 40.0 / 500 * 60.0 / 110, 3.0),
                               (miss > 100.0, 0.8, 0.0)):
        r = imp.weighted_rate(w, event)
        assert abs(r.estimate - exact) < 3.0 * r.std_error
        if gain:
            assert r.std_error < math.sqrt(exact * (1 - exact) / w.size / gain)


def test_default_proposal_is_unchanged_by_the_named_ones():
    a = imp.draw_samples(load_model(SHORT), 20, seed=5, proposal=True)
    b = imp.draw_samples(load_model(SHORT).with_proposal("default"), 20, seed=5, proposal=True)
    assert [(s.draw, s.log_proposal) for s in a] == [(s.draw, s.log_proposal) for s in b]
    assert load_model(SHORT).proposal_mix == 1.0


def test_unknown_named_proposal_one_line_exit_2_nothing_written(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sample", str(SHORT), "--n", "3", "--proposal", "nope", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "suas_short.toml" in err and "proposals" in err and "nmac" in err
    assert not out.exists()


def test_sample_cli_records_the_named_proposal(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sample", "suas", "--n", "6", "--proposal", "nmac", "--seed", "3", "--out", str(out)]) == 0
    assert "proposal nmac, weighted" in capsys.readouterr().out
    assert json.loads((out / imp.SAMPLE_META).read_text())["args"]["proposal"] == "nmac"
    plain = tmp_path / "d"
    assert main(["sample", "suas", "--n", "2", "--proposal", "--out", str(plain)]) == 0
    assert json.loads((plain / imp.SAMPLE_META).read_text())["args"]["proposal"] is True


def _with(tmp_path: Path, old: str, new: str) -> Path:
    text = SHORT.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(("old", "new", "key"), [
    ('[proposals.nmac.variables.vertical_miss_m]', '[proposals.nmac.variables.vertical_mis]',
     "proposals.nmac.variables.vertical_mis"),
    ("[proposals.los]\nmix = 0.95", "[proposals.los]\nmix = 0.0", "proposals.los.mix"),
    ("low = -30.0\nhigh = 30.0\nmix = 0.95", "low = -60.0\nhigh = 30.0\nmix = 0.95",
     "proposals.nmac.variables.vertical_miss_m"),
    ("[proposals.los]\nmix = 0.95\nreason", "[proposals.los]\nmix = 0.95\nresn", "proposals.los.resn"),
    ("[proposals.los]", "[proposals.default]", "proposals.default"),
])
def test_bad_named_proposals_are_refused_by_key(tmp_path, old, new, key):
    with pytest.raises(CardError) as err:
        load_model(_with(tmp_path, old, new))
    assert err.value.key == key and str(tmp_path / "bad.toml") in str(err.value)


def test_a_narrower_concentrated_support_keeps_the_weights_bounded():
    v = load_model(SHORT).with_proposal("nmac").variable("vertical_miss_m")
    x = np.linspace(-55.0, 55.0, 22_001)
    q = np.exp([v.log_pdf({v.name: t}, proposal=True) for t in x])
    p = np.exp([v.log_pdf({v.name: t}) for t in x])
    assert np.trapezoid(q, x) == pytest.approx(1.0, abs=1e-3)
    assert np.max(p / q) == pytest.approx(1.0 / (1.0 - v.mix))  # outside [-30, 30]


def test_drawn_values_carry_three_decimals_and_the_card_is_the_draw(tmp_path, capsys):
    import tomllib

    out = tmp_path / "r"
    assert main(["sample", "suas", "--n", "5", "--proposal", "nmac", "--out", str(out)]) == 0
    samples = imp.read_samples(out)
    model = load_model("suas").with_proposal("nmac")
    for s in samples:
        card = tomllib.loads((out / "cards" / f"{s.card_id}.toml").read_text())
        assert card["intruder"]["speed_mps"] == s.draw["intruder.speed_mps"]
        for v in model.continuous:
            assert float(s.draw[v.name]) == round(float(s.draw[v.name]), 3)
        typed = {v.name: s.draw[v.name] if v.categorical else float(s.draw[v.name]) for v in model.variables}
        assert model.log_density(typed) == s.log_target
        assert model.log_density(typed, proposal=True) == s.log_proposal


def test_study_proposal_predicts_from_a_pilot_and_refuses_another_target(tmp_path, capsys, monkeypatch):
    """A plain Monte Carlo pilot flown with the run_double TEST DOUBLE (nominal separation =
    nominal miss distance, so its loss of separation is miss < 30 m at any height): the `los`
    proposal, concentrated on small miss distances, is predicted to save runs on it; the
    `nmac` proposal, which also concentrates the vertical miss the double ignores, is not; a
    pilot of another target is refused."""
    import sys

    from benchmarks import study_proposal
    from encounters.campaign.batch import BatchSpec, run_batch
    from tests.unit.encounters.run_double import RUN_FUNCTION

    model = load_model("suas")
    pilot = tmp_path / "pilot"
    samples = imp.draw_samples(model, 150, seed=2)
    paths, _ = imp.write_samples(model, samples, pilot, {"args": {}})
    run_batch(BatchSpec(cards=tuple(str(x) for x in paths), runs=1, policies=("nominal",), keep_logs=0),
              pilot / imp.RUNS_DIR, workers=0, run_fn=RUN_FUNCTION, progress=False, echo=lambda t: None)

    def saved(name: str) -> tuple[int, float]:
        monkeypatch.setattr(sys, "argv", ["x", "suas", "--proposal", name, str(pilot)])
        study_proposal.main()
        row = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| nominal | loss_of")][0]
        return int(row.split("|")[3]), float(row.split("|")[5].strip().rstrip("x"))

    fails, los = saved("los")
    assert fails >= 3 and los > 5.0
    assert saved("nmac")[1] < los / 2
    other = tmp_path / "other.toml"
    text = \
        (Path(__file__).resolve().parents[3] / "encounters/campaign/encounter_models/suas.toml").read_text()
    other.write_text(text.replace("low = 5.0\nhigh = 10.0", "low = 4.0\nhigh = 10.0", 1))
    monkeypatch.setattr(sys, "argv", ["x", str(other), str(pilot)])
    with pytest.raises(SystemExit, match="another target"):
        study_proposal.main()
