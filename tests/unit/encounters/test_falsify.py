"""Falsification search, with the run_double TEST DOUBLE as the per-run function.

With the double a nominal run's separation is its nominal miss distance, so on the wide card
(miss distance uniform on [0, 1000] m) a failure (NMAC, < 30 m) is 3 % of plain Monte Carlo
draws and the search must find it far more often.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from encounters.campaign.falsify import (
    FalsifySpec,
    failure_score,
    load_search_space,
    model_of_card,
    run_search,
)
from encounters.cli import main
from encounters.core.cards import load_card
from encounters.core.errors import VisafeSimError
from tests.unit.encounters.run_double import RUN_FUNCTION, fake_run_encounter

DATA = Path(__file__).parent / "data"
WIDE = str(DATA / "falsify_wide.toml")


def _spec(**kw):
    base = {"target": WIDE, "budget": 200, "population": 40, "policy": "nominal", "seed": 3}
    return FalsifySpec(**{**base, **kw})


def test_search_space_of_a_card_is_its_randomise_box():
    m = model_of_card("E1-above")
    assert [v.name for v in m.variables] == ["intruder.miss_distance_m", "intruder.time_to_cpa_s"]
    assert m.variable("intruder.miss_distance_m").marginals[0][1].kind == "normal"
    assert load_search_space("suas").name == "suas"

def test_a_card_without_randomise_has_nothing_to_search(tmp_path):
    text = (DATA / "falsify_wide.toml").read_text()
    path = tmp_path / "fixed.toml"
    path.write_text(text[:text.index("[randomise]")])
    with pytest.raises(Exception, match="randomises nothing"):
        model_of_card(str(path))


def test_cross_entropy_finds_failures_far_more_often_than_monte_carlo(tmp_path):
    ce = run_search(_spec(), tmp_path / "ce", workers=0, run_fn=RUN_FUNCTION)
    mc = run_search(_spec(method="mc"), tmp_path / "mc", workers=0, run_fn=RUN_FUNCTION)
    assert len(ce.runs) == len(mc.runs) == 200
    assert ce.failures_per_1000 >= 3 * max(mc.failures_per_1000, 5.0)
    best = ce.most_likely_failure
    assert best is not None and best.draw["intruder.miss_distance_m"] < 30.0
    summary = json.loads((tmp_path / "ce" / "summary.json").read_text())
    assert summary["failures"] == len(ce.failures)
    influence = {d["variable"]: d["distance"] for d in summary["parameter_influence"]}
    assert influence["intruder.miss_distance_m"] > influence["intruder.time_to_cpa_s"]
    # every failing card is written and replays as a failure
    cards = sorted((tmp_path / "ce" / "failures").glob("*.toml"))
    assert len(cards) == len(ce.failures)
    for path in cards[:5]:
        card = load_card(path)
        result = fake_run_encounter(card, "nominal", 0, card.seed).result
        assert failure_score(result, "nmac")[1]


def test_search_continues_and_refuses_other_arguments(tmp_path):
    out = tmp_path / "s"
    first = run_search(_spec(budget=80), out, workers=0, run_fn=RUN_FUNCTION)
    again = run_search(_spec(budget=80), out, workers=0, run_fn=RUN_FUNCTION)
    assert [(r.card_id, r.score) for r in first.runs] == [(r.card_id, r.score) for r in again.runs]
    with pytest.raises(VisafeSimError, match="seed"):
        run_search(_spec(budget=80, seed=4), out, workers=0, run_fn=RUN_FUNCTION)
    longer = run_search(_spec(budget=120), out, workers=0, run_fn=RUN_FUNCTION)
    fresh = run_search(_spec(budget=120), tmp_path / "fresh", workers=0, run_fn=RUN_FUNCTION)
    assert [(r.card_id, r.score) for r in longer.runs] == [(r.card_id, r.score) for r in fresh.runs]
    assert [r.card_id for r in longer.runs[:80]] == [r.card_id for r in first.runs]


def test_bad_arguments_are_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["falsify", WIDE, "--budget", "10", "--failure", "crash", "--out", str(out)]) == 2
    assert "--failure" in capsys.readouterr().err and not out.exists()
    assert main(["falsify", WIDE, "--budget", "10", "--out", str(out), "--run-function", "no:such"]) == 2
    assert not out.exists()
    assert main(["falsify", WIDE, "--budget", "10", "--out", str(out), "--workers", "-1"]) == 2
    assert not out.exists()
    (tmp_path / "file").write_text("")
    assert main(["falsify", WIDE, "--budget", "10", "--out", str(tmp_path / "file")]) == 2
    assert main(["sample", "suas", "--n", "2", "--out", str(tmp_path / "file" / "x")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_cli_writes_summary_report_and_replayable_failures(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parents[3])
    out = tmp_path / "f"
    assert main(["falsify", WIDE, "--budget", "80", "--population", "20", "--policy", "nominal",
                 "--out", str(out), "--workers", "0", "--no-progress", "--run-function", RUN_FUNCTION]) == 0
    text = capsys.readouterr().out
    assert "runs to the first failure" in text and "most likely failure" in text
    assert (out / "report.html").stat().st_size > 10_000
    assert (out / "runs.csv").read_text().count("\n") == 81
    # the batch report over every generation's runs, with the search's sections first
    page = (out / "report.html").read_text()
    assert page.index("Most likely failure") < page.index("Which parameters matter") < \
        page.index("Table II") < page.index("Every scenario")
    assert "target P" in page and "runs        80 " in page
    assert "finished    80 runs (nominal 80, visafe 0)" in page


def test_failure_scores():
    class R:
        separation_min_m, vertical_separation_at_cpa_m = 20.0, 5.0
        nmac_horizontal_m = nmac_vertical_m = d_thr_m = 30.0
        nmac, loss_of_separation, qp_infeasible_steps = True, True, 0

    assert failure_score(R, "nmac") == (pytest.approx(2 / 3), True)
    assert failure_score(R, "los")[1] and not failure_score(R, "infeasible")[1]
    assert failure_score(R, "infeasible")[0] > 1.0


def test_the_search_runs_estimate_the_target_failure_probability(tmp_path):
    """Weighted by target / the density each run was drawn from, the CE runs estimate the
    failure probability under the card's box: with the double exactly 30 / 1000."""
    from encounters.campaign.falsify import search_runs_from_csv, target_failure_rate

    ce = run_search(_spec(budget=400), tmp_path / "ce", workers=0, run_fn=RUN_FUNCTION)
    summary = json.loads((tmp_path / "ce" / "summary.json").read_text())
    runs = search_runs_from_csv(ce.model, (tmp_path / "ce" / "runs.csv").read_text())
    assert [(g, f) for g, _, f, _ in runs] == [(r.generation, r.failed) for r in ce.runs]
    p, se, n = target_failure_rate(ce.model, "ce", summary["densities"], runs)
    assert n == 400 and abs(p - 0.03) < 3.0 * se
    assert ce.failures_per_1000 > 3 * 30.0  # the raw fraction is not the target's
    # a Monte Carlo search's estimate is its plain failure fraction
    assert target_failure_rate(ce.model, "mc", summary["densities"], runs)[0] == len(ce.failures) / 400


def _run(generation, score, log_target=0.0):
    """A flown run of a search (no result): score None is an error run."""
    from encounters.campaign.falsify import SearchRun

    failed = None if score is None else score <= 1.0
    return SearchRun(generation, f"c{generation}-{score}", Path("x.toml"), {}, log_target, score,
                     failed, "ok", None)


def test_archive_elites_are_the_lowest_scores_of_every_generation_so_far():
    from encounters.campaign.falsify import select_elites

    earlier = [_run(0, 0.2), _run(0, 0.4), _run(0, 5.0)]
    last = [_run(1, 0.9), _run(1, 1.5), _run(1, 3.0), _run(1, None)]
    flown = earlier + last
    assert [r.score for r in select_elites("archive", last, flown, 3)] == [0.2, 0.4, 0.9]
    # the rule before knew only the last generation
    assert [r.score for r in select_elites("generation", last, flown, 3)] == [0.9, 1.5, 3.0]
    # ... and, with enough failures in it, took those of highest target density, not the deepest
    last = [_run(1, 0.9, log_target=-1.0), _run(1, 0.1, log_target=-2.0), _run(1, 0.5, log_target=-3.0)]
    assert [r.score for r in select_elites("generation", last, earlier + last, 2)] == [0.9, 0.1]
    assert [r.score for r in select_elites("archive", last, earlier + last, 2)] == [0.1, 0.2]


def test_a_search_stored_before_the_elites_option_continues_under_its_rule(tmp_path):
    out = tmp_path / "s"
    first = run_search(_spec(budget=40, elites="generation"), out, workers=0, run_fn=RUN_FUNCTION)
    stored = json.loads((out / "falsify.json").read_text())
    del stored["elites"]
    (out / "falsify.json").write_text(json.dumps(stored))
    with pytest.raises(VisafeSimError, match="elites = 'generation'"):
        run_search(_spec(budget=80), out, workers=0, run_fn=RUN_FUNCTION)
    longer = run_search(_spec(budget=160, elites="generation"), out, workers=0, run_fn=RUN_FUNCTION)
    assert [r.draw for r in longer.runs[:40]] == [r.draw for r in first.runs]
    # generation 0 is the same Monte Carlo draw; later ones differ between the rules
    other = run_search(_spec(budget=160), tmp_path / "a", workers=0, run_fn=RUN_FUNCTION)
    assert [r.draw for r in other.runs[:40]] == [r.draw for r in longer.runs[:40]]
    assert [r.draw for r in other.runs[40:]] != [r.draw for r in longer.runs[40:]]
    with pytest.raises(VisafeSimError, match="--elites"):
        _spec(elites="best")
