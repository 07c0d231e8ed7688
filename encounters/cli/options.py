"""Options and helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from encounters.campaign.batch import DEFAULT_RUN_FUNCTION, ENGINES


def add_engine_options(p: argparse.ArgumentParser, workers_default: int | None = None) -> None:
    """Add --workers (default: the CPU count), --engine, --ray-address, --run-function, etc."""
    workers_default = workers_default or os.cpu_count() or 1
    p.add_argument("--workers", type=int, default=workers_default,
                   help=f"worker processes (default {workers_default}; 0 = in this process)")
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local process pool (default) or Ray (optional extra)")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="join this Ray cluster (default: start a local one)")
    p.add_argument("--run-function", default=DEFAULT_RUN_FUNCTION, metavar="MODULE:FUNCTION",
                   help="advanced: the per-run function (run_encounter's signature)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_card_options(p: argparse.ArgumentParser) -> None:
    """Add CARD_OR_ID, --set and --perception (``run``)."""
    p.add_argument("card", metavar="CARD_OR_ID", help="a card file (.toml) or a built-in id, e.g. E1")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a card value, e.g. --set cbf.d_thr_m=40 (repeatable)")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"),
                   help="perception mode (overrides the card's perception.mode)")


def card_overrides(args: argparse.Namespace) -> list[str]:
    """The ``--set`` overrides, with ``--perception`` as ``perception.mode``."""
    from encounters.core.cards import perception_override

    return perception_override(list(args.overrides), getattr(args, "perception", None))


def command_line() -> str:
    """The command line as typed (kept in the training and evaluation records)."""
    return "visafe-sim " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def lower_priority(args: argparse.Namespace) -> None:
    """Lower this process's priority (nice 10) unless ``--no-nice``."""
    import os

    if not getattr(args, "no_nice", False):
        try:
            os.nice(10)
        except OSError:
            pass
