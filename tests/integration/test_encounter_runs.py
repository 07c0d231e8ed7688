"""Whole encounters on the embedded ownship: the issue's acceptance runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from encounters.cli import main
from encounters.core.trajectory_log import COLUMNS, read_parquet


def test_e1_nominal_seed_1_loses_separation_and_writes_outputs(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "e1"
    assert main(["run", "E1", "--policy", "nominal", "--seed", "1", "--out", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "outcome    NMAC" in summary
    result = json.loads((out / "result.json").read_text())
    assert result["separation_min_m"] < result["d_thr_m"]
    assert result["outcome"] == "NMAC" and result["loss_of_separation"]
    assert result["hroc_mps"] == pytest.approx(-19.0, abs=1.5)
    assert result["autopilot"].startswith("embedded")
    log = read_parquet(out / "trajectory.parquet")
    assert list(log) == list(COLUMNS)
    assert len(log["t_s"]) > 1000
    assert (out / "trajectory.png").stat().st_size > 10_000
    assert not list(out.glob(".staging-*"))

    again = tmp_path / "e1-again"
    assert main(["run", "E1", "--policy", "nominal", "--seed", "1", "--out", str(again)]) == 0
    assert (again / "result.json").read_bytes() == (out / "result.json").read_bytes()
    assert (again / "trajectory.parquet").read_bytes() == (out / "trajectory.parquet").read_bytes()


@pytest.mark.parametrize("card_id", ["E1-below", "E4"])
def test_visafe_keeps_separation_where_nominal_loses_it(card_id: str, tmp_path: Path) -> None:
    from encounters.core.cards import load_card
    from encounters.core.loop import run_encounter

    card = load_card(card_id)
    nominal = run_encounter(card, "nominal", run_index=7).result
    visafe = run_encounter(card, "visafe", run_index=7).result
    assert nominal.separation_min_m < card.cbf.d_thr_m
    assert visafe.separation_min_m > card.cbf.d_thr_m
    assert visafe.hroc_mps > nominal.hroc_mps  # closes more slowly
    assert visafe.cbf_active_fraction > 0.0
