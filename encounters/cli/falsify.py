"""``visafe-sim falsify``: cross-entropy search for failures of a policy over a card or model."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from encounters.cli.options import add_engine_options


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim falsify``."""
    p = subparsers.add_parser(
        "falsify", help="search a card's [randomise] ranges or a model for failures (cross-entropy)",
        description="Search the randomised parameters of CARD_OR_MODEL (a card's [randomise] "
                    "ranges, or an encounter model's variables) for runs where the policy "
                    "fails, with the cross-entropy method (or plain Monte Carlo: --method mc), "
                    "through the batch engine. Writes runs.csv, failures/ (replayable cards), "
                    "summary.json and report.html into --out; the same command continues an "
                    "interrupted search.")
    p.add_argument("target", metavar="CARD_OR_MODEL",
                   help="a card file or built-in id, or a model file or shipped model name")
    p.add_argument("--budget", type=int, required=True, help="runs in all")
    p.add_argument("--population", type=int, default=50, help="runs per generation (default 50)")
    p.add_argument("--elite-fraction", type=float, default=0.2,
                   help="fraction of a generation refitted to (default 0.2)")
    p.add_argument("--elites", default="archive",
                   help="archive (default: the lowest failure scores of every run so far) or "
                        "generation (the last generation's, then its failures of highest "
                        "target density: the rule before)")
    p.add_argument("--policy", default="visafe", help="nominal or visafe (default visafe)")
    p.add_argument("--failure", default="nmac",
                   help="nmac (default), los (loss of separation) or infeasible (filter needed slack)")
    p.add_argument("--method", default="ce", help="ce (cross-entropy, default) or mc (Monte Carlo)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of the card or model (repeatable)")
    p.add_argument("--out", type=Path, required=True, help="search directory")
    p.add_argument("--no-report", action="store_true", help="do not write report.html")
    add_engine_options(p, workers_default=1)
    return p


def cmd_falsify(args: argparse.Namespace) -> int:
    """Run or continue the search, print the summary; 130 on Ctrl-C."""
    from encounters.campaign.falsify import FalsifySpec, format_summary, run_search

    spec = FalsifySpec(target=args.target, budget=args.budget, population=args.population,
                       elite_fraction=args.elite_fraction, policy=args.policy,
                       failure=args.failure, method=args.method, seed=args.seed,
                       overrides=tuple(args.overrides), elites=args.elites)
    try:
        result = run_search(spec, args.out, workers=args.workers, engine=args.engine,
                            ray_address=args.ray_address, run_fn=args.run_function,
                            progress=not args.no_progress,
                            echo=lambda text: print(text, file=sys.stderr))
    except KeyboardInterrupt:
        sys.stderr.write(f"visafe-sim: interrupted; finished runs are kept in {args.out}; run "
                         "the same command again to continue\n")
        return 130
    print(format_summary(result))
    if not args.no_report:
        from encounters.campaign.search_report import write_falsify_report

        print(f"report: {write_falsify_report(result, args.out, run_fn=args.run_function)}")
    return 0
