"""Importance-sampled estimates: the estimators, and the proposal against an exact probability."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from encounters.campaign import importance as imp
from encounters.campaign.encounter_model import load_model
from encounters.campaign.store import TaskInfo, TaskKey
from encounters.campaign.tables import clopper_pearson
from tests.unit.encounters.run_double import RUN_FUNCTION


def test_unit_weights_give_the_campaign_tables_interval():
    r = imp.weighted_rate(np.ones(200), np.arange(200) < 7)
    ci = clopper_pearson(7, 200)
    assert (r.estimate, r.low, r.high, r.method) == (7 / 200, ci.low, ci.high, "clopper-pearson")
    assert r.ess == 200


def test_weighted_rate_and_ess_by_hand():
    w = np.array([0.5, 2.0, 0.5, 1.0])
    x = np.array([1, 0, 1, 0])
    r = imp.weighted_rate(w, x)
    assert r.estimate == pytest.approx(0.25)
    se = np.std([0.5, 0.0, 0.5, 0.0], ddof=1) / 2
    assert r.std_error == pytest.approx(se)
    assert (r.low, r.high) == pytest.approx((max(0.0, 0.25 - imp.Z95 * se), 0.25 + imp.Z95 * se))
    assert imp.ess(w) == pytest.approx(16.0 / 5.5)


def test_no_failure_claims_no_interval():
    r = imp.weighted_rate(np.array([0.3, 2.0, 1.1]), np.zeros(3))
    assert r.estimate == 0.0 and r.low is None and r.high is None
    assert "no interval" in r.text()
    assert imp.weighted_risk_ratio(np.ones(3), np.zeros(3), np.zeros(3)).estimate is None


def test_paired_risk_ratio_delta_method():
    rng = np.random.default_rng(0)
    w = rng.uniform(0.2, 3.0, 4000)
    nominal = rng.uniform(size=4000) < 0.3
    visafe = nominal & (rng.uniform(size=4000) < 0.25)
    r = imp.weighted_risk_ratio(w, visafe, nominal)
    assert r.low < 0.25 < r.high
    assert r.estimate == pytest.approx((w * visafe).sum() / (w * nominal).sum())


def test_proposal_estimate_covers_the_exact_target_probability():
    """Without flying: the event 'nominal plan inside the NMAC cylinder' has an exact target
    probability (uniform miss distances): 30/500 * 60/100 (vertical miss on [-45, 55] m). The
    weighted estimate from 4000 proposal draws must cover it, with a smaller standard error than
    plain Monte Carlo's."""
    model = load_model("suas")
    samples = imp.draw_samples(model, 4000, seed=99, proposal=True)
    w = np.array([s.weight for s in samples])
    event = np.array([s.draw["intruder.miss_distance_m"] < 30.0 and abs(s.draw["vertical_miss_m"]) < 30.0
                      for s in samples])
    exact = 30.0 / 500.0 * 60.0 / 100.0
    r = imp.weighted_rate(w, event)
    assert r.low <= exact <= r.high
    mc_se = math.sqrt(exact * (1 - exact) / w.size)
    assert r.std_error < mc_se / 3.0  # at least 9x fewer runs for the same interval width
    assert w.mean() == pytest.approx(1.0, abs=0.1)


class _Rec:
    def __init__(self, scenario, policy, nmac, los, status="ok"):
        self.key = TaskKey(scenario, "clear_noon", policy, 0, 1)
        self.info = TaskInfo(scenario, "head-on", "above", False, "truth")
        self.status = status
        self.result = None if status != "ok" else type("R", (), {"nmac": nmac, "loss_of_separation": los})()


def test_estimate_pairs_by_card_and_counts_errors():
    samples = [imp.Sample(i, f"m-{i}", {}, 0.0, math.log(w), 1) for i, w in enumerate((0.5, 1.0, 2.0, 4.0))]
    recs = [_Rec("m-0", "nominal", True, True), _Rec("m-1", "nominal", True, True),
            _Rec("m-2", "nominal", False, True), _Rec("m-3", "nominal", False, False),
            _Rec("m-0", "visafe", True, True), _Rec("m-1", "visafe", False, False),
            _Rec("m-2", "visafe", False, False), _Rec("m-3", "visafe", None, None, status="error"),
            _Rec("other", "visafe", True, True)]
    est = imp.estimate(samples, recs)
    assert est.errors == 1
    assert est.rates["nominal"]["nmac"].estimate == pytest.approx((2.0 + 1.0) / 4)
    assert est.rates["visafe"]["nmac"].runs == 3
    assert est.risk_ratio.pairs == 3
    assert est.risk_ratio.estimate == pytest.approx(2.0 / 3.0)
    assert "risk ratio" in imp.format_estimates(est)


def test_sample_run_with_the_double_writes_estimates(tmp_path, monkeypatch, capsys):
    from encounters.cli import main

    monkeypatch.chdir(Path(__file__).resolve().parents[3])
    out = tmp_path / "s"
    args = ["sample", "suas", "--n", "8", "--proposal", "--out", str(out), "--run", "--workers", "0",
            "--no-progress", "--run-function", RUN_FUNCTION]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "P(NMAC)" in text and (out / imp.ESTIMATES_FILE).is_file() and (out / "report.html").is_file()
    # again: every run is already in the store, the estimates are the same
    before = (out / imp.ESTIMATES_FILE).read_text()
    assert main(args) == 0
    assert "0 flown" in capsys.readouterr().out
    assert (out / imp.ESTIMATES_FILE).read_text() == before
    # the report is the batch report of the runs with the weighted estimates first
    page = (out / "report.html").read_text()
    assert page.index("Weighted estimates under the target model") < page.index("Table II")
    assert "count the proposal's draws unweighted" in page and "ESS" in page
    # visafe-sim report on the sample directory writes the same page from the store
    (out / "report.html").unlink()
    assert main(["report", str(out)]) == 0
    assert "P(NMAC)" in capsys.readouterr().out
    assert (out / "report.html").read_text() == page
