"""``visafe-sim``: the one console script, with subcommands, one module each.

``visafe-sim NAME`` lives in ``encounters/cli/NAME.py`` (dashes as underscores): each module has
``add_parser(subparsers)`` and ``cmd_NAME(args) -> exit code``; options shared by several
subcommands are in :mod:`encounters.cli.options`. This module only builds the parser and
dispatches.

Configuration merges the defaults, then the card, then ``--set key=value`` overrides (values
parsed as TOML literals; a bare word is taken as a string). Every user error prints one line
``visafe-sim: error: ...`` and exits with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import metadata

import visafe_sim_compiled
from aircraft.base import AircraftError
from encounters.cli import (
    batch,
    cards,
    check,
    eval_detector,
    export_detector,
    falsify,
    postflight,
    rehearse,
    render,
    report,
    run,
    sample,
    stack,
    train_detector,
)
from encounters.core.errors import VisafeSimError, one_line
from visafe.stack.errors import StackError

EXIT_USAGE = 2

# subcommand -> its module, in the order of ``visafe-sim --help``
SUBCOMMANDS = {"cards": cards, "run": run, "render": render, "batch": batch, "report": report,
               "rehearse": rehearse, "postflight": postflight, "check": check,
               "train-detector": train_detector,
               "eval-detector": eval_detector, "export-detector": export_detector,
               "stack": stack, "sample": sample, "falsify": falsify}
# subcommand -> its cmd_NAME function (dashes as underscores)
COMMANDS = {name: getattr(module, "cmd_" + name.replace("-", "_"))
            for name, module in SUBCOMMANDS.items()}


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"visafe-sim: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def version_line() -> str:
    """``visafe-sim VERSION (compiled ...)`` or ``(pure Python: why)``: the build this process runs."""
    try:
        version = metadata.version("visafe-sim")
    except metadata.PackageNotFoundError:
        version = "(not installed)"
    return f"visafe-sim {version} ({visafe_sim_compiled.status().reason})"


class _VersionAction(argparse.Action):
    """``--version``: print :func:`version_line` as one line (argparse's own would wrap it)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(version_line())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(prog="visafe-sim", description="ViSafe mid-air encounter simulator")
    parser.add_argument("--version", action=_VersionAction,
                        help="the version and whether the compiled build is active")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in SUBCOMMANDS.values():
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``visafe-sim`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (VisafeSimError, AircraftError, StackError) as exc:
        sys.stderr.write(f"visafe-sim: error: {one_line(str(exc))}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("visafe-sim: interrupted\n")
        return 130
