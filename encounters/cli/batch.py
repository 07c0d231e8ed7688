"""``visafe-sim batch``: paired nominal / ViSafe Monte Carlo runs into a results store."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from encounters.campaign.batch import (
    BatchSpec,
    BatchTerminated,
    parse_policies,
    parse_weathers,
    run_batch,
    spec_from_manifest,
)
from encounters.campaign.store import ResultStore, StoreError
from encounters.cli.options import add_engine_options
from encounters.core.errors import VisafeSimError


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim batch``."""
    p = subparsers.add_parser(
        "batch", help="paired nominal/ViSafe Monte Carlo runs into a resumable store",
        description="Run paired nominal/ViSafe runs of the cards on the same seeds. "
                    "E1 expands to E1-above and E1-below; 'all' is every built-in card. "
                    "The paper's campaign: batch E1 E2 E3 --weathers all --runs 200 --out DIR")
    p.add_argument("cards", nargs="*", metavar="CARD",
                   help="card ids, files or patterns (may be omitted with --resume)")
    p.add_argument("--runs", type=int, help="runs per scenario and policy (default: the card's)")
    p.add_argument("--seed", type=int, help="seed of every card (default: each card's own)")
    p.add_argument("--weathers", help="'all' (the ten presets) or a comma list; "
                                      "default: each card's own")
    p.add_argument("--policies", default="nominal,visafe", help="default nominal,visafe")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"),
                   help="perception mode (overrides the cards')")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of every card (repeatable)")
    p.add_argument("--keep-logs", type=int, default=1, metavar="N",
                   help="keep the trajectory logs of run indices < N (default 1)")
    p.add_argument("--out", type=Path, required=True, help="batch directory")
    p.add_argument("--resume", action="store_true", help="continue the batch in --out")
    p.add_argument("--report", action="store_true", help="write the HTML report at the end")
    p.add_argument("--record-examples", type=int, default=0, metavar="K",
                   help="after the batch, fly its first K finished runs again and write their "
                        "3-D replays to DIR/replays/*.rrd (open with `rerun FILE`; needs the "
                        "optional extra 'replay'; default 0)")
    p.add_argument("--no-share-nominal", action="store_true",
                   help="fly every nominal run in every weather (default: once, shared)")
    p.add_argument("--no-group-flights", action="store_true",
                   help="one flight per worker task (default: the flights of one card, run and "
                        "seed together, their intruder flown once and replayed; same results)")
    add_engine_options(p)
    return p


def spec_from_args(args: argparse.Namespace) -> BatchSpec:
    """Build the spec of ``visafe-sim batch`` arguments (the stored one for a bare --resume)."""
    if not args.cards:
        if not (args.resume and ResultStore.exists_in(args.out)):
            raise VisafeSimError("give at least one CARD (or --resume with an --out that "
                                 "holds a batch)")
        with ResultStore.in_dir(args.out) as store:
            stored = store.manifest()
        if stored is None:
            raise StoreError(f"--out {args.out}: the store has no batch manifest")
        spec = spec_from_manifest(stored)
        return dataclasses.replace(spec, runs=args.runs if args.runs is not None else spec.runs)
    return BatchSpec(
        cards=tuple(args.cards), runs=args.runs, seed=args.seed,
        weathers=parse_weathers(args.weathers), policies=parse_policies(args.policies),
        perception=args.perception, overrides=tuple(args.overrides), keep_logs=args.keep_logs,
        share_nominal=not args.no_share_nominal,
    )


def cmd_batch(args: argparse.Namespace) -> int:
    """``visafe-sim batch``: run, print a summary (and the tables); 130 on Ctrl-C, 143 on SIGTERM."""
    from encounters.campaign.replays import check_record_examples

    check_record_examples(args.record_examples)
    spec = spec_from_args(args)
    try:
        summary = run_batch(spec, args.out, workers=args.workers, engine=args.engine,
                            ray_address=args.ray_address, resume=args.resume,
                            run_fn=args.run_function, progress=not args.no_progress,
                            group=not args.no_group_flights)
    except KeyboardInterrupt as exc:
        counts = _counts(args.out)
        how = "terminated (SIGTERM)" if isinstance(exc, BatchTerminated) else "interrupted"
        sys.stderr.write(f"visafe-sim: {how}; {counts['ok']} finished runs are kept in "
                         f"{args.out}; continue with: visafe-sim batch --resume --out "
                         f"{args.out}\n")
        return 143 if isinstance(exc, BatchTerminated) else 130
    print(f"batch: {summary.ran} runs in {summary.wall_time_s:.1f} s "
          f"({summary.runs_per_s:.2f} runs/s): {summary.ok} ok, {summary.errors} errors; "
          f"{summary.already_done} were already done; store {args.out / 'results.sqlite'}")
    for line in summary.error_samples:
        print(f"error: {line}")
    if summary.errors:
        print("errors are kept with their tracebacks and retried by --resume")
    from encounters.campaign.tables import compute_tables, format_tables

    with ResultStore.in_dir(args.out) as store:
        print(format_tables(compute_tables(store.ok_records())))
    if args.report:
        from encounters.campaign.report import write_report

        print(f"report: {write_report(args.out)}")
    if args.record_examples:
        from encounters.campaign.replays import record_examples

        for example in record_examples(spec, args.out, args.record_examples, args.run_function):
            note = "" if example.matches_store else \
                " (the re-flown result differs from the stored one: this autopilot does not repeat)"
            print(f"replay: {example.path}{note}")
    return 0


def _counts(out_dir: Path) -> dict[str, int]:
    try:
        with ResultStore.in_dir(out_dir) as store:
            return store.counts()
    except StoreError:
        return {"ok": 0, "error": 0}
