"""The loop records the safety filter's fail-safe command and the result counts those steps."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import encounters.core.loop as simulation
from encounters.core.cards import load_card
from encounters.core.loop import actuation_limits, run_encounter
from encounters.core.results import EncounterResult
from encounters.core.trajectory_log import COLUMNS, read_parquet
from tests.unit.encounters.doubles import KinematicOwnshipDouble

BROKEN_FUSION_TICKS = range(20, 26)  # which non-empty fusion outputs get a NaN bearing


class _NanBearing:
    """Wraps a perception pipeline: some of its non-empty outputs carry theta = NaN."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.n = 0

    def sense(self, *args: object) -> None:
        self.inner.sense(*args)

    def estimates(self, tick, time_s, odometry):  # noqa: ANN001, ANN201
        out = self.inner.estimates(tick, time_s, odometry)
        if out:
            if self.n in BROKEN_FUSION_TICKS:
                out = [dataclasses.replace(e, theta_rad=math.nan) for e in out]
            self.n += 1
        return out


def _run(monkeypatch: pytest.MonkeyPatch | None, policy: str = "visafe"):
    if monkeypatch is not None:
        real = simulation.build_pipeline
        monkeypatch.setattr(simulation, "build_pipeline",
                            lambda *a, **k: _NanBearing(real(*a, **k)))
    card = load_card("E1")
    return card, run_encounter(card, policy, 0,
                               ownship_factory=lambda c, s: KinematicOwnshipDouble())


def test_nan_estimates_give_counted_fail_safe_steps(monkeypatch: pytest.MonkeyPatch,
                                                    tmp_path) -> None:  # noqa: ANN001
    card, run = _run(monkeypatch)
    r = run.result
    flagged = run.log.column("cbf_fail_safe") > 0.5
    # a fusion output is held for the control steps until the next (50 Hz vs 24 Hz)
    assert 2 * len(BROKEN_FUSION_TICKS) <= r.fail_safe_steps <= 3 * len(BROKEN_FUSION_TICKS)
    assert int(flagged.sum()) == r.fail_safe_steps
    # those steps flew the fail-safe command: brake as hard as the box allows, hold the course
    v = np.hypot(run.log.column("own_vn"), run.log.column("own_ve"))[flagged]
    lo = [actuation_limits(run.card).box_scalars(float(x))[0] for x in v]
    np.testing.assert_array_equal(run.log.column("u_safe_chi_dot")[flagged], 0.0)
    np.testing.assert_allclose(run.log.column("u_safe_v_dot")[flagged], lo)
    assert np.all(run.log.column("cbf_active")[flagged] == 1.0)
    # the result says so, deterministically, and the log's column survives Parquet
    data = json.loads(r.to_json())
    assert data["fail_safe_steps"] == r.fail_safe_steps
    assert EncounterResult.from_dict(data) == r
    run.log.write_parquet(tmp_path / "t.parquet")
    back = read_parquet(tmp_path / "t.parquet")
    assert list(back) == list(COLUMNS) and back["cbf_fail_safe"].dtype == bool
    assert int(back["cbf_fail_safe"].sum()) == r.fail_safe_steps


def test_clean_runs_have_no_fail_safe_steps() -> None:
    for policy in ("visafe", "nominal"):
        _, run = _run(None, policy)
        assert run.result.fail_safe_steps == 0
        assert not np.any(run.log.column("cbf_fail_safe"))


def test_results_written_before_the_field_still_load() -> None:
    _, run = _run(None)
    data = run.result.to_dict()
    del data["fail_safe_steps"]
    assert EncounterResult.from_dict(data).fail_safe_steps == 0


def test_unset_bool_columns_are_written_false(tmp_path) -> None:  # noqa: ANN001
    from encounters.core.trajectory_log import TrajectoryLog

    log = TrajectoryLog()
    log.append(tuple([math.nan] * len(COLUMNS)))
    log.write_parquet(tmp_path / "t.parquet")
    back = read_parquet(tmp_path / "t.parquet")
    assert not back["cbf_fail_safe"][0] and not back["cbf_active"][0]


def test_cli_summary_says_how_many_steps_failed_safe(monkeypatch: pytest.MonkeyPatch, tmp_path,
                                                     capsys) -> None:  # noqa: ANN001
    import encounters.core.autopilots as autopilots
    from encounters import cli

    real = simulation.build_pipeline
    monkeypatch.setattr(simulation, "build_pipeline", lambda *a, **k: _NanBearing(real(*a, **k)))
    monkeypatch.setattr(autopilots, "ownship_factory",
                        lambda *a, **k: (lambda c, s: KinematicOwnshipDouble()))
    assert cli.main(["run", "E1", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    steps = json.loads((tmp_path / "out" / "result.json").read_text())["fail_safe_steps"]
    assert steps > 0
    assert f"fail-safe  {steps} control steps" in out
