"""Falsification against Monte Carlo: runs to the first failure and failures per 1,000 runs.

``python3 -m benchmarks.study_falsify DIR [DIR ...]``

Reads ``visafe-sim falsify`` directories (``summary.json``, ``runs.csv``) and prints one
Markdown table: per directory the method, seed, runs, failures, runs to the first failure,
failures per 1,000 runs and the failure probability under the *target* estimated from that
search's own runs (each failure weighted by target / the density it was drawn from,
:func:`encounters.campaign.falsify.target_failure_rate`: for Monte Carlo the plain fraction).
Then per method: the median runs to the first failure (a search without any failure counts as
its budget, marked), the pooled failures per 1,000 runs with its Clopper-Pearson interval, and
the ratio CE / MC of the pooled rates with two 95 % intervals:

- exact conditional: given the k = k_ce + k_mc failures, k_ce is binomial with
  p = r n_ce / (r n_ce + n_mc) for the ratio r; the Clopper-Pearson interval of p gives r's
  (this treats every run as independent, which the adaptive search's runs are not quite);
- seed bootstrap: the searches resampled with replacement within each method (10,000 times,
  fixed seed), the 2.5 and 97.5 percentiles of the pooled ratio (searches as the units;
  unbounded when a resample of the Monte Carlo searches has no failure).

Nothing is flown here.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path


def _read(d: Path) -> dict:
    from encounters.campaign import falsify as fz

    r = json.loads((d / "summary.json").read_text()) | {"dir": d.name}
    spec = r["spec"]
    model = fz.load_search_space(spec["target"], spec["overrides"])
    runs = fz.search_runs_from_csv(model, (d / "runs.csv").read_text(encoding="utf-8"))
    r["target_rate"] = fz.target_failure_rate(model, spec["method"], r["densities"], runs)
    return r


def ratio_exact(k_ce: int, n_ce: int, k_mc: int, n_mc: int) -> tuple[float, float]:
    """95 % interval of the rate ratio (k_ce / n_ce) / (k_mc / n_mc), exact conditional."""
    from encounters.campaign.tables import clopper_pearson

    ci = clopper_pearson(k_ce, k_ce + k_mc)
    odds = lambda p: math.inf if p >= 1.0 else p / (1.0 - p)  # noqa: E731
    return odds(ci.low) * n_mc / n_ce, odds(ci.high) * n_mc / n_ce


def ratio_bootstrap(ce: list[tuple[int, int]], mc: list[tuple[int, int]], draws: int = 10_000,
                    seed: int = 0) -> tuple[float, float]:
    """Percentile 95 % interval of the pooled-rate ratio, searches ((failures, runs)) resampled."""
    import numpy as np

    rng = np.random.default_rng(seed)
    a, b = np.array(ce, float), np.array(mc, float)
    ia = rng.integers(0, len(a), (draws, len(a)))
    ib = rng.integers(0, len(b), (draws, len(b)))
    rate_a = a[ia, 0].sum(1) / a[ia, 1].sum(1)
    rate_b = b[ib, 0].sum(1) / b[ib, 1].sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(rate_b > 0, rate_a / np.where(rate_b > 0, rate_b, 1.0), np.inf)
    lo, hi = np.percentile(ratio, [2.5, 97.5])
    return float(lo), float(hi)


def main() -> None:
    """Print the table."""
    from encounters.campaign.tables import clopper_pearson

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dirs", nargs="+", type=Path)
    args = p.parse_args()
    rows = [_read(d) for d in args.dirs]
    print("| search | method | seed | runs | failures | runs to first failure | failures / 1000 | "
          "target P from its runs (SE) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        s = r["spec"]
        first = r["runs_to_first_failure"] or f"none in {r['runs']}"
        est, se, _ = r["target_rate"]
        se_text = "-" if math.isnan(se) else f"{se:.4f}"
        print(f"| {r['dir']} | {s['method']} | {s['seed']} | {r['runs']} | {r['failures']} | "
              f"{first} | {r['failures_per_1000']:.1f} | {est:.4f} ({se_text}) |")
    pooled: dict[str, tuple[int, int, list[tuple[int, int]]]] = {}
    for method in ("ce", "mc"):
        these = [r for r in rows if r["spec"]["method"] == method]
        if not these:
            continue
        firsts = [r["runs_to_first_failure"] or r["runs"] for r in these]
        censored = sum(1 for r in these if not r["runs_to_first_failure"])
        per = [(r["failures"], r["runs"] - r["errors"]) for r in these]
        fails, runs = sum(k for k, _ in per), sum(n for _, n in per)
        pooled[method] = (fails, runs, per)
        ci = clopper_pearson(fails, runs)
        note = f" ({censored} found none: counted as their budget)" if censored else ""
        # the target's failure probability from every run of these searches, weighted
        n_all = sum(r["target_rate"][2] for r in these)
        p_target = sum(r["target_rate"][0] * r["target_rate"][2] for r in these) / n_all
        var = sum((r["target_rate"][1] * r["target_rate"][2]) ** 2 for r in these
                  if not math.isnan(r["target_rate"][1])) / n_all ** 2
        print(f"\n{method}: {len(these)} searches, median runs to the first failure "
              f"{statistics.median(firsts):g}{note}; pooled {fails} failures in {runs} runs = "
              f"{1000.0 * fails / runs:.1f} per 1,000 [{1000 * ci.low:.1f}, {1000 * ci.high:.1f}]; "
              f"the target's failure probability from these runs {p_target:.4f} "
              f"(SE {math.sqrt(var):.4f})")
    if "ce" in pooled and "mc" in pooled:
        (kc, nc, pc), (km, nm, pm) = pooled["ce"], pooled["mc"]
        if km == 0:
            print("\nMC found no failure: the ratio CE / MC is unbounded on these runs (not stated)")
            return
        lo, hi = ratio_exact(kc, nc, km, nm)
        blo, bhi = ratio_bootstrap(pc, pm)
        print(f"\nratio of failures per run, CE / MC: {(kc / nc) / (km / nm):.1f}; 95 % interval "
              f"{lo:.1f} - {hi:.1f} (exact conditional, runs independent), "
              f"{blo:.1f} - {bhi:.1f} (bootstrap over the searches)")


if __name__ == "__main__":
    main()
