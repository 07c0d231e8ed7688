"""The SQLite results store: keys, statuses, retries, atomicity, durability under kill -9."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from encounters.campaign.store import STORE_FILE, ResultStore, StoreError, TaskInfo, TaskKey
from encounters.core.cards import load_card
from tests.unit.encounters.run_double import fake_run_encounter

ROOT = Path(__file__).resolve().parents[3]
INFO = TaskInfo("E1", "head-on", "above", True, "truth")


def _result(run_index: int = 0, policy: str = "nominal"):
    return fake_run_encounter(load_card("E1-above"), policy, run_index, 7).result


def _key(run_index: int = 0, policy: str = "nominal") -> TaskKey:
    return TaskKey("E1-above", "clear_noon", policy, run_index, 7)


def test_ok_rows_round_trip_and_are_keyed(tmp_path):
    with ResultStore.in_dir(tmp_path) as store:
        for i in range(3):
            store.record(_key(i), INFO, result=_result(i), wall_time_s=0.5, log_path=None)
        store.record(_key(0, "visafe"), INFO, result=_result(0, "visafe"))
    with ResultStore.in_dir(tmp_path) as store:  # reopened: persisted
        recs = store.ok_records()
        assert [r.key for r in recs] == sorted(r.key for r in recs)
        assert len(recs) == 4
        assert store.finished_keys() == {_key(0), _key(1), _key(2), _key(0, "visafe")}
        assert recs[0].result == _result(0)
        assert recs[0].info == INFO
        assert store.counts() == {"ok": 4, "error": 0}
        assert store.keys_with_duplicates() == []


def test_error_is_kept_then_replaced_by_the_retry(tmp_path):
    with ResultStore.in_dir(tmp_path) as store:
        store.record(_key(1), INFO, error="RuntimeError: boom\ntraceback")
        assert _key(1) not in store.finished_keys()
        (err,) = store.records("error")
        assert err.error.startswith("RuntimeError: boom") and err.result is None
        store.record(_key(1), INFO, result=_result(1))
        (rec,) = store.records()
        assert rec.status == "ok" and rec.attempts == 2 and rec.error == ""
        # an ok row is never overwritten by a later error
        store.record(_key(1), INFO, error="late failure")
        (rec,) = store.records()
        assert rec.status == "ok" and rec.result == _result(1)


def test_record_needs_exactly_one_of_result_or_error(tmp_path):
    with ResultStore.in_dir(tmp_path) as store:
        with pytest.raises(StoreError):
            store.record(_key(), INFO)
        with pytest.raises(StoreError):
            store.record(_key(), INFO, result=_result(), error="x")
        assert store.counts() == {"ok": 0, "error": 0}


def test_failed_transaction_rolls_back(tmp_path):
    with ResultStore.in_dir(tmp_path) as store:
        with pytest.raises(RuntimeError):
            with store._transaction() as db:
                db.execute("INSERT INTO meta(key, value) VALUES ('x', 'y')")
                raise RuntimeError("crash inside the transaction")
        assert store.get_meta("x") is None


def test_wal_mode_manifest_and_schema_version(tmp_path):
    with ResultStore.in_dir(tmp_path) as store:
        store.set_manifest({"spec": {"runs": 3}, "cards": {}})
        assert store.manifest() == {"spec": {"runs": 3}, "cards": {}}
    db = sqlite3.connect(tmp_path / STORE_FILE)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    db.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="schema 99"):
        ResultStore.in_dir(tmp_path)


def test_unopenable_store_is_one_line_error(tmp_path):
    (tmp_path / STORE_FILE).write_text("this is not a database")
    with pytest.raises(StoreError, match="cannot open"):
        ResultStore.in_dir(tmp_path)


def test_committed_rows_survive_kill_9_of_the_writer(tmp_path):
    script = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        from tests.unit.encounters.test_store import INFO, _key, _result
        from encounters.campaign.store import ResultStore
        store = ResultStore.in_dir(Path({str(tmp_path)!r}))
        for i in range(5):
            store.record(_key(i), INFO, result=_result(i))
        store._db.execute("BEGIN IMMEDIATE")
        store._db.execute("DELETE FROM runs")  # uncommitted when killed
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert (tmp_path / f"{STORE_FILE}-wal").exists() or (tmp_path / STORE_FILE).exists()
    with ResultStore.in_dir(tmp_path) as store:
        assert store.finished_keys() == {_key(i) for i in range(5)}
        assert store.keys_with_duplicates() == []
    assert os.path.getsize(tmp_path / STORE_FILE) > 0


def test_one_driver_at_a_time(tmp_path):
    from encounters.campaign.batch import BatchSpec, run_batch
    from encounters.campaign.store import BatchLock
    from tests.unit.encounters.run_double import RUN_FUNCTION

    with BatchLock(tmp_path):
        with pytest.raises(StoreError, match=rf"another batch \(pid {os.getpid()}\)"):
            run_batch(BatchSpec(cards=("E4",), runs=1), tmp_path, workers=0,
                      run_fn=RUN_FUNCTION, resume=True, progress=False)
        with pytest.raises(StoreError):
            BatchLock(tmp_path).__enter__()
    with BatchLock(tmp_path):  # released: free again
        pass
    s = run_batch(BatchSpec(cards=("E4",), runs=1), tmp_path, workers=0, run_fn=RUN_FUNCTION,
                  resume=True, progress=False)
    assert s.ok == 2
