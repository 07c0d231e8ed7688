"""visafe-sim check: [expect] criteria, exit codes and JUnit XML (with the run_double)."""

from __future__ import annotations

import argparse
import dataclasses
import re
import xml.etree.ElementTree as ET

import pytest

from encounters.campaign.tables import clopper_pearson
from encounters.cli import check as check_cmd
from encounters.core.cards import ExpectCard, load_card
from encounters.core.errors import VisafeSimError
from encounters.core.results import Outcome
from encounters.flighttest import expectations
from encounters.flighttest.checks import junit_xml, run_checks
from encounters.flighttest.criteria import Verdict
from encounters.flighttest.expectations import evaluate_expect
from tests.unit.encounters.run_double import RUN_FUNCTION, fake_run_encounter


def _results(n=5, policy="visafe", card="E1-above"):
    c = load_card(card)
    return [fake_run_encounter(c, policy, i, c.seed).result for i in range(n)]


def _by_name(criteria):
    return {c.name: c for c in criteria}


def test_each_criterion_passes_and_fails_on_its_limit():
    results = _results(8)
    worst = min(r.separation_min_m for r in results)
    nmac = sum(r.nmac for r in results)
    viol = sum(r.loss_of_separation for r in results)
    hroc = sum(r.hroc_mps for r in results) / len(results)
    ci = clopper_pearson(nmac, 8)
    ok = _by_name(evaluate_expect(ExpectCard(min_separation_m=worst, p_nmac_max=ci.high,
                                             max_violations=viol, hroc_min_mps=hroc - 1e-9),
                                  results))
    assert all(c.passed for c in ok.values()), ok
    assert ok["min_separation_m"].value == pytest.approx(worst)
    bad = _by_name(evaluate_expect(ExpectCard(min_separation_m=worst + 0.01,
                                              max_violations=viol - 1,
                                              hroc_min_mps=hroc + 0.01), results))
    assert all(c.verdict is Verdict.FAIL for n, c in bad.items() if n != "runs completed")
    assert bad["runs completed"].passed
    just_under = _by_name(evaluate_expect(ExpectCard(p_nmac_max=ci.high - 1e-6), results))
    assert just_under["p_nmac_max"].verdict is Verdict.INCONCLUSIVE
    assert "95 % CI" in just_under["p_nmac_max"].detail


def test_unset_criteria_are_not_checked_and_errors_or_faults_fail_the_runs_case():
    results = _results(3)
    (only,) = evaluate_expect(ExpectCard(), results)
    assert only.name == "runs completed" and only.passed
    (err,) = evaluate_expect(ExpectCard(), results, errors=["RuntimeError: x"])
    assert not err.passed and "RuntimeError" in err.detail
    fault = dataclasses.replace(results[0], outcome=Outcome.AUTOPILOT_FAULT, message="link lost")
    (f,) = evaluate_expect(ExpectCard(), [fault, *results[1:]])
    assert not f.passed and "link lost" in f.detail
    (none,) = evaluate_expect(ExpectCard(), [])
    assert none.verdict is Verdict.FAIL


def test_hroc_is_inconclusive_when_nothing_entered_the_window():
    results = [dataclasses.replace(r, hroc_mps=None) for r in _results(2)]
    crit = _by_name(evaluate_expect(ExpectCard(hroc_min_mps=-5.0), results))["hroc_min_mps"]
    assert crit.verdict is Verdict.INCONCLUSIVE and crit.value is None and not crit.passed
    assert "encounter window" in crit.detail


def test_run_checks_and_junit(tmp_path):
    results = run_checks(["E1-above", "E4"], runs=4, workers=0, run_fn=RUN_FUNCTION,
                         overrides=["expect.max_violations=0"])
    assert [c.card_id for c in results] == ["E1-above", "E4"]
    assert all(c.runs == 4 and c.policy == "visafe" for c in results)
    assert not all(c.passed for c in results)  # the double's ViSafe runs violate
    tree = junit_xml(results)
    path = tmp_path / "junit.xml"
    tree.write(path, encoding="utf-8", xml_declaration=True)
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    assert [s.get("name") for s in suites] == ["E1-above", "E4"]
    n_fail = sum(not c.passed for ch in results for c in ch.criteria)
    assert int(root.get("failures")) == n_fail == len(root.findall(".//failure"))
    assert int(root.get("tests")) == len(root.findall(".//testcase"))
    cases = root.findall(".//testcase[@name='max_violations: violations <= 0']")
    assert len(cases) == 2
    for check, case in zip(results, cases, strict=True):
        crit = next(c for c in check.criteria if c.name == "max_violations")
        assert (case.find("failure") is None) == crit.passed


def _parser():
    parser = argparse.ArgumentParser()
    check_cmd.add_parser(parser.add_subparsers(dest="command"))
    return parser


def test_cmd_check_exit_codes_and_junit_file(tmp_path, capsys):
    base = ["check", "E4", "--runs", "3", "--workers", "0", "--run-function", RUN_FUNCTION,
            "--no-progress"]
    junit = tmp_path / "out.xml"
    args = _parser().parse_args([*base, "--set", "expect.min_separation_m=10",
                                 "--junit", str(junit)])
    assert check_cmd.cmd_check(args) == 0
    assert "FAILED" not in capsys.readouterr().out
    assert ET.parse(junit).getroot().get("failures") == "0"
    args = _parser().parse_args([*base, "--set", "expect.min_separation_m=500"])
    assert check_cmd.cmd_check(args) == 1
    out = capsys.readouterr().out
    assert re.search(r"FAIL +separation min >= 500 m", out) and "1 FAILED" in out
    assert "verdict: FAIL" in out
    with pytest.raises(VisafeSimError, match="does not exist"):
        check_cmd.cmd_check(_parser().parse_args([*base, "--junit", str(tmp_path / "no" / "x")]))
    with pytest.raises(VisafeSimError, match="expect.p_nmac_max"):
        check_cmd.cmd_check(_parser().parse_args([*base, "--set", "expect.p_nmac_max=2"]))


def test_check_is_wired_into_visafe_sim(tmp_path, capsys):
    from encounters.cli import main

    base = ["check", "E4", "--runs", "2", "--workers", "0", "--run-function", RUN_FUNCTION,
            "--no-progress"]
    assert main([*base, "--set", "expect.min_separation_m=500"]) == 1
    assert main([*base, "--set", "expect.min_separation_m=1"]) == 0
    assert main(["check", "E9"]) == 2
    assert "unknown card id" in capsys.readouterr().err


def test_min_vertical_separation_criterion() -> None:
    import dataclasses

    from encounters.core.cards import ExpectCard
    from encounters.core.results import EncounterResult, Outcome
    from encounters.flighttest.expectations import evaluate_expect

    base = EncounterResult(
        card_id="c", run_index=0, seed=1, policy="visafe", perception="truth", autopilot="x",
        outcome=Outcome.CLEAR, separation_min_m=40.0, t_cpa_s=20.0,
        vertical_separation_at_cpa_m=9.0, p_own_cpa_ned=[0, 0, 0], p_int_cpa_ned=[0, 0, 0],
        nmac=False, loss_of_separation=False, hroc_mps=-10.0, d_thr_m=30.0,
        nmac_horizontal_m=30.0, nmac_vertical_m=30.0, encounter_window_m=287.0,
        miss_distance_nominal_m=20.0, t_cpa_nominal_s=20.0, duration_s=30.0,
        cbf_active_fraction=0.5, qp_infeasible_steps=0, h_max=0.0, setpoint_clips=0)
    results = [base, dataclasses.replace(base, run_index=1, vertical_separation_at_cpa_m=4.0)]
    crit = {c.name: c for c in evaluate_expect(ExpectCard(min_vertical_separation_m=5.0), results)}
    assert not crit["min_vertical_separation_m"].passed
    assert crit["min_vertical_separation_m"].value == 4.0
    crit = {c.name: c for c in evaluate_expect(ExpectCard(min_vertical_separation_m=3.0), results)}
    assert crit["min_vertical_separation_m"].passed


def _records(card, n):
    from encounters.campaign.store import RunRecord, TaskInfo, TaskKey

    info = TaskInfo("E1", "head-on", "above", True, "truth")
    recs = []
    for i in range(n):
        r = fake_run_encounter(card, "visafe", i, card.seed).result
        key = TaskKey(card.id, card.environment.weather, "visafe", i, card.seed)
        recs.append(RunRecord(key, info, "ok", r, "", None, 0.0, 1))
    return recs


def test_field_card_wind_and_reaction_margin_criteria_judge_the_plans():
    from encounters.core.seeding import randomise, run_seeds
    from encounters.flighttest.reaction import reaction_profile
    from encounters.flighttest.rehearsal import resolve_field_card

    card = load_card(resolve_field_card("E1"))
    recs = _records(card, 6)
    winds = [randomise(card, run_seeds(card.seed, i).randomise).environment.wind_speed_mps
             for i in range(6)]
    assert max(winds) > 0.5  # the field card draws its wind (0-4 m/s)
    prof = reaction_profile(card, 6, card.seed)
    margin = prof.worst_available_s - prof.needed_s

    def judged(**kw):
        c = dataclasses.replace(card, expect=dataclasses.replace(card.expect, **kw))
        return _by_name(expectations.evaluate_plan_criteria(c, recs))

    ok = judged(max_wind_mps=max(winds), min_reaction_margin_s=margin - 1e-9)
    assert ok["max_wind_mps"].passed and ok["max_wind_mps"].value == pytest.approx(max(winds))
    assert ok["min_reaction_margin_s"].passed
    assert ok["min_reaction_margin_s"].value == pytest.approx(margin)
    bad = judged(max_wind_mps=max(winds) - 0.01, min_reaction_margin_s=margin + 0.01)
    assert not bad["max_wind_mps"].passed and not bad["min_reaction_margin_s"].passed
    # both keys reach check_records, and a card with only them is not "empty"
    crit = _by_name(expectations.check_records(card, recs).criteria)
    assert {"max_wind_mps", "min_reaction_margin_s"} <= set(crit)
    assert not expectations.expect_is_empty(ExpectCard(max_wind_mps=3.0))
    assert expectations.expect_is_empty(ExpectCard())
