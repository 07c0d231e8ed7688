"""``visafe-sim report``: the HTML report of a batch's results store."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from encounters.campaign.report import write_report


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim report``."""
    p = subparsers.add_parser("report", help="write the HTML report of a batch directory")
    p.add_argument("dir", type=Path, metavar="DIR",
                   help="a batch directory (batch --out), or a flown sample directory (sample "
                        "--run --out): its batch report with the weighted estimates")
    p.add_argument("--output", type=Path, help="report file (default DIR/report.html)")
    return p


def cmd_report(args: argparse.Namespace) -> int:
    """``visafe-sim report DIR``."""
    from encounters.campaign import importance as imp

    if (args.dir / imp.SAMPLES_FILE).is_file() and (args.dir / imp.RUNS_DIR).is_dir():
        return _sample_report(args)
    path = write_report(args.dir, args.output)
    print(f"wrote {path}")
    print(f"wrote {args.dir / 'tables_summary.csv'}, {args.dir / 'tables_scenarios.csv'}")
    return 0


def _sample_report(args: argparse.Namespace) -> int:
    """The report of a flown sample directory: the weighted estimates and the batch report."""
    import json

    from encounters.campaign import importance as imp
    from encounters.campaign.search_report import SAMPLE_REPORT, write_sample_report
    from encounters.campaign.store import ResultStore
    from encounters.core.errors import VisafeSimError

    if args.output is not None:
        raise VisafeSimError(f"--output: a sample directory's report is {args.dir / SAMPLE_REPORT}; "
                             "leave --output out")
    samples = imp.read_samples(args.dir)
    meta = json.loads((args.dir / imp.SAMPLE_META).read_text(encoding="utf-8"))
    meta.pop("unvalidated", None)  # as sample --run shows it
    with ResultStore.in_dir_read_only(args.dir / imp.RUNS_DIR) as store:
        est = imp.estimate(samples, store.records())
    print(imp.format_estimates(est))
    print(f"wrote {write_sample_report(args.dir, samples, est, meta)}")
    return 0
