"""Card keys of the backup barrier and the fusion's out-of-view coast: defaults, checks."""

from __future__ import annotations

import subprocess
import sys

import pytest

from encounters.core.cards import load_card
from encounters.core.errors import CardError
from encounters.core.loop import actuation_limits, avoidance_setup

BACKUP = 'cbf.variant="backup"'


def test_defaults_leave_every_new_setting_off() -> None:
    card = load_card("E2-above")
    assert (card.cbf.margin_m, card.cbf.horizon_s, card.perception.coast_out_of_view_s) == (
        0.0, 0.0, 0.0)
    params = avoidance_setup(card, actuation_limits(card)).cbf
    assert (params.margin_m, params.horizon_s) == (0.0, 0.0)


def test_backup_keys_reach_the_filter_and_the_tracker() -> None:
    card = load_card("E2-above", [BACKUP, "cbf.margin_m=3", "cbf.horizon_s=120",
                                  "perception.coast_out_of_view_s=15"])
    params = avoidance_setup(card, actuation_limits(card)).cbf
    assert (params.margin_m, params.horizon_s) == (3.0, 120.0)
    assert card.perception.coast_out_of_view_s == 15.0


@pytest.mark.parametrize("key", ["cbf.margin_m=3", "cbf.horizon_s=60"])
def test_backup_only_keys_are_refused_with_the_paper_barrier(key: str) -> None:
    with pytest.raises(CardError) as info:
        load_card("E1-above", [key])
    text = str(info.value)
    assert key.split("=")[0] in text and "backup barrier only" in text and "\n" not in text


@pytest.mark.parametrize("value, allowed", [("10", "30 .. 3600"), ("5000", "[0, 3600]")])
def test_horizon_range_is_checked(value: str, allowed: str) -> None:
    with pytest.raises(CardError) as info:
        load_card("E1-above", [BACKUP, f"cbf.horizon_s={value}"])
    assert "cbf.horizon_s" in str(info.value) and allowed in str(info.value)


@pytest.mark.parametrize("setting", ["perception.coast_out_of_view_s=-1",
                                     "perception.coast_out_of_view_s=61", "cbf.margin_m=-2"])
def test_negative_or_huge_values_are_refused(setting: str) -> None:
    with pytest.raises(CardError, match=setting.split("=")[0]):
        load_card("E1-above", [BACKUP, setting])


def test_cli_refuses_in_one_line_with_exit_2(tmp_path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "encounters.cli", "run", "E1-above", "--set", "cbf.margin_m=3",
         "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "cbf.margin_m" in lines[0] and "backup barrier only" in lines[0]
    assert not out.exists()  # nothing half-written
