"""Table II: intervals, paired risk ratio, grouping, the paper's figures beside ours."""

from __future__ import annotations

import csv
import dataclasses
import io

import numpy as np
import pytest

from encounters.campaign.store import RunRecord, TaskInfo, TaskKey
from encounters.campaign.tables import (
    CSV_COLUMNS,
    clopper_pearson,
    compute_tables,
    format_tables,
    mean_interval,
    paired_risk_ratio,
    paper_reference,
    to_csv,
)
from encounters.core.cards import load_card
from tests.unit.encounters.run_double import fake_run_encounter


def test_clopper_pearson_known_values():
    ci = clopper_pearson(5, 10)
    assert ci.low == pytest.approx(0.18709, abs=1e-4)
    assert ci.high == pytest.approx(0.81291, abs=1e-4)
    assert clopper_pearson(0, 10).low == 0.0
    assert clopper_pearson(0, 10).high == pytest.approx(0.30850, abs=1e-4)
    assert clopper_pearson(10, 10).low == pytest.approx(0.69150, abs=1e-4)
    assert clopper_pearson(10, 10).high == 1.0


def test_mean_interval_is_a_t_interval():
    values = np.array([1.0, 2.0, 3.0, 4.0])
    ci = mean_interval(values)
    half = 3.182446 * np.std(values, ddof=1) / 2.0
    assert ci.low == pytest.approx(2.5 - half, rel=1e-5)
    assert ci.high == pytest.approx(2.5 + half, rel=1e-5)


def test_risk_ratio_exact_when_every_nominal_run_is_an_nmac():
    rr, ci, method = paired_risk_ratio(both=55, visafe_only=0, nominal_only=45, neither=0)
    assert method == "exact" and rr == pytest.approx(0.55)
    assert ci == clopper_pearson(55, 100)


def test_risk_ratio_bootstrap_is_paired_reproducible_and_covers_the_estimate():
    a = paired_risk_ratio(both=30, visafe_only=5, nominal_only=40, neither=25)
    b = paired_risk_ratio(both=30, visafe_only=5, nominal_only=40, neither=25)
    rr, ci, method = a
    assert a == b and method == "bootstrap"
    assert rr == pytest.approx(35 / 70)
    assert ci.low < rr < ci.high
    assert 0.3 < ci.low and ci.high < 0.7
    # pairing matters: the same margins with concordant pairs give a narrower interval
    _, ci_conc, _ = paired_risk_ratio(both=35, visafe_only=0, nominal_only=35, neither=30)
    _, ci_disc, _ = paired_risk_ratio(both=0, visafe_only=35, nominal_only=70, neither=0)
    assert (ci_conc.high - ci_conc.low) < (ci_disc.high - ci_disc.low)


def test_risk_ratio_undefined_without_nominal_nmac():
    assert paired_risk_ratio(0, 3, 0, 7) == (None, None, "undefined")


def _records(cards=("E1-above", "E1-below", "E2-above", "E2-below", "E3-above", "E3-below"),
             runs=6, weathers=("clear_noon", "dusk")):
    out = []
    for cid in cards:
        for weather in weathers:
            card = load_card(cid, [f"environment.weather={weather}"])
            for policy in ("nominal", "visafe"):
                for i in range(runs):
                    res = fake_run_encounter(card, policy, i, card.seed).result
                    group, paired = (cid.rsplit("-", 1)[0], True) if "-" in cid else (cid, False)
                    out.append(RunRecord(
                        TaskKey(cid, weather, policy, i, card.seed),
                        TaskInfo(group, card.intruder.geometry, card.intruder.horizon, paired,
                                 "truth"),
                        "ok", res, "", None, 0.1, 1))
    return out


def test_rows_group_paper_scenarios_and_horizons_with_the_paper_beside():
    recs = _records()
    tables = compute_tables(recs)
    assert len(tables.scenarios) == 6 * 2
    labels = [r.label for r in tables.summary]
    assert labels == ["E1", "E2", "E3", "above horizon (E1, E2, E3)",
                      "below horizon (E1, E2, E3)"]
    e1 = tables.summary[0]
    assert e1.nominal.runs == 2 * 2 * 6 and e1.pairs == 24
    assert e1.paper == paper_reference()["E1"]
    assert e1.paper.p_nmac_visafe == pytest.approx(0.55)
    above = tables.summary[3]
    assert above.paper.label == "above_horizon_E1_E2_E3"
    # numbers agree with a direct count
    vis = [r.result for r in recs if r.info.group_id == "E1" and r.key.policy == "visafe"]
    assert e1.visafe.nmac == sum(r.nmac for r in vis)
    assert e1.visafe.violations == sum(r.loss_of_separation for r in vis)
    assert e1.visafe.sep_mean_m == pytest.approx(np.mean([r.separation_min_m for r in vis]))
    assert e1.visafe.hroc_mean_mps == pytest.approx(np.mean([r.hroc_mps for r in vis]))
    assert e1.risk_ratio == pytest.approx(e1.visafe.p_nmac / e1.nominal.p_nmac)
    text = format_tables(tables, scenarios=True)
    assert "35.55±14.00" in text and "E2-below/dusk" in text


def test_horizon_rows_carry_the_paper_only_for_exactly_e1_e3():
    tables = compute_tables(_records(cards=("E1-above", "E1-below"), runs=2))
    above = [r for r in tables.summary if r.level == "horizon"]
    assert [r.label for r in above] == ["above horizon (E1)", "below horizon (E1)"]
    assert all(r.paper is None for r in above)


def test_unpaired_rows_have_no_risk_ratio_and_errors_are_ignored():
    recs = [r for r in _records(cards=("E4",), runs=3) if r.key.policy == "visafe"]
    recs.append(dataclasses.replace(recs[0], key=dataclasses.replace(recs[0].key, run_index=99),
                                    status="error", result=None, error="boom"))
    (row,) = compute_tables(recs).summary
    assert row.nominal is None and row.risk_ratio is None and row.risk_ratio_method == "unpaired"
    assert row.visafe.runs == 6


def test_csv_has_every_column_and_one_line_per_row_and_policy():
    tables = compute_tables(_records(runs=3))
    rows = list(csv.DictReader(io.StringIO(to_csv(tables.summary))))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 2 * len(tables.summary)
    e1v = next(r for r in rows if r["row"] == "E1" and r["policy"] == "visafe")
    assert float(e1v["paper_p_nmac"]) == pytest.approx(0.55)
    assert float(e1v["p_nmac_ci_low"]) <= float(e1v["p_nmac"]) <= float(e1v["p_nmac_ci_high"])
