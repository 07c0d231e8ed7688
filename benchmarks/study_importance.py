"""Importance sampling against plain Monte Carlo on the same model: agreement and runs saved.

``python3 -m benchmarks.study_importance IS_DIR [IS_DIR ...] MC_DIR``

Reads ``visafe-sim sample ... --run`` directories (their ``estimates.json``): one or more drawn
from the model's proposal (weighted), the last from the model itself (plain Monte Carlo).
Prints a Markdown table per weighted directory, per policy and event: both estimates with
their 95 % intervals and runs, the difference in units of its standard error (|z| < 2: they
agree), and the runs plain Monte Carlo would need for the weighted estimate's standard error,
p (1 - p) / SE_IS^2 with p the Monte Carlo estimate, divided by the weighted runs used (the
factor of runs saved). Several weighted directories of the same proposal (other seeds) are
also pooled as one weighted sample: the mean of w I over all their runs and its standard
error, recovered exactly from each directory's mean, standard error and runs. With
``--bootstrap B`` the runs saved of the weighted sample (pooled, if several) get a 95 %
percentile interval from B resamplings of its runs (w I read from ``samples.csv`` and the
run store; p held at the Monte Carlo estimate, whose own uncertainty is not in it). Nothing
is flown here.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from encounters.campaign.importance import EVENTS, Z95


def pooled(rates: list[dict]) -> dict:
    """One weighted rate from several independent ones of the same proposal (their
    ``estimate``, ``std_error`` = sd(w I) / sqrt(runs), ``runs``): mean of w I over all runs and
    its standard error (sample sd with ddof 1, as each directory's)."""
    n = sum(r["runs"] for r in rates)
    mean = sum(r["estimate"] * r["runs"] for r in rates) / n
    squares = sum((r["runs"] - 1) * r["runs"] * r["std_error"] ** 2 + r["runs"] * r["estimate"] ** 2
                  for r in rates)  # sum of (w I)^2 over each directory's runs
    var = max(0.0, (squares - n * mean * mean) / (n - 1))
    se = math.sqrt(var / n)
    return {"estimate": mean, "std_error": se, "runs": n, "low": max(0.0, mean - Z95 * se),
            "high": mean + Z95 * se}


def weighted_terms(is_dir: Path) -> dict[str, dict[str, np.ndarray]]:
    """policy -> event -> w I of each run flown ok (shape (runs,)), from the directory's
    ``samples.csv`` and run store (as its ``estimates.json`` was computed)."""
    from encounters.campaign import importance as imp
    from encounters.campaign.store import ResultStore

    weight = {s.card_id: s.weight for s in imp.read_samples(is_dir)}
    runs: dict[str, list[tuple[float, object]]] = {}
    with ResultStore.in_dir(is_dir / imp.RUNS_DIR) as store:
        for rec in store.records():
            if rec.key.scenario in weight and rec.status == "ok" and rec.result is not None:
                runs.setdefault(rec.key.policy, []).append((weight[rec.key.scenario], rec.result))
    return {policy: {e: np.array([w * bool(getattr(r, e)) for w, r in rows]) for e in EVENTS}
            for policy, rows in runs.items()}


def bootstrap_runs_saved(terms: np.ndarray, p_mc: float, resamples: int,
                         seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of p (1 - p) / var(w I) (the runs saved) over resamplings of
    the runs (``terms``: w I per run, shape (runs,)), p held at the Monte Carlo estimate."""
    rng = np.random.default_rng(seed)
    var = np.array([terms[rng.integers(0, terms.size, terms.size)].var(ddof=1) for _ in range(resamples)])
    saved = p_mc * (1.0 - p_mc) / var[var > 0]
    low, high = np.percentile(saved, [2.5, 97.5])
    return float(low), float(high)


def table(est_mc: dict, rates_is: dict) -> None:
    """Print one comparison table (``rates_is``: policy -> event -> weighted rate)."""
    print("| policy | event | IS estimate [95 % CI] (runs) | MC estimate [95 % CI] (runs) | z | "
          "MC runs for the IS standard error | runs saved |")
    print("|---|---|---|---|---|---|---|")
    for policy in ("nominal", "visafe"):
        for event in EVENTS:
            a = rates_is.get(policy, {}).get(event)
            b = est_mc["rates"].get(policy, {}).get(event)
            if not a or not b:
                continue
            ci = lambda r: "no interval" if r["low"] is None else f"[{r['low']:.4f}, {r['high']:.4f}]"  # noqa: E731
            se_mc = math.sqrt(b["estimate"] * (1 - b["estimate"]) / b["runs"])
            se = math.hypot(a["std_error"], se_mc)
            z = (a["estimate"] - b["estimate"]) / se if se > 0 else math.nan
            n_eq = b["estimate"] * (1 - b["estimate"]) / a["std_error"] ** 2 if a["std_error"] else math.nan
            print(f"| {policy} | {event} | {a['estimate']:.4f} {ci(a)} ({a['runs']}) | "
                  f"{b['estimate']:.4f} {ci(b)} ({b['runs']}) | {z:+.2f} | {n_eq:.0f} | "
                  f"{n_eq / a['runs']:.1f}x |")


def main() -> None:
    """Print the tables."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("is_dirs", type=Path, nargs="+", metavar="IS_DIR")
    p.add_argument("mc_dir", type=Path)
    p.add_argument("--bootstrap", type=int, default=0, metavar="B",
                   help="resamplings for an interval of the runs saved (default 0: none)")
    args = p.parse_args()
    est_mc = json.loads((args.mc_dir / "estimates.json").read_text())["estimates"]
    all_is = []
    for i, is_dir in enumerate(args.is_dirs):
        est_is = json.loads((is_dir / "estimates.json").read_text())["estimates"]
        all_is.append(est_is)
        if len(args.is_dirs) > 1:
            print(("\n" if i else "") + f"## {is_dir}\n")
        print(f"IS: {est_is['samples']} draws (ESS of the weights {est_is['ess']:.1f}, "
              f"{est_is['errors']} error runs); MC: {est_mc['samples']} draws "
              f"({est_mc['errors']} error runs)\n")
        table(est_mc, est_is["rates"])
        for name, est in (("IS", est_is), ("MC", est_mc)):
            r = est.get("risk_ratio")
            if r and r.get("estimate") is not None:
                print(f"\n{name} risk ratio visafe / nominal: {r['estimate']:.3f} "
                      f"[{r['low']:.3f}, {r['high']:.3f}] over {r['pairs']} pairs")
    if len(all_is) > 1:
        rates = {policy: {event: pooled([e["rates"][policy][event] for e in all_is])
                          for event in EVENTS}
                 for policy in ("nominal", "visafe") if all(policy in e["rates"] for e in all_is)}
        print(f"\n## pooled: {len(all_is)} weighted sets, {sum(e['samples'] for e in all_is)} draws "
              f"(sum of their ESS {sum(e['ess'] for e in all_is):.1f}, "
              f"{sum(e['errors'] for e in all_is)} error runs)\n")
        table(est_mc, rates)
    if args.bootstrap > 0:
        sets = [weighted_terms(d) for d in args.is_dirs]
        which = "the pooled sample's" if len(sets) > 1 else "the weighted sample's"
        print(f"\nRuns saved, 95 % bootstrap interval of {which} runs ({args.bootstrap} resamplings, "
              "p held at the Monte Carlo estimate):\n")
        for policy in ("nominal", "visafe"):
            for event in EVENTS:
                b = est_mc["rates"].get(policy, {}).get(event)
                if not b or not all(policy in s for s in sets):
                    continue
                terms = np.concatenate([s[policy][event] for s in sets])
                low, high = bootstrap_runs_saved(terms, b["estimate"], args.bootstrap)
                print(f"- {policy} {event}: [{low:.1f}x, {high:.1f}x] over {terms.size} runs")


if __name__ == "__main__":
    main()
