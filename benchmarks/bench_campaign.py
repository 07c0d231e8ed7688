"""Campaign throughput: a slice of the paper's campaign flown as the batch engine flies it.

The paper's simulated campaign is 3 geometries x 2 horizons x 10 weathers x 200 runs x
{nominal, ViSafe} = 24,000 runs (``visafe-sim batch E1 E2 E3 --weathers all --runs 200``).
The engine flies each nominal run once for all ten weathers (see
encounters.campaign.batch.build_tasks): 13,254 flights, in 1,200 groups of one card, run index
and seed (a nominal flight and ten ViSafe ones; run 0 adds the nine further nominal flights of
its kept logs). Flight groups (encounters.campaign.batch.group_flights) fly each group's
intruder once and replay it to the others, and skip perception on nominal flights whose log
is not kept.

The slice: one card per geometry (E1-above head-on, E2-below overtake, E3-above crossing), all
ten weathers, runs 1..N, both policies, surrogate perception, no logs kept: N groups of 11
flights per card (a nominal flight shared by the ten weathers, ten ViSafe ones), the make-up of
1,194 of the campaign's 1,200 groups. Each variant flies the slice's tasks
(``build_tasks``) serially through the batch engine's own worker functions
(``execute_group`` over ``group_flights``, or ``execute_task`` per flight) in a fresh Python
process; its CPU time (``time.process_time`` of that process) is the figure least disturbed
by other jobs (the driver's store writes, about a millisecond per row, are not in it).
Variants, alternated, medians of the repeats:

- ``grouped``: this tree, flight groups on (the default);
- ``per flight``: this tree, ``group=False`` (every flight its own task, as before groups);
- ``baseline``: the tree named by the environment variable ``BENCH_BASELINE_TREE`` (another
  checkout, e.g. ``git worktree add /tmp/base COMMIT``), run with ``PYTHONPATH`` set to it;
  left out when the variable is unset.

Every variant's stored results (each row's ``to_json``) are hashed: the row "results identical"
says whether all variants gave the same rows. The campaign projection on 2 idle cores is the
slice's CPU per group x 1,200 groups / 2 (run 0's groups, which fly their nominal run in every
weather to keep its logs, 54 flights more, under 0.5 % of the flights, are counted as the
others). Then the wall time of one ``run_batch`` of runs 0..N with 2 local workers, grouped
(start-up included), beside the machine's own 2-process ceiling measured in the same run: on a
shared machine these say more about the load than about the engine. The goal: under 30 minutes
for the 24,000 runs on the 2-core CI machine.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

GOAL_MIN = 30.0
CARDS = ("E1-above", "E2-below", "E3-above")
CAMPAIGN_GROUPS = 1200
"""(card, run index) groups of the paper's campaign: 6 cards x 200 runs."""
ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import hashlib, json, sys, time
from encounters.campaign import batch
from encounters.campaign.batch import DEFAULT_RUN_FUNCTION, BatchSpec, build_tasks
from encounters.core.cards import WEATHERS
runs, grouped = int(sys.argv[1]), sys.argv[2] == "grouped"
spec = BatchSpec(cards=tuple(sys.argv[3:]), runs=runs + 1, weathers=WEATHERS,
                 perception="surrogate", keep_logs=0)
tasks = [t for t in build_tasks(spec) if t.key.run_index >= 1]
c0 = time.process_time()
if grouped:
    outcomes = [o for g in batch.group_flights(tasks)
                for o in batch.execute_group(g, DEFAULT_RUN_FUNCTION)]
else:
    outcomes = [batch.execute_task(t, DEFAULT_RUN_FUNCTION) for t in tasks]
cpu = time.process_time() - c0
ok = [o for o in outcomes if o.result is not None]
rows = sum(len(t.keys) for t in tasks)
digest = hashlib.sha256("".join(o.result.to_json() for o in ok).encode()).hexdigest()
print(json.dumps({"cpu_s": cpu, "rows": rows, "flights": len(outcomes),
                  "errors": len(outcomes) - len(ok), "digest": digest}))
"""

WALL_CHILD = """
import json, sys, tempfile, time
from pathlib import Path
from encounters.campaign.batch import BatchSpec, run_batch
from encounters.core.cards import WEATHERS
spec = BatchSpec(cards=tuple(sys.argv[2:]), runs=int(sys.argv[1]) + 1, weathers=WEATHERS,
                 perception="surrogate", keep_logs=0)
with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
    w0 = time.perf_counter()
    s = run_batch(spec, Path(tmp) / "b", workers=2, progress=False, echo=lambda _text: None)
print(json.dumps({"wall_s": time.perf_counter() - w0, "flights": s.flights,
                  "errors": s.errors}))
"""


def _child(tree: Path, code: str, *args: str) -> dict:
    """Run ``code`` in a fresh process importing ``tree``; its last line as JSON."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code, *args, *CARDS], cwd=tree, env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _spin(n: int) -> float:
    """A pure-Python CPU-bound loop; returns its wall time, s."""
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_scaling(n: int = 10_000_000) -> float:
    """Throughput of 2 independent CPU-bound processes over 1: the ceiling of any 2-worker engine."""
    from concurrent.futures import ProcessPoolExecutor

    ones, boths = [], []
    with ProcessPoolExecutor(2) as pool:
        pool.submit(_spin, 1000).result()  # start both workers
        for _ in range(3):  # alternated, medians: the host's speed drifts
            ones.append(pool.submit(_spin, n).result())
            boths.append(max(f.result() for f in [pool.submit(_spin, n), pool.submit(_spin, n)]))
    return 2.0 * statistics.median(ones) / statistics.median(boths)


def run(quick: bool) -> list[dict]:
    runs = 1 if quick else 2
    repeats = 1 if quick else 2
    groups = runs * len(CARDS)
    load = os.getloadavg()[0]
    variants: dict[str, tuple[Path, str]] = {"grouped": (ROOT, "grouped"),
                                              "per flight": (ROOT, "per-flight")}
    base = os.environ.get("BENCH_BASELINE_TREE")
    if base:
        variants["baseline"] = (Path(base).resolve(), "per-flight")
    figures: dict[str, list[dict]] = {name: [] for name in variants}
    for _ in range(repeats):
        for name, (tree, how) in variants.items():
            figures[name].append(_child(tree, CHILD, str(runs), how))
    rows: list[dict] = []
    cpu = {name: statistics.median(f["cpu_s"] for f in figs) for name, figs in figures.items()}
    first = {name: figs[0] for name, figs in figures.items()}
    slice_note = (f"{', '.join(CARDS)} x 10 weathers x runs 1..{runs}, surrogate: "
                  f"{first['grouped']['rows']} rows, {first['grouped']['flights']} flights in "
                  f"{groups} groups; serial, median of {repeats}; load avg {load:.1f}")
    for name in variants:
        f = first[name]
        errors = f" ({f['errors']} errors)" if f["errors"] else ""
        label = f"baseline tree {variants[name][0]}" if name == "baseline" else "this tree"
        rows.append({"benchmark": f"campaign slice CPU, {name}", "value": cpu[name], "unit": "s",
                     "note": f"{label}; {slice_note}{errors}"})
    for name in variants:
        minutes = cpu[name] / groups * CAMPAIGN_GROUPS / 2 / 60.0
        rows.append({"benchmark": f"24,000-run campaign on 2 idle cores (from CPU), {name}",
                     "value": minutes, "unit": "min",
                     "note": f"slice CPU / {groups} groups x {CAMPAIGN_GROUPS} / 2; goal < "
                             f"{GOAL_MIN:g} min: {'met' if minutes < GOAL_MIN else 'NOT met'}"})
    for name in [n for n in variants if n != "grouped"]:
        rows.append({"benchmark": f"campaign speed-up, grouped vs {name}",
                     "value": cpu[name] / cpu["grouped"], "unit": "x",
                     "note": "CPU of the same slice, measured in this run"})
    digests = {f["digest"] for figs in figures.values() for f in figs}
    rows.append({"benchmark": "campaign slice: results identical across variants",
                 "value": "yes" if len(digests) == 1 else "NO", "unit": "",
                 "note": f"sha256 of every row's result JSON, {sum(map(len, figures.values()))} "
                         f"slices flown ({', '.join(variants)})"})
    ceiling = machine_scaling()
    rows.append({"benchmark": "machine: 2 independent CPU-bound processes vs 1", "value": ceiling,
                 "unit": "x", "note": "pure-Python loop; the ceiling of any 2-worker speed-up "
                                      "on this machine"})
    two = _child(ROOT, WALL_CHILD, str(runs))
    errors = f", {two['errors']} errors" if two["errors"] else ""
    rows.append({"benchmark": "campaign batch wall, 2 local workers, grouped (runs 0..N)",
                 "value": two["wall_s"], "unit": "s",
                 "note": f"{two['flights']} flights incl. the workers' start-up{errors}; load "
                         f"avg {os.getloadavg()[0]:.1f} (machine ceiling above)"})
    return rows
