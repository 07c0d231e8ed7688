"""``visafe-sim report``: the HTML report of a batch's results store."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from encounters.campaign.report import write_report


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim report``."""
    p = subparsers.add_parser("report", help="write the HTML report of a batch directory")
    p.add_argument("dir", type=Path, metavar="DIR", help="a batch directory (batch --out)")
    p.add_argument("--output", type=Path, help="report file (default DIR/report.html)")
    return p


def cmd_report(args: argparse.Namespace) -> int:
    """``visafe-sim report DIR``."""
    path = write_report(args.dir, args.output)
    print(f"wrote {path}")
    print(f"wrote {args.dir / 'tables_summary.csv'}, {args.dir / 'tables_scenarios.csv'}")
    return 0
