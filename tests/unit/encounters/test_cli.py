"""CLI: one-line errors with exit code 2, nothing half-written; card listing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from encounters.cli import main


def test_cards_lists_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cards"]) == 0
    out = capsys.readouterr().out
    for card_id in ("E1-above", "E1-below", "E2-above", "E3-below", "E4", "E5"):
        assert card_id in out


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["run", "E9"], "unknown card id"),
        (["run", "E1", "--set", "intruder.speed_mps=-5"], "intruder.speed_mps"),
        (["run", "E1", "--set", "intruder.platform=blimp"], "allowed: multirotor, vtol"),
        (["run", "E1", "--set", "rates.fusion_hz=7"], "does not divide"),
        (["run", "E1", "--policy", "greedy"], "invalid choice"),
        (["run", "E1", "--seed", "-3"], "--seed -3"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv: list[str], fragment: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "out"
    with pytest.raises(SystemExit) if "--policy" in argv else _no_raise():
        code = main([*argv, "--out", str(out_dir)])
        assert code == 2
    err = capsys.readouterr().err
    assert fragment in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out_dir.exists()


class _no_raise:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return False


def test_malformed_card_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    card = tmp_path / "bad.toml"
    card.write_text("[intruder]\nspeed_mps = 'fast'\n")
    assert main(["run", str(card), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(card) in err and "intruder.speed_mps" in err and "expected a number" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere; chmod does not stop it")
def test_unwritable_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    assert main(["run", "E1", "--out", str(locked / "o")]) == 2
    assert "not writable" in capsys.readouterr().err


def test_out_below_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", "E1", "--out", str(blocker / "sub")]) == 2
    assert "cannot be created" in capsys.readouterr().err


def test_out_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["run", "E1", "--out", str(target)]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert target.read_text() == "x"


def test_console_script_entry_point() -> None:
    proc = subprocess.run([sys.executable, "-m", "encounters.cli", "run", "E9"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stderr.startswith("visafe-sim: error:") and proc.stderr.count("\n") == 1


def test_ardupilot_autopilot_needs_a_binary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("VISAFE_ARDUCOPTER", raising=False)
    assert main(["run", "E1", "--autopilot", "ardupilot", "--out", str(tmp_path / "o")]) == 2
    assert "VISAFE_ARDUCOPTER" in capsys.readouterr().err
    not_exec = tmp_path / "arducopter"
    not_exec.write_text("")
    assert main(["run", "E1", "--autopilot", "ardupilot", "--sitl-bin", str(not_exec),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not executable" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
