"""Flight groups and the intruder tape on the real loop (short surrogate E1 head-on cards).

A grouped batch (each card-and-run's intruder flown once, replayed to the group's other
flights; nominal flights without a kept log skip perception) must give the rows and logs of
the per-flight path, bit for bit; a fault in one flight loses none of its group's others, and a
resume flies exactly the flights not finished.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import aircraft
from encounters.campaign.batch import BatchSpec, build_tasks, group_flights, run_batch
from encounters.campaign.store import ResultStore
from encounters.core import loop
from encounters.core.cards import load_card
from encounters.core.intruder_tape import IntruderTape
from encounters.core.loop import run_encounter
from encounters.core.results import Outcome
from sitl.ownship import OwnshipFault, OwnshipFaultKind

SHORT = ("intruder.time_to_cpa_s=6", "thresholds.run_after_cpa_s=1")
SPEC = BatchSpec(cards=("E1-above",), runs=2, weathers=("clear_noon", "light_fog"),
                 perception="surrogate", overrides=SHORT, keep_logs=1)


def _card(weather: str = "clear_noon", *extra: str):
    return load_card("E1-above", [*SHORT, "perception.mode=surrogate",
                                  f"environment.weather={weather}", *extra])


def _same_run(a, b) -> None:
    assert a.result.to_json() == b.result.to_json()
    assert a.log.as_array().tobytes() == b.log.as_array().tobytes()


def test_a_replayed_intruder_gives_the_live_runs_bit_for_bit(monkeypatch):
    loads = []
    real_load = aircraft.load
    monkeypatch.setattr(loop.aircraft, "load", lambda *a, **k: loads.append(a[0]) or real_load(*a, **k))
    live = [run_encounter(_card(w), p, run_index=1) for w, p in
            (("clear_noon", "nominal"), ("clear_noon", "visafe"), ("light_fog", "visafe"))]
    assert len(loads) == 3
    loads.clear()
    tape = IntruderTape()
    taped = [run_encounter(_card(w), p, run_index=1, intruder_tape=tape) for w, p in
             (("clear_noon", "nominal"), ("clear_noon", "visafe"), ("light_fog", "visafe"))]
    assert loads == ["multirotor"] and tape.complete and tape.replays == 2  # flown once
    for a, b in zip(live, taped, strict=True):
        _same_run(a, b)


def test_other_intruder_inputs_are_flown_live_and_recorded_afresh():
    tape = IntruderTape()
    run_encounter(_card(), "nominal", run_index=1, intruder_tape=tape)
    windy = _card("clear_noon", "environment.wind_speed_mps=4.0")
    live = run_encounter(windy, "visafe", run_index=1)
    taped = run_encounter(windy, "visafe", run_index=1, intruder_tape=tape)
    assert tape.replays == 0 and tape.complete  # the wind reaches the intruder: recorded anew
    _same_run(live, taped)
    other_run = run_encounter(windy, "visafe", run_index=2, intruder_tape=tape)
    assert tape.replays == 0
    _same_run(run_encounter(windy, "visafe", run_index=2), other_run)


class _FailingOwnship:
    """TEST DOUBLE around the embedded ownship: an autopilot fault after ``at_tick``."""

    def __init__(self, inner, at_tick: int) -> None:
        self._inner, self._at = inner, at_tick

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def advance_to(self, tick: int) -> None:
        if tick > self._at:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "test double: link lost")
        self._inner.advance_to(tick)


def test_a_recording_cut_short_is_not_replayed():
    tape = IntruderTape()
    cut = run_encounter(_card(), "visafe", run_index=1, intruder_tape=tape,
                        ownship_factory=lambda c, s: _FailingOwnship(loop.embedded_ownship(c, s),
                                                                     600))
    assert cut.result.outcome is Outcome.AUTOPILOT_FAULT and not tape.complete
    after = run_encounter(_card("light_fog"), "visafe", run_index=1, intruder_tape=tape)
    assert tape.complete and tape.replays == 0  # flown live, recorded again
    _same_run(run_encounter(_card("light_fog"), "visafe", run_index=1), after)


def test_a_nominal_run_without_a_kept_log_skips_perception_and_keeps_its_result():
    kept = run_encounter(_card(), "nominal", run_index=1)
    lean = run_encounter(_card(), "nominal", run_index=1, keep_log=False)
    assert kept.result.to_json() == lean.result.to_json()
    assert np.nansum(kept.log.column("est_valid")) > 0  # perception saw the intruder
    assert np.nansum(lean.log.column("est_valid")) == 0  # and was skipped
    visafe = run_encounter(_card(), "visafe", run_index=1, keep_log=False)
    _same_run(run_encounter(_card(), "visafe", run_index=1), visafe)  # ViSafe reads it


def _rows(out: Path) -> dict:
    with ResultStore.in_dir(out) as store:
        return {r.key: (r.result.to_json(), r.log_path and (out / r.log_path).read_bytes())
                for r in store.ok_records()}


@pytest.fixture(scope="module")
def per_flight_rows(tmp_path_factory) -> dict:
    """The batch's rows flown one flight per task (the reference)."""
    out = tmp_path_factory.mktemp("per-flight") / "b"
    summary = run_batch(SPEC, out, workers=0, progress=False, group=False)
    assert (summary.ok, summary.errors, summary.flights) == (8, 0, 7)
    return _rows(out)


def test_a_grouped_batch_gives_the_rows_and_logs_of_the_per_flight_path(tmp_path,
                                                                        per_flight_rows):
    groups = group_flights(build_tasks(SPEC))
    assert [len(g) for g in groups] == [4, 3]  # run 0: 2 weathers x 2 policies; run 1: shared
    grouped = run_batch(SPEC, tmp_path / "grouped", workers=0, progress=False)
    assert (grouped.ok, grouped.errors, grouped.flights) == (8, 0, 7)
    assert _rows(tmp_path / "grouped") == per_flight_rows


FAIL_FLAG = "FLIGHT_GROUP_DOUBLE_FAIL_FLAG"


def flaky_run_encounter(card, policy="nominal", run_index=0, seed=None, intruder_tape=None,
                        keep_log=True):
    """TEST DOUBLE around run_encounter: ViSafe flights of run 1 raise while the flag exists."""
    flag = os.environ.get(FAIL_FLAG)
    if flag and Path(flag).exists() and policy == "visafe" and run_index == 1:
        raise RuntimeError("test double: flight failed")
    return run_encounter(card, policy, run_index, seed, intruder_tape=intruder_tape,
                         keep_log=keep_log)


def test_a_failed_flight_loses_none_of_its_group_and_a_resume_flies_only_it(tmp_path,
                                                                             monkeypatch,
                                                                             per_flight_rows):
    flag = tmp_path / "fail"
    flag.write_text("x")
    monkeypatch.setenv(FAIL_FLAG, str(flag))
    out = tmp_path / "b"
    first = run_batch(SPEC, out, workers=0, progress=False, run_fn=flaky_run_encounter)
    assert (first.ok, first.errors) == (6, 2)  # run 1's shared nominal flight is kept
    before = _rows(out)
    flag.unlink()
    second = run_batch(SPEC, out, workers=0, progress=False, run_fn=flaky_run_encounter,
                       resume=True)
    assert (second.already_done, second.ran, second.errors) == (6, 2, 0)
    after = _rows(out)
    assert all(after[k] == v for k, v in before.items())
    assert after == per_flight_rows


def test_a_worker_dying_in_a_group_fails_only_the_flight_that_kills_it(tmp_path, monkeypatch):
    from tests.unit.encounters.run_double import RUN_FUNCTION

    monkeypatch.setenv("RUN_DOUBLE_DIE_INDEX", "1")
    monkeypatch.setenv("RUN_DOUBLE_DIE_POLICY", "visafe")
    spec = BatchSpec(cards=("E4",), runs=3)
    assert [len(g) for g in group_flights(build_tasks(spec))] == [2, 2, 2]
    s = run_batch(spec, tmp_path, workers=2, run_fn=RUN_FUNCTION, progress=False)
    with ResultStore.in_dir(tmp_path) as store:
        recs = {(r.key.run_index, r.key.policy): r for r in store.records()}
    assert (s.ok, s.errors) == (5, 1) and len(recs) == 6
    assert recs[1, "visafe"].status == "error" and recs[1, "visafe"].error.startswith("WorkerDied")
    # its group was rerun flight by flight: the nominal flight it shared a worker with is kept
    assert all(r.status == "ok" for k, r in recs.items() if k != (1, "visafe"))
