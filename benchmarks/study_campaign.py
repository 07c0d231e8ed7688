"""Campaign geometries for both barriers: P(NMAC), separation, HROC and the ownship's deviation.

``python3 -m benchmarks.study_campaign VARIANT=BATCH_DIR [VARIANT=BATCH_DIR ...]``

Reads ``visafe-sim batch`` directories (the results store and the kept trajectory logs; run
the batches with ``--keep-logs`` at least their ``--runs`` so that every run has its log) and
prints one Markdown table: per card and per horizon (E1-E3 above / below), for each variant,
the ViSafe runs, P(NMAC) with its Clopper-Pearson interval (encounters.campaign.tables), the
separation minimum (mean +- std, m), HROC (mean, m/s), and the deviation the filter cost: the
ownship's path length over the run (mean, m) and its largest lateral offset from the route
(the line through its start along its initial course; mean over runs, m), and the runs that
had an infeasible step. The variant of every log is checked against its ``cbf_variant``
metadata. Several directories for one variant are pooled (a card in two of them counts twice).
"""

from __future__ import annotations

import argparse
import math
import statistics
from pathlib import Path

import numpy as np

from encounters.campaign.store import ResultStore
from encounters.campaign.tables import clopper_pearson
from encounters.core.trajectory_log import read_metadata, read_parquet


def _deviation(log_path: Path) -> tuple[float, float, str]:
    """(path length m, largest |lateral offset| m, cbf_variant) of one kept log."""
    col = read_parquet(log_path)
    n, e = col["own_n"], col["own_e"]
    vn, ve = col["own_vn"][0], col["own_ve"][0]
    chi0 = math.atan2(ve, vn)
    lateral = -(n - n[0]) * math.sin(chi0) + (e - e[0]) * math.cos(chi0)
    length = float(np.sum(np.hypot(np.diff(n), np.diff(e))))
    return length, float(np.max(np.abs(lateral))), read_metadata(log_path).get("cbf_variant", "")


def collect(variant: str, batch_dir: Path) -> dict[str, list[dict]]:
    """Per card: one dict per ok ViSafe run (nmac, separation, hroc, path, lateral, infeasible)."""
    out: dict[str, list[dict]] = {}
    with ResultStore.in_dir_read_only(batch_dir) as store:
        for rec in store.ok_records():
            if rec.key.policy != "visafe" or rec.result is None:
                continue
            row = {"nmac": bool(rec.result.nmac), "sep": rec.result.separation_min_m,
                   "hroc": rec.result.hroc_mps, "infeasible": rec.result.qp_infeasible_steps > 0,
                   "horizon": rec.info.horizon, "group": rec.info.group_id}
            if rec.log_path:
                length, lateral, logged = _deviation(batch_dir / rec.log_path)
                if logged != variant:
                    raise SystemExit(f"{batch_dir / rec.log_path}: logged cbf_variant {logged!r}, "
                                     f"expected {variant!r}")
                row.update(path=length, lateral=lateral)
            out.setdefault(rec.key.scenario, []).append(row)
    return out


def _line(label: str, variant: str, rows: list[dict]) -> str:
    n = len(rows)
    k = sum(r["nmac"] for r in rows)
    ci = clopper_pearson(k, n)
    sep = [r["sep"] for r in rows]
    hroc = [r["hroc"] for r in rows if r["hroc"] is not None]
    path = [r["path"] for r in rows if "path" in r]
    lat = [r["lateral"] for r in rows if "lateral" in r]
    std = statistics.stdev(sep) if n > 1 else 0.0
    hroc_text = f"{statistics.mean(hroc):.2f}" if hroc else "n/a"
    path_text = f"{statistics.mean(path):.0f}" if path else "n/a"
    lat_text = f"{statistics.mean(lat):.1f}" if lat else "n/a"
    return (f"| {label} | {variant} | {n} | {k / n:.3f} [{ci.low:.3f}, {ci.high:.3f}] | "
            f"{statistics.mean(sep):.1f} +- {std:.1f} | {hroc_text} | {path_text} | {lat_text} | "
            f"{sum(r['infeasible'] for r in rows)} |")


def table(batches: list[tuple[str, Path]]) -> list[str]:
    merged: dict[str, dict[str, list[dict]]] = {}  # batches of one variant pool (in order given)
    for v, d in batches:
        for card, rows in collect(v, d).items():
            merged.setdefault(v, {}).setdefault(card, []).extend(rows)
    data = list(merged.items())
    lines = ["| card / horizon | variant | runs | P(NMAC) [95% CI] | separation min [m] | "
             "HROC [m/s] | path length [m] | max lateral offset [m] | runs with an infeasible "
             "step |", "|---|---|---:|---|---|---:|---:|---:|---:|"]
    cards = sorted({c for _, per in data for c in per})
    for card in cards:
        for variant, per in data:
            if card in per:
                lines.append(_line(card, variant, per[card]))
    for horizon in ("above", "below"):
        for variant, per in data:
            rows = [r for c, rs in per.items() if c[:2] in ("E1", "E2", "E3")
                    for r in rs if r["horizon"] == horizon and c.endswith(horizon)]
            if rows:
                lines.append(_line(f"E1-E3 {horizon}", variant, rows))
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m benchmarks.study_campaign")
    parser.add_argument("batches", nargs="+", metavar="VARIANT=BATCH_DIR")
    args = parser.parse_args(argv)
    batches = []
    for spec in args.batches:
        variant, _, path = spec.partition("=")
        if not path:
            parser.error(f"{spec!r}: expected VARIANT=BATCH_DIR")
        batches.append((variant, Path(path)))
    print("\n".join(table(batches)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
