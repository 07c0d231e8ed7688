"""Split a weighted ``visafe-sim sample --run`` directory's P(NMAC) by one drawn variable.

``python3 -m benchmarks.study_sample_split DIR [--by manoeuvre]``

Reads ``DIR/samples.csv`` (draws and weights) and the runs' results in
``DIR/runs/results.sqlite`` and prints, per policy and value of the variable (a category, or
for a number its sign), the draws, the NMACs and their contribution sum(w I) / n to the
weighted P(NMAC) (the contributions add up to the estimate). Nothing is fitted.
"""

from __future__ import annotations

import argparse
import csv
import json
import sqlite3
from collections import defaultdict
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Print one line per (value, policy)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--by", default="manoeuvre")
    args = ap.parse_args(argv)
    with open(args.dir / "samples.csv", newline="") as f:
        rows = {r["card_id"]: r for r in csv.DictReader(f)}
    store = sqlite3.connect(f"file:{args.dir / 'runs' / 'results.sqlite'}?mode=ro", uri=True)
    nmac: dict[str, dict[str, bool]] = defaultdict(dict)
    for scenario, policy, status, text in store.execute(
            "select scenario, policy, status, result_json from runs"):
        if status == "ok":
            nmac[scenario][policy] = bool(json.loads(text)["nmac"])

    def value(r: dict[str, str]) -> str:
        x = r[args.by]
        try:
            return "positive" if float(x) > 0 else "zero or negative"
        except ValueError:
            return x

    n = len(rows)
    for val in sorted({value(r) for r in rows.values()}):
        for policy in ("nominal", "visafe"):
            ids = [c for c, r in rows.items() if value(r) == val and policy in nmac[c]]
            k = sum(nmac[c][policy] for c in ids)
            share = sum(float(rows[c]["weight"]) for c in ids if nmac[c][policy]) / n
            print(f"{args.by}={val} {policy}: draws {len(ids)}, NMACs {k}, contribution to "
                  f"P(NMAC) {share:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
