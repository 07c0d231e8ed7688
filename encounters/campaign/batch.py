"""Batch Monte Carlo campaigns: ``visafe-sim batch CARDS... --runs N --out DIR``.

A batch is a set of independent tasks, one per (scenario, weather, policy, run_index, seed)
(:class:`~encounters.campaign.store.TaskKey`). Each task loads nothing and shares nothing: it flies the
(already overridden) card with ``run_fn(card, policy=..., run_index=..., seed=...)``, by default
:func:`encounters.core.loop.run_encounter`, so the same task gives the same result on any
engine, worker count or order. Nominal and ViSafe runs of one (scenario, weather, run_index)
share the seed, so they fly the same randomised plan (paired runs).

Card arguments (decision, printed at the start of every batch):

- ``E1`` (a built-in id that exists above and below the horizon) expands to both horizons,
  ``E1-above`` and ``E1-below``; an exact built-in id (``E1-below``, ``E4``) or a ``.toml`` path
  is one card; ``all`` is every built-in card; a pattern with ``*?[`` (``'E*-below'``) matches
  the built-in ids. The paper's simulated campaign (3 geometries x 2 horizons x 10 weathers x
  200 runs x 2 policies = 24,000 runs) is ``visafe-sim batch E1 E2 E3 --weathers all --runs 200``.
- ``--weathers all`` flies each card in the ten presets of :data:`encounters.core.cards.WEATHERS`
  (override ``environment.weather``); ``--weathers dusk,haze`` a list; default: the card's own.
- ``--seed S`` gives every card seed S; without it each card keeps its own seed. All weathers
  of one card share the seeds (common random numbers: weather differences are not masked by
  different draws of the geometry).

Engines: ``local`` (default) is a ``concurrent.futures.ProcessPoolExecutor`` of ``--workers``
spawned processes (``--workers 0`` runs in the driver process, for debugging); ``ray`` runs
the same tasks as Ray tasks (optional extra ``visafe-sim[ray]``; ``--ray-address`` joins an
existing cluster, otherwise a local one is started with ``--workers`` CPUs). Only the driver
writes the store (:mod:`encounters.campaign.store`); workers return their results, including the
bytes of the trajectory logs kept for the first ``--keep-logs`` run indices of each
scenario/weather/policy, so the same code serves a remote Ray cluster.

Flight groups (default; ``--no-group-flights`` turns them off): a worker gets all the flights
of one scenario, run index and seed at once (the nominal one and each weather's ViSafe one,
cards equal but for the weather; :func:`group_flights`) and flies them in one process with one
:class:`~encounters.core.intruder_tape.IntruderTape`: the first flight flies the open-loop
intruder in JSBSim, the others replay it, bit for bit (the weather only reaches the
perception). Flights whose log is not kept get ``keep_log=False`` (a nominal one then skips
perception and fusion). Both need a run function that takes ``intruder_tape`` and
``keep_log`` (the default does); with any other one every flight is its own task, as before.
Every flight still gets its own row, its own error and its own retry; a resume regroups only
the flights not finished.

Failures: an exception inside a run is recorded as an ``error`` row with its traceback and
retried on ``--resume``; the other flights of its group go on. A worker process that dies
(killed, crashed, out of memory) breaks the pool: the flights in flight are rerun on a fresh
pool one flight at a time, so that the one that kills its worker again, alone, is recorded as
an error (``WorkerDied``) and the others finish. Ctrl-C stops the workers and keeps every run
committed so far; ``--resume`` continues. ``kill -9`` of the driver loses only the runs in
flight (a group is recorded when its last flight lands: up to two groups per worker are never
recorded, so they run again on resume). One driver at a time may work in a directory
(``DIR/.batch.lock``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fnmatch
import hashlib
import importlib
import inspect
import json
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from encounters.campaign.store import STORE_FILE, BatchLock, ResultStore, StoreError, TaskInfo, TaskKey
from encounters.core.cards import (
    HORIZONS,
    WEATHERS,
    Card,
    builtin_card_ids,
    load_card,
    parse_override,
    perception_override,
)
from encounters.core.errors import VisafeSimError
from encounters.core.results import EncounterResult

ENGINES = ("local", "ray")
POLICIES = ("nominal", "visafe")
DEFAULT_RUN_FUNCTION = "encounters.core.loop:run_encounter"
RAY_TASK_RETRIES = 1
LOGS_DIR = "logs"
MAX_RUNS = 1_000_000
"""Most runs per scenario and policy of one batch (a card's ``runs`` has the same bound)."""


class RunFunction(Protocol):
    """What a batch calls per task: :func:`encounters.core.loop.run_encounter`'s signature.

    It returns an object with ``.result`` (:class:`EncounterResult`), ``.wall_time_s`` (s) and
    ``.log`` (with ``write_parquet(path)``; may be None). For process engines it must be a
    top-level (importable) function.
    """

    def __call__(self, card: Card, policy: str = ..., run_index: int = ...,
                 seed: int | None = ...) -> Any:
        """Fly one run."""
        ...


@dataclass(frozen=True)
class BatchSpec:
    """What a batch runs (stored as its manifest; a resume must match it).

    Attributes:
        cards: the card arguments as given (expanded by :func:`expand_card_refs`).
        runs: run indices 0..runs-1 of every scenario (None: each card's own ``runs``).
        seed: the seed of every card (None: each card's own).
        weathers: the weather presets (empty: each card's own).
        policies: the policies flown on the same seeds.
        perception: perception mode override (None: each card's own).
        overrides: ``--set key=value`` overrides applied to every card.
        keep_logs: trajectory logs are kept for run indices below this.
        share_nominal: fly each nominal run once for all weathers (see :func:`build_tasks`).
    """

    cards: tuple[str, ...]
    runs: int | None = None
    seed: int | None = None
    weathers: tuple[str, ...] = ()
    policies: tuple[str, ...] = POLICIES
    perception: str | None = None
    overrides: tuple[str, ...] = ()
    keep_logs: int = 1
    share_nominal: bool = True

    def __post_init__(self) -> None:
        """Refuse a spec that no batch can fly, before any card is loaded or anything written.

        ``runs``: 1 .. :data:`MAX_RUNS` (a card's own ``runs`` has the same bound); ``seed``:
        0 .. 2**63 - 1 (what the store holds); ``keep_logs``: >= 0.
        """
        from encounters.core.seeding import check_seed

        if self.runs is not None and (isinstance(self.runs, bool) or not isinstance(self.runs, int)
                                      or not 1 <= self.runs <= MAX_RUNS):
            raise VisafeSimError(f"--runs {self.runs}: allowed 1 .. {MAX_RUNS}")
        if self.seed is not None:
            check_seed(self.seed)
        if isinstance(self.keep_logs, bool) or not isinstance(self.keep_logs, int) \
                or self.keep_logs < 0:
            raise VisafeSimError(f"--keep-logs {self.keep_logs}: must be >= 0")


@dataclass(frozen=True)
class Task:
    """One run to fly: its key, its grouping, the card and whether to keep its log.

    ``also`` holds the keys of the other weathers that share its result (nominal runs, see
    :func:`build_tasks`).
    """

    key: TaskKey
    info: TaskInfo
    card: Card
    keep_log: bool
    also: tuple[TaskKey, ...] = ()

    @property
    def keys(self) -> tuple[TaskKey, ...]:
        """Every store key this task fills."""
        return (self.key, *self.also)


@dataclass(frozen=True)
class TaskOutcome:
    """What a worker returns for one task (picklable; no live objects).

    Attributes:
        key: the task.
        result: the run's result, or None when it raised.
        error: "" or the exception with its traceback.
        log_parquet: the trajectory log as Parquet bytes (only for kept logs), or None.
        wall_time_s: wall-clock time of the run, s.
    """

    key: TaskKey
    result: EncounterResult | None
    error: str
    log_parquet: bytes | None
    wall_time_s: float


@dataclass(frozen=True)
class BatchSummary:
    """How a batch call went: task counts and wall time (s)."""

    out_dir: Path
    total: int
    already_done: int
    ran: int
    ok: int
    errors: int
    wall_time_s: float
    error_samples: tuple[str, ...] = ()
    first_to_last_s: float = 0.0
    flights: int = 0

    @property
    def runs_per_s(self) -> float:
        """Runs finished per wall-clock second in this call (worker start-up included)."""
        return self.ran / self.wall_time_s if self.wall_time_s > 0 else 0.0

    @property
    def steady_runs_per_s(self) -> float:
        """Rows per second between the first and the last finished flight.

        Worker start-up is excluded; a shared nominal flight fills several rows. With flight
        groups the flights land a group at a time, so the first groups' flying time is left
        out too: on a batch of a few groups per worker this overstates the rate (compare
        ``runs_per_s``).
        """
        if self.flights < 2 or self.first_to_last_s <= 0:
            return self.runs_per_s
        return self.ran * (self.flights - 1) / self.flights / self.first_to_last_s


# ---------------------------------------------------------------------------------------------
# Expanding cards and tasks


def expand_card_refs(refs: Iterable[str]) -> list[str]:
    """Card arguments -> card ids / paths (see the module docstring), order kept, no repeats."""
    ids = builtin_card_ids()
    by_lower = {i.lower(): i for i in ids}
    out: list[str] = []
    for ref in refs:
        low = ref.lower()
        if low == "all":
            found = list(ids)
        elif any(ch in ref for ch in "*?["):
            found = [i for i in ids if fnmatch.fnmatchcase(i.lower(), low)]
            if not found:
                raise VisafeSimError(f"card pattern {ref!r} matches no built-in card; "
                                     f"built-in cards: {', '.join(ids)}")
        elif ref.endswith(".toml") or Path(ref).exists():
            found = [ref]
        elif low in by_lower:
            found = [by_lower[low]]
        elif all(f"{low}-{h}" in by_lower for h in HORIZONS):
            found = [by_lower[f"{low}-{h}"] for h in HORIZONS]
        else:
            found = [ref]  # load_card names the problem and the allowed ids
        out.extend(f for f in found if f not in out)
    return out


def group_of(card_id: str) -> tuple[str, bool]:
    """(paper scenario, paired): ``E1-above`` -> (``E1``, True); ``E4`` -> (``E4``, False)."""
    for horizon in HORIZONS:
        suffix = f"-{horizon}"
        if card_id.lower().endswith(suffix):
            return card_id[: -len(suffix)], True
    return card_id, False


def card_fingerprint(card: Card) -> str:
    """SHA-256 (16 hex digits) of the card's contents (not of where it came from).

    Hashes :func:`_canonical_text`: only the fields whose values differ from their defaults, so
    a later version that adds a card key with a default (one that flies as before) keeps the
    fingerprints of older batches, and ``--resume`` still takes them.
    """
    text = _canonical_text(dataclasses.replace(card, source=""))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def legacy_card_fingerprint(card: Card) -> str:
    """The fingerprint of batches begun before :func:`card_fingerprint` left out defaults."""
    text = repr(dataclasses.replace(card, source=""))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _canonical_text(value: Any) -> str:
    """repr-like text of a card's value: a dataclass by its non-default fields, by name."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        parts = []
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if f.default is not dataclasses.MISSING:
                default: Any = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                default = dataclasses.MISSING
            # equal type and repr: -0.0 is not 0.0, 1 is not 1.0, NaN is NaN
            if default is not dataclasses.MISSING and type(v) is type(default) \
                    and repr(v) == repr(default):
                continue
            parts.append(f"{f.name}={_canonical_text(v)}")
        return f"{type(value).__name__}({', '.join(parts)})"
    if isinstance(value, tuple | list):
        return "(" + ", ".join(_canonical_text(v) for v in value) + ",)"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {_canonical_text(value[k])}" for k in sorted(value)) + "}"
    return repr(value)


def parse_weathers(text: str | None) -> tuple[str, ...]:
    """``all`` | comma list | None -> weather presets (empty: the cards' own)."""
    if not text:
        return ()
    if text.strip().lower() == "all":
        return WEATHERS
    names = tuple(w.strip() for w in text.split(",") if w.strip())
    bad = [w for w in names if w not in WEATHERS]
    if bad:
        raise VisafeSimError(f"--weathers {bad[0]!r} is not a preset; allowed: all, "
                             + ", ".join(WEATHERS))
    return names


def parse_policies(text: str) -> tuple[str, ...]:
    """``nominal,visafe`` -> a tuple of policies (checked)."""
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [p for p in names if p not in POLICIES]
    if bad or not names:
        raise VisafeSimError(f"--policies {text!r}: allowed: a comma list of "
                             + ", ".join(POLICIES))
    return names


def load_scenarios(spec: BatchSpec) -> list[Card]:
    """Load the cards of a batch, one per (card, weather), overridden and validated."""
    cards: list[Card] = []
    seen: dict[tuple[str, str], str] = {}
    if spec.weathers:
        for text in spec.overrides:
            if parse_override(text)[0][:2] in (["environment", "weather"], ["environment"]):
                raise VisafeSimError(f"--set {text} and --weathers both set the weather; give "
                                     "one of them")
    for ref in expand_card_refs(spec.cards):
        extra = perception_override(list(spec.overrides), spec.perception)
        base = load_card(ref, extra)
        for weather in spec.weathers or (base.environment.weather,):
            card = load_card(ref, [*extra, f"environment.weather={weather}"]) if spec.weathers \
                else base
            ident = (card.id, weather)
            if ident in seen:
                raise VisafeSimError(f"two cards have the id {card.id!r} ({seen[ident]} and "
                                     f"{ref}); a batch needs unique card ids")
            seen[ident] = ref
            cards.append(card)
    return cards


def _weatherless(card: Card) -> Card:
    return dataclasses.replace(card, source="", environment=dataclasses.replace(
        card.environment, weather=WEATHERS[0]))


def build_tasks(spec: BatchSpec) -> list[Task]:
    """Every task of the batch, ordered by run index (so partial batches cover all scenarios).

    Shared nominal runs (``spec.share_nominal``, the default): the nominal policy never reads
    the perception (the PD holds the route; estimates are only logged), and the weather preset
    only changes the perception, so a nominal run of one card, run index and seed flies the
    same trajectory in every weather. Such a run (run index >= 1, cards equal but for
    ``environment.weather``) is flown once and its result recorded under every weather's key
    (one transaction). Run 0 is flown in every weather (its logs are kept) and serves as the
    check: :func:`run_batch` warns if those differ across weathers. This halves the paper's
    campaign (24,000 rows from 13,254 flights).
    """
    tasks: list[Task] = []
    cards = load_scenarios(spec)
    for card in cards:
        group, paired = group_of(card.id)
        seed = card.seed if spec.seed is None else spec.seed
        runs = card.runs if spec.runs is None else spec.runs
        for policy in spec.policies:
            info = TaskInfo(group, card.intruder.geometry, card.intruder.horizon, paired,
                            card.perception.mode)
            for run_index in range(runs):
                key = TaskKey(card.id, card.environment.weather, policy, run_index, seed)
                tasks.append(Task(key, info, card, run_index < spec.keep_logs))
    if spec.share_nominal and len(spec.weathers) > 1:
        tasks = _share_nominal(tasks)
    tasks.sort(key=lambda t: (t.key.run_index, t.key.scenario, t.key.weather, t.key.policy))
    return tasks


def _share_nominal(tasks: list[Task]) -> list[Task]:
    groups: dict[tuple[str, int, int], list[Task]] = {}
    out: list[Task] = []
    for t in tasks:
        if t.key.policy == "nominal" and t.key.run_index >= 1 and not t.keep_log:
            groups.setdefault((t.key.scenario, t.key.run_index, t.key.seed), []).append(t)
        else:
            out.append(t)
    for members in groups.values():
        first = members[0]
        if len(members) > 1 and all(_weatherless(m.card) == _weatherless(first.card)
                                    for m in members[1:]):
            out.append(dataclasses.replace(first, also=tuple(m.key for m in members[1:])))
        else:
            out.extend(members)
    return out


def manifest_of(spec: BatchSpec, tasks: Sequence[Task]) -> dict[str, Any]:
    """Make the manifest stored with a batch: its spec and every flown card's fingerprint."""
    return {
        "spec": {**dataclasses.asdict(spec), "cards": list(spec.cards),
                 "weathers": list(spec.weathers), "policies": list(spec.policies),
                 "overrides": list(spec.overrides)},
        "cards": card_fingerprints(tasks, card_fingerprint),
    }


def card_fingerprints(tasks: Sequence[Task], fingerprint: Callable[[Card], str]) -> dict[str, str]:
    """``scenario/weather`` -> fingerprint of its card, one per key (every run shares its card)."""
    out: dict[str, str] = {}
    for t in tasks:
        key = f"{t.key.scenario}/{t.key.weather}"
        if key not in out:
            out[key] = fingerprint(t.card)
    return out


def spec_from_manifest(manifest: dict[str, Any]) -> BatchSpec:
    """Inverse of the ``spec`` part of :func:`manifest_of`."""
    s = dict(manifest["spec"])
    for name in ("cards", "weathers", "policies", "overrides"):
        s[name] = tuple(s[name])
    return BatchSpec(**s)


def check_resume(stored: dict[str, Any], new: dict[str, Any], out_dir: Path,
                 legacy_cards: Mapping[str, str] | None = None) -> None:
    """Check that a resume flies the same batch (only ``runs`` may change); name a change.

    A spec key the stored batch lacks (added by a later version) counts as unchanged while the
    new value is that key's default; a card counts as unchanged when its fingerprint, or for a
    batch begun by an older version its ``legacy_cards`` fingerprint, is the stored one.
    """
    old_spec, new_spec = dict(stored["spec"]), dict(new["spec"])
    old_spec.pop("runs", None)
    new_spec.pop("runs", None)
    defaults = {f.name: f.default for f in dataclasses.fields(BatchSpec)
                if f.default is not dataclasses.MISSING}
    for k in set(new_spec) - set(old_spec):
        if k in defaults and new_spec[k] == defaults[k]:
            old_spec[k] = new_spec[k]
    differ = sorted(k for k in set(old_spec) | set(new_spec) if old_spec.get(k) != new_spec.get(k))
    if differ:
        k = differ[0]
        raise StoreError(f"--resume {out_dir}: the batch there was started with {k} = "
                         f"{old_spec.get(k)!r}, not {new_spec.get(k)!r}; repeat the original "
                         "arguments (or give none but --out) or use another --out")
    legacy = legacy_cards or {}
    changed = sorted(k for k, v in new["cards"].items()
                     if k in stored["cards"] and stored["cards"][k] not in (v, legacy.get(k)))
    if changed:
        raise StoreError(f"--resume {out_dir}: card {changed[0]} has changed since the batch "
                         "began; its finished runs would not match; use another --out")


# ---------------------------------------------------------------------------------------------
# Workers


def resolve_run_function(name: str | Callable[..., Any]) -> Callable[..., Any]:
    """``module:function`` (or a callable) -> the callable."""
    if callable(name):
        return name
    module, _, attr = name.partition(":")
    if not module or not attr:
        raise VisafeSimError(f"--run-function {name!r}: expected MODULE:FUNCTION, e.g. "
                             f"{DEFAULT_RUN_FUNCTION}")
    try:
        fn = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise VisafeSimError(f"--run-function {name!r}: cannot import it: {exc}") from None
    if not callable(fn):
        raise VisafeSimError(f"--run-function {name!r} is not callable")
    return fn


def _log_bytes(log: Any) -> bytes | None:
    if log is None or not hasattr(log, "write_parquet"):
        return None
    with tempfile.TemporaryDirectory(prefix="visafe-log-") as tmp:
        path = Path(tmp) / "log.parquet"
        log.write_parquet(path)
        return path.read_bytes()


def takes_flight_groups(fn: Callable[..., Any]) -> bool:
    """True when a run function takes ``intruder_tape`` and ``keep_log`` (run_encounter does)."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return "intruder_tape" in params and "keep_log" in params


def execute_task(task: Task, run_fn: str | Callable[..., Any],
                 tape: Any = None) -> TaskOutcome:
    """Fly one task (top-level, spawn-safe); any exception becomes an error outcome.

    ``tape``: the group's :class:`~encounters.core.intruder_tape.IntruderTape`, handed to a run
    function that takes it (with ``keep_log``), else None.
    """
    start = time.perf_counter()
    try:
        fn = resolve_run_function(run_fn)
        extra: dict[str, Any] = {}
        if tape is not None:
            extra = {"intruder_tape": tape, "keep_log": task.keep_log}
        run = fn(task.card, policy=task.key.policy, run_index=task.key.run_index,
                 seed=task.key.seed, **extra)
        result = run.result
        if not isinstance(result, EncounterResult):
            raise TypeError(f"run function returned {type(result).__name__}, "
                            "not an EncounterResult")
        log = _log_bytes(getattr(run, "log", None)) if task.keep_log else None
        wall = float(getattr(run, "wall_time_s", time.perf_counter() - start))
        return TaskOutcome(task.key, result, "", log, wall)
    except Exception as exc:  # noqa: BLE001 - recorded as the run's error, retried on resume
        text = f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_exc(limit=-12))
        return TaskOutcome(task.key, None, text, None, time.perf_counter() - start)


def execute_group(group: tuple[Task, ...],
                  run_fn: str | Callable[..., Any]) -> tuple[TaskOutcome, ...]:
    """Fly a group of flights in order with one intruder tape (top-level, spawn-safe).

    Each flight's outcome is its own (an error in one leaves the others to fly); without a
    run function that takes flight groups each flies as by :func:`execute_task` alone.
    """
    tape = None
    try:
        if takes_flight_groups(resolve_run_function(run_fn)):
            from encounters.core.intruder_tape import IntruderTape

            tape = IntruderTape()
    except VisafeSimError:
        pass  # execute_task records the run function's error for every flight
    return tuple(execute_task(task, run_fn, tape) for task in group)


def group_flights(tasks: Sequence[Task], enabled: bool = True) -> list[tuple[Task, ...]]:
    """The tasks as the groups a worker flies together, in the order of their first task.

    One group per (scenario, run index, seed) and card equal but for its weather (so the
    intruder's inputs are the same; the run function still checks them before it replays);
    ``enabled`` False: one task per group.
    """
    if not enabled:
        return [(t,) for t in tasks]
    groups: dict[tuple[str, int, int], list[list[Task]]] = {}
    order: list[list[Task]] = []
    for t in tasks:
        subgroups = groups.setdefault((t.key.scenario, t.key.run_index, t.key.seed), [])
        plain = _weatherless(t.card)
        for members in subgroups:
            if _weatherless(members[0].card) == plain:
                members.append(t)
                break
        else:
            subgroups.append([t])
            order.append(subgroups[-1])
    return [tuple(members) for members in order]


def _worker_init() -> None:
    """Pool initializer: one thread per numeric library, Ctrl-C handled by the driver only."""
    import signal

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ---------------------------------------------------------------------------------------------
# The driver


class _Recorder:
    """Commits outcomes to the store (log file first, then the row) and drives the bar."""

    def __init__(self, store: ResultStore, out_dir: Path, tasks: dict[TaskKey, Task],
                 bar: Any) -> None:
        self.store, self.out_dir, self.tasks, self.bar = store, out_dir, tasks, bar
        self.ok = self.errors = 0
        self.error_samples: list[str] = []
        self.first_s = self.last_s = 0.0
        self.flights = 0

    def log_path(self, key: TaskKey) -> str:
        """The kept log's path relative to the batch directory (card ids are names, not paths)."""
        rel = f"{LOGS_DIR}/{key.scenario}__{key.weather}__{key.policy}__r{key.run_index}" \
              f"__s{key.seed}.parquet"
        if Path(rel).parent != Path(LOGS_DIR) or Path(rel).is_absolute():
            raise VisafeSimError(f"card id {key.scenario!r} would put its log outside "
                                 f"{self.out_dir / LOGS_DIR}")
        return rel

    def __call__(self, outcome: TaskOutcome) -> None:
        task = self.tasks[outcome.key]
        self.last_s = time.perf_counter()
        if not self.first_s:
            self.first_s = self.last_s
        n = len(task.keys)
        if outcome.result is not None:
            rel = None
            if outcome.log_parquet is not None:
                rel = self.log_path(outcome.key)
                path = self.out_dir / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".parquet.tmp")
                tmp.write_bytes(outcome.log_parquet)
                os.replace(tmp, path)
            self.store.record_keys(task.keys, task.info, result=outcome.result, log_path=rel,
                                   wall_time_s=outcome.wall_time_s)
            self.ok += n
        else:
            self.store.record_keys(task.keys, task.info, error=outcome.error,
                                   wall_time_s=outcome.wall_time_s)
            self.errors += n
            if len(self.error_samples) < 5:
                self.error_samples.append(f"{outcome.key.label()}: "
                                          f"{outcome.error.splitlines()[0]}")
        self.flights += 1
        self.bar.update(n)
        if self.errors:
            self.bar.set_postfix(errors=self.errors, refresh=False)


def _make_bar(total: int, initial: int, progress: bool) -> Any:
    """The batch's bar: rate and ETA on a terminal, silent otherwise (core.progress)."""
    from encounters.core.progress import progress_bar

    return progress_bar(total, "batch", "run", enabled=progress, initial=initial)


def _run_serial(groups: list[tuple[Task, ...]], run_fn: str | Callable[..., Any],
                record: _Recorder) -> None:
    for group in groups:
        for outcome in execute_group(group, run_fn):
            record(outcome)


def _terminate_pool(executor: Any) -> None:
    for proc in list((getattr(executor, "_processes", None) or {}).values()):
        try:
            proc.terminate()
        except Exception:  # noqa: BLE001, S110 - best effort on shutdown
            pass
    executor.shutdown(wait=False, cancel_futures=True)


def _run_local(groups: list[tuple[Task, ...]], run_fn: str | Callable[..., Any], workers: int,
               record: _Recorder) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                   initializer=_worker_init)

    pending: deque[tuple[Task, ...]] = deque(groups)
    # in flight when a worker died: rerun one flight at a time
    suspects: deque[tuple[Task, ...]] = deque()
    in_flight: dict[Any, tuple[Task, ...]] = {}
    max_in_flight = 2 * workers
    isolating = False
    executor = new_pool()
    try:
        while pending or suspects or in_flight:
            if suspects:
                if not in_flight:
                    group = suspects.popleft()
                    in_flight[executor.submit(execute_group, group, run_fn)] = group
            else:
                while pending and len(in_flight) < max_in_flight:
                    group = pending.popleft()
                    in_flight[executor.submit(execute_group, group, run_fn)] = group
            done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
            broken = False
            for future in done:
                try:
                    outcomes = future.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                for outcome in outcomes:
                    record(outcome)
                del in_flight[future]
            if broken:
                lost = [task for group in in_flight.values() for task in group]
                in_flight.clear()
                executor.shutdown(wait=False, cancel_futures=True)
                if len(lost) == 1 and isolating:
                    record(TaskOutcome(lost[0].key, None, "WorkerDied: the worker process died "
                                       "while running this run alone (killed, crashed or out "
                                       "of memory)", None, 0.0))
                else:
                    suspects.extendleft((task,) for task in reversed(lost))
                executor = new_pool()
            isolating = bool(suspects) or (isolating and bool(in_flight))
    except BaseException:
        _terminate_pool(executor)
        raise
    executor.shutdown(wait=True)


def import_ray() -> Any:
    """Import Ray or fail with one line."""
    try:
        import ray
    except ImportError:
        raise VisafeSimError("--engine ray needs Ray, which is not installed; install the "
                             "optional extra: pip install 'visafe-sim[ray]'") from None
    return ray


def _run_ray(groups: list[tuple[Task, ...]], run_fn: str | Callable[..., Any], workers: int,
             address: str | None, record: _Recorder) -> None:
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = max(workers, 1)
            kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(
                p for p in sys.path if p)}}
        ray.init(**kwargs)
    try:
        remote = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(execute_group)
        pending: deque[tuple[Task, ...]] = deque(groups)
        in_flight: dict[Any, tuple[Task, ...]] = {}
        max_in_flight = 2 * max(workers, int(ray.cluster_resources().get("CPU", 1)))
        while pending or in_flight:
            while pending and len(in_flight) < max_in_flight:
                group = pending.popleft()
                in_flight[remote.remote(group, run_fn)] = group
            done, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in done:
                group = in_flight.pop(ref)
                try:
                    outcomes = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    if len(group) > 1:  # split: the flight that kills its worker fails alone
                        pending.extendleft((task,) for task in reversed(group))
                    else:
                        record(TaskOutcome(group[0].key, None, f"WorkerDied: {exc}", None, 0.0))
                    continue
                for outcome in outcomes:
                    record(outcome)
    finally:
        if started:
            ray.shutdown()


class BatchTerminated(KeyboardInterrupt):
    """SIGTERM reached the batch driver; handled like Ctrl-C.

    The pool is stopped, every finished run is already in the store, ``--resume`` continues.
    """


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While the batch runs in the main thread, turn SIGTERM into :class:`BatchTerminated`."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise BatchTerminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _dispatch(todo: list[tuple[Task, ...]], engine: str, workers: int, ray_address: str | None,
              run_fn: str | Callable[..., Any], record: _Recorder) -> None:
    if not todo:
        return
    if engine == "ray":
        _run_ray(todo, run_fn, workers, ray_address, record)
    elif workers == 0:
        _run_serial(todo, run_fn, record)
    else:
        _run_local(todo, run_fn, workers, record)


def check_engine(engine: str, workers: int, run_fn: str) -> None:
    """Refuse a bad engine, worker count or run function (VisafeSimError); import Ray for ray.

    Allowed: an engine of :data:`ENGINES`, 0 .. the engine's most workers, a run function that
    resolves.
    """
    if engine not in ENGINES:
        raise VisafeSimError(f"--engine {engine!r}: allowed: {', '.join(ENGINES)}")
    most = max_workers(engine)
    if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= most:
        raise VisafeSimError(f"--workers {workers}: allowed 0 .. {most} with --engine {engine} "
                             "(0 = in this process)")
    if engine == "ray":
        import_ray()
    resolve_run_function(run_fn)

def run_batch(spec: BatchSpec, out_dir: Path, *, workers: int = 2, engine: str = "local",
              ray_address: str | None = None, resume: bool = False,
              run_fn: str | Callable[..., Any] = DEFAULT_RUN_FUNCTION,
              progress: bool = True, echo: Callable[[str], None] | None = None,
              group: bool = True) -> BatchSummary:
    """Run (or resume) a batch into ``out_dir`` (its store is ``out_dir/results.sqlite``).

    Args:
        spec: what to run.
        out_dir: the batch directory.
        workers: worker processes (local) or CPUs (local Ray); 0 = in the driver process.
        engine: "local" or "ray".
        ray_address: an existing Ray cluster (engine "ray").
        resume: continue the batch in ``out_dir``; without it ``out_dir`` must hold no batch.
        run_fn: the per-run function or its ``module:function`` name.
        progress: show a tqdm bar with rate and ETA on stderr (only if it is a terminal).
        echo: where one-line notes go (default: stderr).
        group: fly flight groups (see the module docstring; only with a run function that
            takes them); the results are the same either way.
    """
    say = echo or (lambda text: print(text, file=sys.stderr))
    check_engine(engine, workers, run_fn)
    if out_dir.exists() and not out_dir.is_dir():
        raise VisafeSimError(f"--out {out_dir}: exists and is not a directory")
    if ResultStore.exists_in(out_dir) and not resume:
        raise StoreError(f"--out {out_dir} already holds a batch; pass --resume to continue it "
                         "or choose another --out")
    tasks = build_tasks(spec)
    if not tasks:
        raise VisafeSimError("the batch has no runs")
    manifest = manifest_of(spec, tasks)
    legacy = card_fingerprints(tasks, legacy_card_fingerprint)
    if resume and ResultStore.exists_in(out_dir):
        stored = _stored_manifest(out_dir)
        if stored is not None:  # refuse another batch before taking its lock
            check_resume(stored, manifest, out_dir, legacy)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VisafeSimError(f"--out {out_dir}: cannot create it: {exc}") from None
    start = time.perf_counter()
    with BatchLock(out_dir), ResultStore.in_dir(out_dir) as store:
        stored = store.manifest()
        if stored is not None:
            check_resume(stored, manifest, out_dir, legacy)
            manifest["cards"] = {**stored["cards"], **manifest["cards"]}
        store.set_manifest(manifest)
        done = store.finished_keys()
        todo = [t for t in tasks if not all(k in done for k in t.keys)]
        groups = group_flights(todo, group and takes_flight_groups(resolve_run_function(run_fn)))
        total = sum(len(t.keys) for t in tasks)
        already = total - sum(len(t.keys) for t in todo)
        scenarios = sorted({f"{t.key.scenario}" for t in tasks})
        weathers = sorted({t.key.weather for t in tasks})
        shared = "" if len(tasks) == total else f" ({len(tasks)} flights: nominal runs shared " \
                                                 "across weathers)"
        say(f"batch: {len(scenarios)} card(s) ({', '.join(scenarios)}) x {len(weathers)} "
            f"weather(s) x {len(spec.policies)} polic{'y' if len(spec.policies) == 1 else 'ies'}"
            f" = {total} runs{shared}; {already} already done, {total - already} to run "
            f"({len(todo)} flights{_groups_note(groups)}) on {engine} with {workers} worker(s)")
        bar = _make_bar(total, already, progress)
        record = _Recorder(store, out_dir, {t.key: t for t in tasks}, bar)
        try:
            with _sigterm_as_interrupt():
                _dispatch(groups, engine, workers, ray_address, run_fn, record)
        finally:
            bar.close()
        for line in check_shared_nominal(store, tasks):
            say(line)
    return BatchSummary(out_dir, total, already, record.ok + record.errors,
                        record.ok, record.errors, time.perf_counter() - start,
                        tuple(record.error_samples), record.last_s - record.first_s,
                        record.flights)


def _groups_note(groups: Sequence[tuple[Task, ...]]) -> str:
    """', in G groups (each intruder flown once)' when flights are grouped, else ''."""
    if all(len(g) == 1 for g in groups):
        return ""
    return f" in {len(groups)} groups, each intruder flown once"


def _stored_manifest(out_dir: Path) -> dict[str, Any] | None:
    """The manifest of the batch stored in ``out_dir``, read without writing anything.

    None when there is none or it cannot be read (the store's own opening then says why).
    Opened ``immutable`` (no lock, no ``-wal``/``-shm`` sidecar files); the driver checks the
    manifest again under the batch lock.
    """
    import sqlite3
    import urllib.parse

    path = (out_dir / STORE_FILE).resolve()
    try:
        db = sqlite3.connect(f"file:{urllib.parse.quote(str(path))}?mode=ro&immutable=1", uri=True)
        try:
            row = db.execute("SELECT value FROM meta WHERE key = 'manifest'").fetchone()
        finally:
            db.close()
        return None if row is None else json.loads(row[0])
    except (sqlite3.Error, ValueError, OSError):
        return None


def max_workers(engine: str) -> int:
    """Most ``--workers`` an engine takes.

    The local pool starts one process per worker: at most four per CPU of this machine (at
    least 4). Ray's workers only bound the tasks in flight: at most 4096.
    """
    return 4096 if engine == "ray" else max(4, 4 * (os.cpu_count() or 1))


def check_shared_nominal(store: ResultStore, tasks: Sequence[Task]) -> list[str]:
    """Warn when the nominal run 0 (flown in every weather) differs across weathers.

    Shared nominal runs assume the weather does not change a nominal trajectory; run 0 of each
    scenario is the evidence. Returns WARNING lines (empty when they agree).
    """
    if not any(t.also for t in tasks):
        return []
    results: dict[tuple[str, int], set[str]] = {}
    for rec in store.ok_records():
        if rec.key.policy == "nominal" and rec.key.run_index == 0 and rec.result is not None:
            results.setdefault((rec.key.scenario, rec.key.seed), set()).add(rec.result.to_json())
    return [f"WARNING: nominal run 0 of {scenario} differs across weathers, so sharing nominal "
            "runs across weathers is not valid for it; rerun in a new --out with "
            "--no-share-nominal"
            for (scenario, _), texts in sorted(results.items()) if len(texts) > 1]


# ---------------------------------------------------------------------------------------------
# CLI


