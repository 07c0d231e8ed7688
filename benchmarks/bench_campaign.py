"""Campaign throughput: the batch engine on a subset, extrapolated to the paper's campaign.

The paper's simulated campaign is 3 geometries x 2 horizons x 10 weathers x 200 runs x
{nominal, ViSafe} = 24,000 runs (``visafe-sim batch E1 E2 E3 --weathers all --runs 200``).
The engine flies each nominal run once for all ten weathers (the nominal plan never reads the
perception; see encounters.campaign.batch.build_tasks), so the campaign is 13,254 flights: 12,000 ViSafe
and 1,254 nominal. The subset is one card per geometry (E1-above head-on, E2-below overtake,
E3-above crossing) in one weather, flown with both policies on the same seeds; perception is
surrogate when the loop offers it, else truth (the note says which).

Figures:
- CPU seconds per flight, serial in this process (``time.process_time``), per policy; the
  campaign on 2 idle cores = (1,254 x nominal + 12,000 x ViSafe) CPU / 2. This is the figure
  least disturbed by other jobs on the machine.
- Steady wall-clock rate of ``run_batch`` with 1 and 2 local workers (first to last finished
  flight; the workers' start-up, a few seconds once per batch, is excluded), the campaign time
  it implies (13,254 flights / rate), and the 2-vs-1 speed-up. These depend on the load of
  the machine, given in the notes.
The goal: under 30 minutes for the 24,000 runs on the 2-core CI machine.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

from encounters.campaign.batch import BatchSpec, build_tasks, run_batch
from encounters.core.cards import WEATHERS

GOAL_MIN = 30.0
CARDS = ("E1-above", "E2-below", "E3-above")


def _perception() -> str:
    """Surrogate if the loop runs it, else truth."""
    from encounters.core.cards import load_card
    from encounters.core.loop import run_encounter

    card = load_card("E1-above", ["perception.mode=surrogate", "intruder.time_to_cpa_s=5",
                                  "thresholds.run_after_cpa_s=0"])
    try:
        run_encounter(card, policy="visafe")
    except Exception:  # noqa: BLE001 - not available in this build
        return "truth"
    return "surrogate"


def _campaign_flights() -> tuple[int, int, int]:
    """(rows, nominal flights, ViSafe flights) of the paper's campaign."""
    tasks = build_tasks(BatchSpec(cards=("E1", "E2", "E3"), runs=200, weathers=WEATHERS))
    rows = sum(len(t.keys) for t in tasks)
    nominal = sum(t.key.policy == "nominal" for t in tasks)
    return rows, nominal, len(tasks) - nominal


def _quiet(_text: str) -> None:
    pass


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
    runs = 2 if quick else 5
    perception = _perception()
    rows_total, n_nominal, n_visafe = _campaign_flights()
    flights = n_nominal + n_visafe
    load = os.getloadavg()[0]
    rows: list[dict] = []
    cpu: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        for policy in ("nominal", "visafe"):
            spec = BatchSpec(cards=CARDS, runs=runs, perception=perception, keep_logs=0,
                             policies=(policy,))
            cpu0, wall0 = time.process_time(), time.perf_counter()
            s = run_batch(spec, Path(tmp) / policy, workers=0, progress=False, echo=_quiet)
            used, wall = time.process_time() - cpu0, time.perf_counter() - wall0
            cpu[policy] = used / max(s.ran, 1)
            rows.append({"benchmark": f"campaign flight CPU time, {policy} (serial)",
                         "value": cpu[policy], "unit": "s",
                         "note": f"{s.ran} flights of {', '.join(CARDS)}, {perception}; "
                                 f"wall {wall:.1f} s; load avg {load:.1f}"})
    ideal = (n_nominal * cpu["nominal"] + n_visafe * cpu["visafe"]) / 2 / 60.0
    rows.append({"benchmark": "24,000-run campaign on 2 idle cores (from CPU time)",
                 "value": ideal, "unit": "min",
                 "note": f"{rows_total} runs = {flights} flights ({n_nominal} nominal shared "
                         f"across weathers + {n_visafe} ViSafe); goal < {GOAL_MIN:g} min: "
                         f"{'met' if ideal < GOAL_MIN else 'NOT met'}"})
    spec = BatchSpec(cards=CARDS, runs=runs, perception=perception, keep_logs=0)
    engines = ["local"]
    try:
        import ray  # noqa: F401
        engines.append("ray")
    except ImportError:
        rows.append({"benchmark": "campaign batch, ray engine", "value": "n/a", "unit": "",
                     "note": "ray not installed (pip install 'visafe-sim[ray]')"})
    ceiling = machine_scaling()
    rows.append({"benchmark": "machine: 2 independent CPU-bound processes vs 1", "value": ceiling,
                 "unit": "x", "note": "pure-Python loop; the ceiling of any 2-worker speed-up "
                                      "on this machine"})
    for engine in engines:
        rates: dict[int, float] = {}
        for workers in (1, 2):
            with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
                start = time.perf_counter()
                s = run_batch(spec, Path(tmp) / "b", workers=workers, engine=engine,
                              progress=False, echo=_quiet)
                wall = time.perf_counter() - start
            label = f"{workers} {engine} worker(s)"
            if s.errors:
                rows.append({"benchmark": f"campaign batch, {label}", "value": "n/a",
                             "unit": "", "note": f"{s.errors} runs failed: {s.error_samples[:1]}"})
                continue
            rates[workers] = s.steady_runs_per_s
            startup = wall - s.first_to_last_s - 1.0 / max(s.steady_runs_per_s, 1e-9)
            rows.append({
                "benchmark": f"campaign batch, {label}",
                "value": s.steady_runs_per_s, "unit": "flights/s",
                "note": f"{s.ran} flights ({', '.join(CARDS)} x nominal+visafe, {perception}); "
                        f"wall {wall:.1f} s incl. ~{max(startup, 0.0):.1f} s start-up; "
                        f"load avg {os.getloadavg()[0]:.1f}",
            })
            minutes = flights / s.steady_runs_per_s / 60.0
            rows.append({
                "benchmark": f"24,000-run campaign at that rate, {label}",
                "value": minutes, "unit": "min",
                "note": f"{flights} flights / rate; goal < {GOAL_MIN:g} min: "
                        f"{'met' if minutes < GOAL_MIN else 'NOT met'}",
            })
        if 1 in rates and 2 in rates:
            goal = "; goal >= 1.8x" if engine == "ray" else ""
            rows.append({"benchmark": f"campaign batch speed-up, 2 vs 1 {engine} workers",
                         "value": rates[2] / rates[1], "unit": "x",
                         "note": f"2 cores (load avg at start {load:.1f}){goal}"})
    return rows
