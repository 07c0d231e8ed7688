"""``visafe-sim check``: CI scenario checks of cards' ``[expect]`` blocks."""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from encounters.cli.options import add_engine_options
from encounters.core.errors import VisafeSimError
from encounters.core.output_paths import check_output_file, write_file_atomic
from encounters.flighttest.checks import format_checks, junit_xml, run_checks
from encounters.flighttest.expectations import verdict_of


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim check``."""
    p = subparsers.add_parser(
        "check", help="evaluate cards' [expect] blocks (CI gate)",
        description="Fly each card and evaluate its [expect] block. Exit codes: 0 every "
                    "criterion passed; 1 a criterion failed; 3 inconclusive (no criterion "
                    "failed, but the runs flown cannot show one either way, e.g. too few runs "
                    "for the 95 % Clopper-Pearson bound of P(NMAC); the output says how many "
                    "would decide it); 2 bad input (a card without criteria, an unwritable "
                    "--junit or --out: found before anything flies). E1 expands to both "
                    "horizons.")
    p.add_argument("cards", nargs="+", metavar="CARD", help="card ids, files or patterns")
    p.add_argument("--runs", type=int, help="runs per card (default: the card's)")
    p.add_argument("--seed", type=int, help="seed of every card (default: each card's own)")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--junit", type=Path, metavar="FILE",
                   help="write JUnit XML here (inconclusive criteria are failures)")
    p.add_argument("--out", type=Path, help="keep the runs' store here (default: discarded)")
    add_engine_options(p)
    return p


def cmd_check(args: argparse.Namespace) -> int:
    """``visafe-sim check``: 0 all pass, 1 a criterion failed, 3 inconclusive."""
    if args.runs is not None and args.runs < 1:
        raise VisafeSimError(f"--runs {args.runs}: must be >= 1")
    if args.junit is not None:
        check_output_file(args.junit, "--junit")
    checks = run_checks(args.cards, runs=args.runs, seed=args.seed, overrides=args.overrides,
                        perception=args.perception, workers=args.workers, engine=args.engine,
                        ray_address=args.ray_address, run_fn=args.run_function,
                        out_dir=args.out, progress=not args.no_progress)
    if args.junit is not None:
        tree = junit_xml(checks)
        data = ET.tostring(tree.getroot(), encoding="utf-8", xml_declaration=True) + b"\n"
        write_file_atomic(args.junit, data, "--junit")
    print(format_checks(checks))
    if args.junit is not None:
        print(f"wrote {args.junit}")
    return verdict_of(checks).exit_code
