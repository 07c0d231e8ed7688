"""The batch engine, with the run_double test double as the per-run function.

The kill tests run a batch in a subprocess (its own session, so the driver and its workers
can be killed together, like a crash), kill it mid-way, resume, and check that nothing was
lost or duplicated and that every stored result is the one its task gives.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import random
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from encounters.campaign import batch
from encounters.campaign.batch import BatchSpec, build_tasks, expand_card_refs, parse_weathers, run_batch
from encounters.campaign.store import STORE_FILE, ResultStore, StoreError
from encounters.cli import batch as batch_cmd
from encounters.core.cards import WEATHERS, load_card
from encounters.core.errors import VisafeSimError
from tests.unit.encounters.run_double import RUN_FUNCTION, fake_run_encounter

ROOT = Path(__file__).resolve().parents[3]


def _expected(task_key, card_ref):
    card = load_card(card_ref, [f"environment.weather={task_key.weather}"])
    return fake_run_encounter(card, task_key.policy, task_key.run_index, task_key.seed).result


def _store_rows(out: Path) -> list[tuple]:
    db = sqlite3.connect(out / STORE_FILE)
    rows = db.execute("SELECT scenario, weather, policy, run_index, seed, status, finished_at "
                      "FROM runs").fetchall()
    db.close()
    return rows


def test_card_arguments_expand_as_documented(tmp_path):
    assert expand_card_refs(["E1"]) == ["E1-above", "E1-below"]
    assert expand_card_refs(["e1-below", "E4"]) == ["E1-below", "E4"]
    assert expand_card_refs(["E*-below"]) == ["E1-below", "E2-below", "E3-below"]
    assert expand_card_refs(["E1", "E1-above"]) == ["E1-above", "E1-below"]
    assert len(expand_card_refs(["all"])) == 12  # Table I (8) and the four S cards
    path = tmp_path / "mine.toml"
    path.write_text('id = "mine"\n')
    assert expand_card_refs([str(path)]) == [str(path)]
    with pytest.raises(VisafeSimError, match="matches no built-in card"):
        expand_card_refs(["Z*"])
    with pytest.raises(VisafeSimError, match="unknown card id"):
        build_tasks(BatchSpec(cards=("E9",)))


def test_weathers_and_policies_are_checked():
    assert parse_weathers("all") == WEATHERS
    assert parse_weathers("dusk,haze") == ("dusk", "haze")
    with pytest.raises(VisafeSimError, match="allowed: all, clear_noon"):
        parse_weathers("dusk,fog")
    with pytest.raises(VisafeSimError, match="nominal, visafe"):
        batch.parse_policies("nominal,cbf")


@pytest.mark.parametrize("share", [True, False])
def test_tasks_cover_horizons_weathers_policies_with_paired_seeds(share):
    tasks = build_tasks(BatchSpec(cards=("E1",), runs=3, weathers=WEATHERS,
                                  share_nominal=share))
    keys = [k for t in tasks for k in t.keys]
    assert len(keys) == len(set(keys)) == 2 * 10 * 2 * 3
    by_key = {(k.scenario, k.weather, k.run_index): set() for k in keys}
    for k in keys:
        by_key[(k.scenario, k.weather, k.run_index)].add((k.policy, k.seed))
    assert all(len({s for _, s in v}) == 1 and len(v) == 2 for v in by_key.values())
    assert {t.card.environment.weather for t in tasks} == set(WEATHERS)
    assert [t.key.run_index for t in tasks] == sorted(t.key.run_index for t in tasks)
    assert sum(t.keep_log for t in tasks) == 2 * 10 * 2  # run 0 of each scenario/policy
    # shared: nominal runs 1, 2 fly once for all ten weathers; run 0 flies in each weather
    nominal = [t for t in tasks if t.key.policy == "nominal"]
    assert len(nominal) == (2 * (10 + 2) if share else 2 * 10 * 3)
    assert all(not t.also for t in tasks if t.key.policy == "visafe" or t.key.run_index == 0)
    seeded = build_tasks(BatchSpec(cards=("E1",), runs=1, seed=5))
    assert {t.key.seed for t in seeded} == {5}


def test_shared_nominal_runs_give_the_same_rows(tmp_path):
    spec = BatchSpec(cards=("E1-above",), runs=3, weathers=("dusk", "haze", "overcast"))
    a = run_batch(spec, tmp_path / "a", workers=0, run_fn=RUN_FUNCTION, progress=False)
    b = run_batch(dataclasses.replace(spec, share_nominal=False), tmp_path / "b", workers=0,
                  run_fn=RUN_FUNCTION, progress=False)
    assert (a.ran, a.flights, b.ran, b.flights) == (18, 3 + 2 + 9, 18, 18)
    with ResultStore.in_dir(tmp_path / "a") as sa, ResultStore.in_dir(tmp_path / "b") as sb:
        ra, rb = sa.ok_records(), sb.ok_records()
    assert [(r.key, r.result) for r in ra] == [(r.key, r.result) for r in rb]


def test_weather_dependent_nominal_runs_are_flagged(tmp_path, monkeypatch):
    monkeypatch.setenv("RUN_DOUBLE_NOMINAL_WEATHER", "1")
    notes = []
    run_batch(BatchSpec(cards=("E4",), runs=2, weathers=("dusk", "haze")), tmp_path, workers=0,
              run_fn=RUN_FUNCTION, progress=False, echo=notes.append)
    assert any(n.startswith("WARNING: nominal run 0 of E4 differs") for n in notes)


def test_serial_and_two_workers_give_the_same_results(tmp_path):
    spec = BatchSpec(cards=("E1-above", "E4"), runs=4, weathers=("dusk", "haze"))
    s0 = run_batch(spec, tmp_path / "w0", workers=0, run_fn=RUN_FUNCTION, progress=False)
    s2 = run_batch(spec, tmp_path / "w2", workers=2, run_fn=RUN_FUNCTION, progress=False)
    assert s0.ok == s2.ok == 32 and s0.errors == s2.errors == 0
    with ResultStore.in_dir(tmp_path / "w0") as a, ResultStore.in_dir(tmp_path / "w2") as b:
        ra, rb = a.ok_records(), b.ok_records()
    assert [r.key for r in ra] == [r.key for r in rb]
    assert [r.result.to_json() for r in ra] == [r.result.to_json() for r in rb]
    logs = sorted(p.name for p in (tmp_path / "w2" / "logs").iterdir())
    assert len(logs) == 2 * 2 * 2 and all("__r0__" in n for n in logs)


def test_existing_batch_needs_resume_and_a_resume_must_match(tmp_path):
    spec = BatchSpec(cards=("E4",), runs=2)
    run_batch(spec, tmp_path, workers=0, run_fn=RUN_FUNCTION, progress=False)
    with pytest.raises(StoreError, match="already holds a batch"):
        run_batch(spec, tmp_path, workers=0, run_fn=RUN_FUNCTION, progress=False)
    with pytest.raises(StoreError, match="policies"):
        run_batch(BatchSpec(cards=("E4",), runs=2, policies=("visafe",)), tmp_path,
                  workers=0, run_fn=RUN_FUNCTION, resume=True, progress=False)
    with pytest.raises(StoreError, match="overrides"):
        run_batch(BatchSpec(cards=("E4",), runs=2, overrides=("cbf.d_thr_m=31",)), tmp_path,
                  workers=0, run_fn=RUN_FUNCTION, resume=True, progress=False)
    more = run_batch(BatchSpec(cards=("E4",), runs=3), tmp_path, workers=0, run_fn=RUN_FUNCTION,
                     resume=True, progress=False)  # more runs: only the new ones run
    assert (more.already_done, more.ran) == (4, 2)


def test_resume_refuses_a_card_file_that_changed(tmp_path):
    card = tmp_path / "mine.toml"
    card.write_text('id = "mine"\nruns = 2\n[intruder]\nmiss_distance_m = 20.0\n')
    spec = BatchSpec(cards=(str(card),))
    run_batch(spec, tmp_path / "b", workers=0, run_fn=RUN_FUNCTION, progress=False)
    card.write_text('id = "mine"\nruns = 2\n[intruder]\nmiss_distance_m = 25.0\n')
    with pytest.raises(StoreError, match="card mine/clear_noon has changed"):
        run_batch(spec, tmp_path / "b", workers=0, run_fn=RUN_FUNCTION, resume=True,
                  progress=False)



def test_fingerprint_ignores_a_key_added_later_with_its_default():
    @dataclasses.dataclass(frozen=True)
    class Leg:  # a card part as an older version had it
        speed_mps: float = 10.0
        side: str = "left"

    older = Leg(speed_mps=12.0)

    @dataclasses.dataclass(frozen=True)
    class Leg:  # noqa: F811  the same part after a version added a key with a default
        speed_mps: float = 10.0
        side: str = "left"
        margin_m: float = 0.0

    assert batch._canonical_text(older) == batch._canonical_text(Leg(speed_mps=12.0))
    assert batch._canonical_text(older) != batch._canonical_text(Leg(speed_mps=12.0, margin_m=3.0))
    # a value equal to the default but of another type or sign is not the default
    assert batch._canonical_text(Leg(speed_mps=-0.0)) != batch._canonical_text(Leg(speed_mps=0.0))
    card = load_card("E1-above")
    assert batch.card_fingerprint(card) != batch.card_fingerprint(
        dataclasses.replace(card, seed=card.seed + 1))


def test_resume_takes_a_batch_begun_with_older_fingerprints_and_spec(tmp_path):
    spec = BatchSpec(cards=("E4",), runs=2)
    run_batch(spec, tmp_path, workers=0, run_fn=RUN_FUNCTION, progress=False)
    with ResultStore.in_dir(tmp_path) as store:  # as an older version wrote it
        manifest = store.manifest()
        manifest["cards"] = {k: batch.legacy_card_fingerprint(load_card("E4"))
                             for k in manifest["cards"]}
        del manifest["spec"]["keep_logs"]
        store.set_manifest(manifest)
    more = run_batch(BatchSpec(cards=("E4",), runs=3), tmp_path, workers=0, run_fn=RUN_FUNCTION,
                     resume=True, progress=False)
    assert (more.already_done, more.ran) == (4, 2)
    # a key the older batch lacked, now given another value than its default, is a change
    with ResultStore.in_dir(tmp_path) as store:
        manifest = store.manifest()
        del manifest["spec"]["keep_logs"]
        store.set_manifest(manifest)
    with pytest.raises(StoreError, match="keep_logs"):
        run_batch(BatchSpec(cards=("E4",), runs=3, keep_logs=0), tmp_path, workers=0,
                  run_fn=RUN_FUNCTION, resume=True, progress=False)

def test_crashed_runs_are_recorded_and_retried_on_resume(tmp_path, monkeypatch):
    flag = tmp_path / "fail"
    flag.write_text("x")
    monkeypatch.setenv("RUN_DOUBLE_FAIL_FLAG", str(flag))
    spec = BatchSpec(cards=("E4",), runs=3)
    first = run_batch(spec, tmp_path / "b", workers=0, run_fn=RUN_FUNCTION, progress=False)
    assert (first.ok, first.errors) == (0, 6)
    with ResultStore.in_dir(tmp_path / "b") as store:
        errs = list(store.records("error"))
    assert len(errs) == 6 and "double failure" in errs[0].error and "Traceback" in errs[0].error
    flag.unlink()
    second = run_batch(spec, tmp_path / "b", workers=0, run_fn=RUN_FUNCTION, resume=True,
                       progress=False)
    assert (second.already_done, second.ok, second.errors) == (0, 6, 0)
    with ResultStore.in_dir(tmp_path / "b") as store:
        recs = list(store.records())
    assert all(r.status == "ok" and r.attempts == 2 for r in recs) and len(recs) == 6


def test_a_dying_worker_fails_only_its_own_run(tmp_path, monkeypatch):
    monkeypatch.setenv("RUN_DOUBLE_DIE_INDEX", "1")
    s = run_batch(BatchSpec(cards=("E4",), runs=3, policies=("nominal",)), tmp_path, workers=2,
                  run_fn=RUN_FUNCTION, progress=False)
    with ResultStore.in_dir(tmp_path) as store:
        recs = {r.key.run_index: r for r in store.records()}
    assert (s.ok, s.errors) == (2, 1)
    assert recs[1].status == "error" and recs[1].error.startswith("WorkerDied")
    assert recs[0].status == recs[2].status == "ok"


def test_engine_ray_without_ray_is_one_line_error(tmp_path):
    pytest.importorskip("encounters.campaign.batch")
    try:
        import ray  # noqa: F401
    except ImportError:
        with pytest.raises(VisafeSimError, match=r"pip install 'visafe-sim\[ray\]'"):
            run_batch(BatchSpec(cards=("E4",), runs=1), tmp_path, engine="ray",
                      run_fn=RUN_FUNCTION, progress=False)
        assert not (tmp_path / STORE_FILE).exists()
    else:
        pytest.skip("ray is installed")


def test_engine_ray_gives_the_local_results(tmp_path):
    pytest.importorskip("ray")
    spec = BatchSpec(cards=("E4",), runs=3)
    run_batch(spec, tmp_path / "local", workers=0, run_fn=RUN_FUNCTION, progress=False)
    run_batch(spec, tmp_path / "ray", workers=2, engine="ray", run_fn=RUN_FUNCTION,
              progress=False)
    with ResultStore.in_dir(tmp_path / "local") as a, ResultStore.in_dir(tmp_path / "ray") as b:
        assert [r.result for r in a.ok_records()] == [r.result for r in b.ok_records()]


DRIVER = textwrap.dedent("""
    import signal, sys
    # Ctrl-C as in a terminal, even when the suite runs as a background job (SIGINT ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from pathlib import Path
    from encounters.campaign.batch import BatchSpec, run_batch
    from tests.unit.encounters.run_double import RUN_FUNCTION
    run_batch(BatchSpec(cards=("E1", "E4"), runs=8), Path(sys.argv[1]), workers=2,
              run_fn=RUN_FUNCTION, progress=False, resume=sys.argv[2:] == ["--resume"])
""")
TOTAL = 3 * 2 * 8


def _start_driver(out: Path, sleep_s: str, resume: bool = False) -> subprocess.Popen:
    env = {**os.environ, "RUN_DOUBLE_SLEEP_S": sleep_s}
    args = [str(out)] + (["--resume"] if resume else [])
    return subprocess.Popen([sys.executable, "-c", DRIVER, *args], cwd=ROOT, env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


def _wait_for_rows(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (out / STORE_FILE).exists():
            try:
                if len(_store_rows(out)) >= n:
                    return
            except sqlite3.OperationalError:
                pass
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.05)
    raise AssertionError("the batch made no progress")


def _check_complete(out: Path) -> None:
    rows = _store_rows(out)
    keys = [r[:5] for r in rows]
    assert len(keys) == len(set(keys)) == TOTAL
    assert all(r[5] == "ok" for r in rows)
    with ResultStore.in_dir(out) as store:
        assert store.keys_with_duplicates() == []
        refs = {"E1-above": "E1-above", "E1-below": "E1-below", "E4": "E4"}
        for rec in store.ok_records():  # nothing corrupted: each row is its task's result
            assert rec.result == _expected(rec.key, refs[rec.key.scenario])


@pytest.mark.parametrize("sig", [
    pytest.param(signal.SIGKILL, id="kill-9"),
    pytest.param(signal.SIGINT, id="ctrl-c", marks=pytest.mark.slow),
    pytest.param(signal.SIGTERM, id="sigterm"),
])
def test_batch_killed_mid_way_resumes_with_nothing_lost_or_duplicated(tmp_path, sig):
    out = tmp_path / "batch"
    proc = _start_driver(out, "0.15")
    try:
        _wait_for_rows(out, 6, proc)
        if sig == signal.SIGKILL:
            os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, like a crash
        else:
            os.kill(proc.pid, sig)  # Ctrl-C or a service manager's SIGTERM reaches the driver
        proc.wait(timeout=60)
        if sig == signal.SIGTERM:  # handled: the driver stops its pool and exits by itself
            assert b"BatchTerminated" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    before = {r[:5]: r[6] for r in _store_rows(out)}
    assert 6 <= len(before) < TOTAL
    summary = run_batch(BatchSpec(cards=("E1", "E4"), runs=8), out, workers=0,
                        run_fn=RUN_FUNCTION, resume=True, progress=False)
    assert summary.already_done == len(before)
    assert summary.ran == TOTAL - len(before)
    _check_complete(out)
    after = {r[:5]: r[6] for r in _store_rows(out)}
    assert all(after[k] == v for k, v in before.items())  # finished rows were not redone


def test_batch_killed_at_random_points_again_and_again_loses_and_duplicates_nothing(tmp_path):
    """kill -9 of the driver and its workers three times, each at a random moment."""
    rng = random.Random(20261213)  # the kill points: after a random number of rows, plus a
    out = tmp_path / "batch"       # random fraction of a run, so a kill can land mid-write
    before: dict[tuple, str] = {}
    for attempt in range(3):
        proc = _start_driver(out, "0.15", resume=attempt > 0)
        try:
            _wait_for_rows(out, len(before) + rng.randint(1, 8), proc)
            time.sleep(rng.uniform(0.0, 0.15))
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        rows = {r[:5]: r[6] for r in _store_rows(out)}
        assert len(rows) == len(_store_rows(out)) < TOTAL
        assert all(rows[k] == v for k, v in before.items())  # finished rows stay as they were
        before = rows
    summary = run_batch(BatchSpec(cards=("E1", "E4"), runs=8), out, workers=0,
                        run_fn=RUN_FUNCTION, resume=True, progress=False)
    assert (summary.already_done, summary.ran) == (len(before), TOTAL - len(before))
    _check_complete(out)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    batch_cmd.add_parser(sub)
    return parser


def test_cmd_batch_prints_tables_and_a_bare_resume_reuses_the_manifest(tmp_path, capsys):
    out = tmp_path / "b"
    args = _parser().parse_args(["batch", "E1-above", "--runs", "3", "--out", str(out),
                                 "--workers", "0", "--run-function", RUN_FUNCTION,
                                 "--no-progress"])
    assert batch_cmd.cmd_batch(args) == 0
    text = capsys.readouterr().out
    assert "6 ok, 0 errors" in text and "E1" in text and "P(NMAC)" in text
    args = _parser().parse_args(["batch", "--resume", "--runs", "4", "--out", str(out),
                                 "--workers", "0", "--run-function", RUN_FUNCTION,
                                 "--no-progress"])
    assert batch_cmd.cmd_batch(args) == 0
    assert "2 ok" in capsys.readouterr().out
    assert len(_store_rows(out)) == 8
    with pytest.raises(VisafeSimError, match="at least one CARD"):
        batch_cmd.spec_from_args(_parser().parse_args(["batch", "--out", str(tmp_path / "new")]))
    bad = _parser().parse_args(["batch", "E4", "--out", str(tmp_path / "x"),
                                "--run-function", "nope"])
    with pytest.raises(VisafeSimError, match="MODULE:FUNCTION"):
        batch_cmd.cmd_batch(bad)


def test_report_is_self_contained_with_tables_beside_the_paper(tmp_path, capsys):
    import base64
    import re

    from encounters.cli import main

    out = tmp_path / "b"
    run_batch(BatchSpec(cards=("E1",), runs=3, weathers=("dusk", "haze")), out, workers=0,
              run_fn=RUN_FUNCTION, progress=False)
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "src=\"http" not in page and "<script" not in page  # nothing fetched
    pngs = re.findall(r'data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(pngs) == 1 + 3 + 2  # histograms, 3 bar charts, E1 nominal + visafe examples
    assert all(base64.b64decode(p)[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "35.55±14.00" in page  # the paper's E1 ViSafe separation beside ours
    assert (out / "tables_summary.csv").read_text().startswith("row,level,policy")
    assert "E1-below/haze" in (out / "tables_scenarios.csv").read_text()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert "no batch here" in capsys.readouterr().err


def test_real_nominal_runs_do_not_depend_on_the_weather():
    """The premise of shared nominal runs, on the real loop (short E1 head-on, in range)."""
    from encounters.core.loop import run_encounter

    texts = set()
    for weather in ("clear_noon", "light_fog"):
        card = load_card("E1-above", [f"environment.weather={weather}",
                                      "perception.mode=surrogate",
                                      "intruder.time_to_cpa_s=6", "thresholds.run_after_cpa_s=1"])
        texts.add(run_encounter(card, policy="nominal", run_index=3).result.to_json())
    assert len(texts) == 1
