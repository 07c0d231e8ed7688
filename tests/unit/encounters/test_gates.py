"""Gates never pass on nothing: check, rehearse and report on empty, undecided or unwritable input.

The per-run function is the run_double (nothing flies); "nothing ran" is read from the batch's
own progress line on stderr, which every batch prints before its first run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from encounters.campaign.store import STORE_FILE, ResultStore, StoreError
from encounters.campaign.tables import clopper_pearson
from encounters.cli import main
from encounters.core.cards import ExpectCard, load_card
from encounters.flighttest import checks
from encounters.flighttest.criteria import (
    EXIT_FAIL,
    EXIT_INCONCLUSIVE,
    EXIT_PASS,
    EXIT_USAGE,
    Verdict,
    _lower,
    _upper,
    combine,
    decide_at_most,
    runs_to_decide,
    runs_to_pass_without_events,
)
from encounters.flighttest.expectations import check_records, evaluate_expect, evaluate_plan_criteria
from tests.unit.encounters.run_double import RUN_FUNCTION, fake_run_encounter

FAST = ["--workers", "0", "--run-function", RUN_FUNCTION, "--no-progress"]
PLAIN = 'id = "plain"\nruns = 1\n\n[intruder]\ntime_to_cpa_s = 10.0\n'


def _results(n, card="E1-above", policy="visafe"):
    c = load_card(card)
    return [fake_run_encounter(c, policy, i, c.seed).result for i in range(n)]


def _with_nmac(results, k):
    """The results with the first k turned into NMACs and the rest not."""
    return [dataclasses.replace(r, nmac=i < k) for i, r in enumerate(results)]


def _by_name(criteria):
    return {c.name: c for c in criteria}


def _nothing_flew(err: str) -> bool:
    return "batch:" not in err


# -- the decision rule -------------------------------------------------------------------------


def test_exit_codes_and_how_verdicts_combine():
    assert (EXIT_PASS, EXIT_FAIL, EXIT_USAGE, EXIT_INCONCLUSIVE) == (0, 1, 2, 3)
    assert [v.exit_code for v in Verdict] == [0, 1, 3]
    P, F, I = Verdict.PASS, Verdict.FAIL, Verdict.INCONCLUSIVE  # noqa: E741
    assert combine([P, P]) is P
    assert combine([P, I, P]) is I
    assert combine([I, F, P]) is F
    assert combine([]) is I  # nothing judged is not a pass


def test_bounds_are_the_tables_clopper_pearson_interval():
    for k, n in [(0, 1), (0, 3), (1, 3), (3, 3), (5, 10), (55, 100), (0, 200)]:
        ci = clopper_pearson(k, n)
        assert _lower(k, n, 0.95) == pytest.approx(ci.low, abs=1e-12)
        assert _upper(k, n, 0.95) == pytest.approx(ci.high, abs=1e-12)


def test_probability_is_decided_on_the_bound_not_the_point_estimate():
    d = decide_at_most(0, 3, 0.5)  # the case: 0/3, interval up to 0.708
    assert d.verdict is Verdict.INCONCLUSIVE
    assert d.high == pytest.approx(1 - 0.025 ** (1 / 3))
    assert d.runs_needed == 6 and "6 runs in all without NMAC" in d.detail
    assert decide_at_most(0, 6, 0.5).verdict is Verdict.PASS  # upper 0.459
    assert decide_at_most(0, 5, 0.5).verdict is Verdict.INCONCLUSIVE  # upper 0.522
    assert decide_at_most(10, 10, 0.5).verdict is Verdict.FAIL  # lower 0.692
    assert decide_at_most(3, 3, 0.5).verdict is Verdict.INCONCLUSIVE  # point estimate 1.0
    assert decide_at_most(3, 3, 0.5).runs_needed == 6
    assert decide_at_most(1, 10, 0.5).verdict is Verdict.PASS
    # rate equal to the limit: no number of runs at that rate decides it
    tie = decide_at_most(5, 10, 0.5)
    assert tie.verdict is Verdict.INCONCLUSIVE and tie.runs_needed is None
    assert "equals the limit" in tie.detail
    # limit 0: never shown; no run: nothing judged
    assert decide_at_most(0, 50, 0.0).verdict is Verdict.INCONCLUSIVE
    assert decide_at_most(0, 50, 0.0).runs_needed is None
    none = decide_at_most(0, 0, 0.5)
    assert none.verdict is Verdict.INCONCLUSIVE and math.isnan(none.high)


@pytest.mark.parametrize("limit", [0.5, 0.2, 0.1, 0.05, 0.01])
def test_runs_to_decide_with_no_event_is_exact(limit):
    n = runs_to_decide(0, 3, limit)
    assert n > 3
    assert decide_at_most(0, n, limit).verdict is Verdict.PASS
    assert decide_at_most(0, n - 1, limit).verdict is Verdict.INCONCLUSIVE
    assert runs_to_pass_without_events(0, limit) == n


@pytest.mark.parametrize(("k", "n", "limit"), [(1, 3, 0.5), (2, 10, 0.5), (6, 10, 0.5),
                                               (1, 3, 0.3), (7, 10, 0.5)])
def test_runs_to_decide_at_the_observed_rate(k, n, limit):
    assert decide_at_most(k, n, limit).verdict is Verdict.INCONCLUSIVE
    need = runs_to_decide(k, n, limit)
    assert need is not None and need > n
    rate = k / n
    if rate < limit:
        assert _upper(rate * need, need, 0.95) <= limit < _upper(rate * (need - 1), need - 1,
                                                                  0.95)
        least = runs_to_pass_without_events(k, limit)
        assert decide_at_most(k, least, limit).verdict is Verdict.PASS
        assert decide_at_most(k, least - 1, limit).verdict is not Verdict.PASS
    else:
        assert _lower(rate * need, need, 0.95) > limit >= _lower(rate * (need - 1), need - 1,
                                                                 0.95)


# -- criteria with nothing to judge -----------------------------------------------------------


def test_p_nmac_criterion_uses_the_bound():
    three = _with_nmac(_results(3), 0)
    crit = _by_name(evaluate_expect(ExpectCard(p_nmac_max=0.5), three))["p_nmac_max"]
    assert crit.verdict is Verdict.INCONCLUSIVE and crit.runs_needed == 6
    six = _with_nmac(_results(6), 0)
    assert _by_name(evaluate_expect(ExpectCard(p_nmac_max=0.5), six))["p_nmac_max"].passed
    ten = _with_nmac(_results(10), 10)
    crit = _by_name(evaluate_expect(ExpectCard(p_nmac_max=0.5), ten))["p_nmac_max"]
    assert crit.verdict is Verdict.FAIL


def test_no_criterion_passes_without_runs():
    expect = ExpectCard(min_separation_m=1.0, p_nmac_max=0.5, max_violations=3,
                        hroc_min_mps=-100.0, min_vertical_separation_m=0.0)
    crit = _by_name(evaluate_expect(expect, []))
    assert crit["runs completed"].verdict is Verdict.FAIL
    for name in ("min_separation_m", "p_nmac_max", "max_violations", "hroc_min_mps",
                 "min_vertical_separation_m"):
        assert crit[name].verdict is Verdict.INCONCLUSIVE, name
        assert crit[name].value is None
    card = load_card("E1-above", ["expect.max_wind_mps=9", "expect.min_reaction_margin_s=0"])
    plan = _by_name(evaluate_plan_criteria(card, []))
    assert plan["max_wind_mps"].verdict is Verdict.INCONCLUSIVE
    assert plan["min_reaction_margin_s"].verdict is Verdict.INCONCLUSIVE


def test_separations_that_are_not_finite_cannot_pass():
    results = _results(3)
    worst = min(r.separation_min_m for r in results)
    no_sep = [dataclasses.replace(r, separation_min_m=math.inf) for r in results]
    crit = _by_name(evaluate_expect(ExpectCard(min_separation_m=1.0), no_sep))
    assert crit["min_separation_m"].verdict is Verdict.INCONCLUSIVE
    one_nan = [dataclasses.replace(results[0], separation_min_m=math.nan), *results[1:]]
    crit = _by_name(evaluate_expect(ExpectCard(min_separation_m=1.0), one_nan))
    assert crit["min_separation_m"].verdict is Verdict.INCONCLUSIVE
    assert "1 of 3 runs have no finite separation" in crit["min_separation_m"].detail
    crit = _by_name(evaluate_expect(ExpectCard(min_separation_m=worst + 1.0), one_nan))
    assert crit["min_separation_m"].verdict is Verdict.FAIL  # a finite run already fails
    no_dz = [dataclasses.replace(r, vertical_separation_at_cpa_m=math.nan) for r in results]
    crit = _by_name(evaluate_expect(ExpectCard(min_vertical_separation_m=0.0), no_dz))
    assert crit["min_vertical_separation_m"].verdict is Verdict.INCONCLUSIVE


def test_hroc_is_judged_on_the_runs_that_entered_the_window():
    results = _results(3)
    part = [dataclasses.replace(results[0], hroc_mps=None), *results[1:]]
    crit = _by_name(evaluate_expect(ExpectCard(hroc_min_mps=-100.0), part))["hroc_min_mps"]
    assert crit.passed and "1 runs never entered the encounter window" in crit.detail
    none = [dataclasses.replace(r, hroc_mps=None) for r in results]
    crit = _by_name(evaluate_expect(ExpectCard(hroc_min_mps=-100.0), none))["hroc_min_mps"]
    assert crit.verdict is Verdict.INCONCLUSIVE


def test_a_card_without_criteria_fails_its_check_records():
    card = load_card("E1-above", ["expect.min_separation_m=0"])
    card = dataclasses.replace(card, expect=ExpectCard(policy="visafe"))
    check = check_records(card, [])
    assert check.verdict is Verdict.FAIL
    assert "[expect]" in {c.name for c in check.criteria}


# -- check: refused before anything flies -----------------------------------------------------


def test_check_refuses_a_card_without_expect_before_flying(tmp_path, capsys):
    card = tmp_path / "plain.toml"
    card.write_text(PLAIN)
    out = tmp_path / "kept"
    assert main(["check", str(card), *FAST, "--out", str(out)]) == EXIT_USAGE
    captured = capsys.readouterr()
    assert "plain.toml: [expect] sets no criterion" in captured.err
    assert "criteria passed" not in captured.out and _nothing_flew(captured.err)
    assert not out.exists()


def test_check_refuses_p_nmac_max_zero(tmp_path, capsys):
    assert main(["check", "E4", "--runs", "2", *FAST, "--set", "expect.p_nmac_max=0"]) == 2
    err = capsys.readouterr().err
    assert "expect.p_nmac_max = 0 can never be shown" in err and _nothing_flew(err)


@pytest.mark.parametrize("where", ["proc", "dir", "no-parent", "parent-is-file", "device"])
def test_check_junit_path_is_checked_before_flying(tmp_path, capsys, where):
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "a-dir").mkdir()
    junit = {"proc": Path("/proc/x.xml"), "dir": tmp_path / "a-dir",
             "no-parent": tmp_path / "no" / "x.xml",
             "parent-is-file": tmp_path / "a-file" / "x.xml",
             "device": Path("/dev/null")}[where]
    out = tmp_path / "kept"
    rc = main(["check", "E4", "--runs", "2", *FAST, "--junit", str(junit), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == EXIT_USAGE, captured
    assert captured.out == "" and _nothing_flew(captured.err)
    assert captured.err.startswith("visafe-sim: error: --junit")
    assert not out.exists()
    assert Path("/dev/null").is_char_device()


def test_check_out_is_checked_before_flying(tmp_path, capsys):
    afile = tmp_path / "a-file"
    afile.write_text("x")
    assert main(["check", "E4", "--runs", "2", *FAST, "--out", str(afile)]) == EXIT_USAGE
    captured = capsys.readouterr()
    assert captured.out == "" and _nothing_flew(captured.err)
    out = tmp_path / "kept"
    assert main(["check", "E4", "--runs", "2", *FAST, "--out", str(out),
                 "--set", "expect.min_separation_m=1"]) == EXIT_PASS
    capsys.readouterr()
    assert main(["check", "E4", "--runs", "2", *FAST, "--out", str(out),
                 "--set", "expect.min_separation_m=1"]) == EXIT_USAGE  # holds a check already
    captured = capsys.readouterr()
    assert "already holds" in captured.err and _nothing_flew(captured.err)


def test_zero_runs_are_refused_by_the_gates_themselves(tmp_path, capsys):
    from encounters.core.errors import VisafeSimError
    from encounters.flighttest.rehearsal import rehearse

    with pytest.raises(VisafeSimError, match="--runs 0"):
        checks.run_checks(["E4"], runs=0, workers=0, run_fn=RUN_FUNCTION)
    with pytest.raises(VisafeSimError, match="--runs 0"):
        rehearse("E4", tmp_path / "r", runs=0, workers=0, run_fn=RUN_FUNCTION, progress=False)
    assert _nothing_flew(capsys.readouterr().err) and not (tmp_path / "r").exists()


def test_check_is_inconclusive_with_too_few_runs_and_junit_says_so(tmp_path, capsys):
    junit = tmp_path / "junit.xml"
    args = ["check", "E4", "--runs", "3", *FAST, "--set", "expect.min_separation_m=1",
            "--set", "expect.p_nmac_max=0.5", "--junit", str(junit)]
    assert main(args) == EXIT_INCONCLUSIVE
    out = capsys.readouterr().out
    assert "INCONCLUSIVE  P(NMAC) <= 0.5" in out and "verdict: INCONCLUSIVE" in out
    assert "--runs" in out  # how many runs would decide it
    root = ET.parse(junit).getroot()
    case = root.find(".//testcase[@name='p_nmac_max: P(NMAC) <= 0.5']")
    failure = case.find("failure")
    assert failure is not None and failure.get("type") == "Inconclusive"
    assert failure.get("message").startswith("inconclusive")
    assert root.get("failures") == "1"
    assert oct(junit.stat().st_mode & 0o777) != oct(0o600)  # an ordinary file, not mkstemp's
    # a failure outranks an inconclusive criterion
    failing = [a.replace("min_separation_m=1", "min_separation_m=500") for a in args[:-2]]
    assert main(failing) == EXIT_FAIL
    assert "verdict: FAIL" in capsys.readouterr().out


def test_check_with_enough_runs_decides_p_nmac():
    (check,) = checks.run_checks(["E4"], runs=3, workers=0, run_fn=RUN_FUNCTION,
                                 overrides=["expect.min_separation_m=1",
                                            "expect.p_nmac_max=0.999"])
    assert check.verdict is Verdict.PASS  # 2/3 NMAC, upper 0.992 <= 0.999


# -- rehearse ---------------------------------------------------------------------------------


def test_rehearse_refuses_a_plain_card_file(tmp_path, capsys):
    card = tmp_path / "plain.toml"
    card.write_text(PLAIN)
    out = tmp_path / "r"
    assert main(["rehearse", str(card), *FAST, "--out", str(out)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "plain.toml: not a field card" in err and "[randomise]" in err and "[expect]" in err
    assert _nothing_flew(err) and not out.exists()
    # criteria but no tolerance: still not a field card
    card.write_text(PLAIN + "\n[expect]\nmin_separation_m = 10.0\n")
    assert main(["rehearse", str(card), *FAST, "--out", str(out)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "[randomise] states no tolerance" in err and _nothing_flew(err)


def test_rehearse_out_is_checked_before_flying(tmp_path, capsys):
    afile = tmp_path / "a-file"
    afile.write_text("x")
    assert main(["rehearse", "E4", "--runs", "3", *FAST, "--out", str(afile)]) == EXIT_USAGE
    assert _nothing_flew(capsys.readouterr().err)


def test_rehearse_e4_with_three_runs_is_inconclusive(tmp_path, capsys):
    rc = main(["rehearse", "E4", "--runs", "3", *FAST, "--out", str(tmp_path / "r")])
    out = capsys.readouterr().out
    assert rc == EXIT_INCONCLUSIVE, out
    assert "0/3 NMAC, 95 % CI [0.000, 0.708]" in out
    assert "decision: INCONCLUSIVE" in out and "--runs 6" in out
    assert "decision: GO" not in out


# -- report -----------------------------------------------------------------------------------


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_report_of_an_empty_store_file_is_refused_and_writes_nothing(tmp_path, capsys):
    (tmp_path / STORE_FILE).touch()
    assert main(["report", str(tmp_path)]) == EXIT_USAGE
    assert "no runs to report" in capsys.readouterr().err
    assert (tmp_path / STORE_FILE).stat().st_size == 0
    assert sorted(os.listdir(tmp_path)) == [STORE_FILE]


def test_report_of_a_store_without_runs_is_refused(tmp_path, capsys):
    with ResultStore.in_dir(tmp_path):
        pass
    before = _digest(tmp_path / STORE_FILE)
    assert main(["report", str(tmp_path)]) == EXIT_USAGE
    assert "no runs to report" in capsys.readouterr().err
    assert _digest(tmp_path / STORE_FILE) == before
    assert not (tmp_path / "report.html").exists()


def test_report_of_garbage_is_refused(tmp_path, capsys):
    (tmp_path / STORE_FILE).write_bytes(b"not sqlite " * 100)
    assert main(["report", str(tmp_path)]) == EXIT_USAGE
    assert "cannot read the results store" in capsys.readouterr().err


def test_report_never_writes_into_the_store_it_reads(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["batch", "E4", "--runs", "2", *FAST, "--out", str(out)]) == 0
    before = _digest(out / STORE_FILE)
    assert main(["report", str(out)]) == 0
    assert (out / "report.html").exists()
    assert _digest(out / STORE_FILE) == before
    with ResultStore.in_dir_read_only(out) as store, pytest.raises(Exception, match="readonly"):
        store.set_meta("x", "y")
    capsys.readouterr()
    # the output is checked before the store is read
    assert main(["report", str(out), "--output", str(tmp_path / "no" / "r.html")]) == 2
    assert "--output" in capsys.readouterr().err


def test_read_only_store_needs_an_existing_store(tmp_path):
    with pytest.raises(StoreError, match="no such file"):
        ResultStore.in_dir_read_only(tmp_path)
    assert not (tmp_path / STORE_FILE).exists()
