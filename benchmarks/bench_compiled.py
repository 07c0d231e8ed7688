"""The compiled build (mypyc) against pure Python: CPU per flight and a campaign slice.

Two pieces of work, each flown in a fresh Python process per variant, the variants alternated
(the host's speed drifts), medians of the repeats, CPU time of that process
(``time.process_time``) around the work only (imports and start-up left out):

- flights: bench_floor's cards (E1-above, E2-below, E3-above), surrogate perception, runs
  0..N-1, both policies (``run_encounter``, set-up included): CPU per flight, mean over the
  cards of the median per card, as bench_floor;
- campaign slice: bench_campaign's slice (the three cards x 10 weathers x runs 1..M, both
  policies, surrogate, no logs: the campaign's 11-flight groups), flown serially through the
  batch engine's own worker functions (``execute_group`` over ``group_flights``).

Variants: ``compiled`` (the build ``./setup.sh`` made, which the child checks it really runs)
and ``pure`` (``VISAFE_PURE_PYTHON=1``). Every flight's and row's result JSON is hashed: the row
"results identical" says whether both variants gave the same bytes. Without a valid build the
benchmark reports that, and no ratio.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import visafe_sim_compiled as vc

CARDS = ("E1-above", "E2-below", "E3-above")
"""bench_floor's and bench_campaign's cards, one per geometry."""
ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import hashlib, json, statistics, sys, time
import visafe_sim_compiled as vc
import encounters.core.loop as loop
from encounters.core.cards import WEATHERS, load_card
from encounters.campaign import batch
from encounters.campaign.batch import DEFAULT_RUN_FUNCTION, BatchSpec, build_tasks
work, n, cards = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
out = {"compiled": vc.status().compiled and vc.is_compiled(loop), "reason": vc.status().reason}
digest = hashlib.sha256()
if work == "flights":
    per_card = {}
    for cid in cards:
        card = load_card(cid, ["perception.mode=surrogate"])
        cpu = {"nominal": [], "visafe": []}
        for i in range(n):
            for policy in ("nominal", "visafe"):
                c0 = time.process_time()
                r = loop.run_encounter(card, policy=policy, run_index=i)
                cpu[policy].append(time.process_time() - c0)
                digest.update(r.result.to_json().encode())
        per_card[cid] = {p: statistics.median(v) for p, v in cpu.items()}
    out["per_card"] = per_card
else:
    spec = BatchSpec(cards=tuple(cards), runs=n + 1, weathers=WEATHERS, perception="surrogate",
                     keep_logs=0)
    tasks = [t for t in build_tasks(spec) if t.key.run_index >= 1]
    c0 = time.process_time()
    outcomes = [o for g in batch.group_flights(tasks)
                for o in batch.execute_group(g, DEFAULT_RUN_FUNCTION)]
    out["cpu_s"] = time.process_time() - c0
    ok = [o for o in outcomes if o.result is not None]
    for o in ok:
        digest.update(o.result.to_json().encode())
    out.update(rows=sum(len(t.keys) for t in tasks), errors=len(outcomes) - len(ok),
               flights=len(outcomes))
out["digest"] = digest.hexdigest()
print(json.dumps(out))
"""


def _child(work: str, n: int, pure: bool) -> dict:
    """One piece of work in a fresh process, compiled or forced pure; its figures (see CHILD)."""
    env = {k: v for k, v in os.environ.items() if k != vc.PURE_ENV}
    env.update(PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    if pure:
        env[vc.PURE_ENV] = "1"
    out = subprocess.run([sys.executable, "-c", CHILD, work, str(n), *CARDS], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(quick: bool) -> list[dict]:
    build, _files = vc.check_build(environ={})
    if not build.compiled:
        return [{"benchmark": "compiled build", "value": "absent", "unit": "",
                 "note": f"{build.reason}: nothing to compare"}]
    flights_n, slice_runs, repeats = (2, 1, 1) if quick else (3, 2, 3)
    load = os.getloadavg()[0]
    figs: dict[tuple[str, str], list[dict]] = {}
    for _ in range(repeats):
        for work, n in (("flights", flights_n), ("slice", slice_runs)):
            for variant in ("compiled", "pure"):
                f = _child(work, n, variant == "pure")
                if f["compiled"] is not (variant == "compiled"):
                    raise RuntimeError(f"the {variant} child ran another build: {f['reason']}")
                figs.setdefault((work, variant), []).append(f)
    rows: list[dict] = []
    flight = {}
    for variant in ("compiled", "pure"):
        for policy in ("nominal", "visafe"):
            per_repeat = [statistics.fmean(c[policy] for c in f["per_card"].values())
                          for f in figs["flights", variant]]
            flight[variant, policy] = statistics.median(per_repeat)
    for policy in ("nominal", "visafe"):
        for variant in ("compiled", "pure"):
            rows.append({"benchmark": f"flight CPU, {policy}, {variant}",
                         "value": flight[variant, policy], "unit": "s",
                         "note": f"mean of {', '.join(CARDS)} (median of {flights_n} runs each), "
                                 f"surrogate; median of {repeats} processes; load avg {load:.1f}"})
        rows.append({"benchmark": f"flight speed-up, {policy}: pure / compiled",
                     "value": flight["pure", policy] / flight["compiled", policy], "unit": "x",
                     "note": "CPU per flight, measured in this run"})
    cpu = {v: statistics.median(f["cpu_s"] for f in figs["slice", v]) for v in ("compiled", "pure")}
    first = figs["slice", "compiled"][0]
    for variant in ("compiled", "pure"):
        rows.append({"benchmark": f"campaign slice CPU, {variant}", "value": cpu[variant],
                     "unit": "s",
                     "note": f"{', '.join(CARDS)} x 10 weathers x runs 1..{slice_runs}, "
                             f"surrogate, grouped, serial: {first['rows']} rows, "
                             f"{first['flights']} flights; median of {repeats}"})
    rows.append({"benchmark": "campaign slice speed-up: pure / compiled",
                 "value": cpu["pure"] / cpu["compiled"], "unit": "x",
                 "note": f"CPU of the same slice, measured in this run; load avg "
                         f"{os.getloadavg()[0]:.1f} at the end"})
    for work in ("flights", "slice"):
        digests = {f["digest"] for v in ("compiled", "pure") for f in figs[work, v]}
        rows.append({"benchmark": f"{work}: results identical, compiled vs pure",
                     "value": "yes" if len(digests) == 1 else "NO", "unit": "",
                     "note": f"sha256 of every result's JSON, {2 * repeats} processes"})
    rows.append({"benchmark": "compiled build", "value": len(vc.MODULES), "unit": "modules",
                 "note": build.reason})
    return rows
