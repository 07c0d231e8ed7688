"""Benchmark runner: ``python3 -m benchmarks.run [--quick] [--only NAME ...] [--no-record]``.

Each ``benchmarks/bench_*.py`` module offers ``run(quick: bool) -> list[dict]`` with rows
``{"benchmark", "value", "unit", "note"}``. The runner prints one table and appends it, with
the machine and the date, to ``benchmarks/RESULTS.md``. Figures are medians of repeats
measured in one process; ratios compare work measured in the same run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib
import os
import platform
import subprocess
import sys
import traceback
from pathlib import Path

import visafe_sim_compiled

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "RESULTS.md"


def machine_line() -> str:
    """CPU model, core count, memory and Python version of this machine."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (f"{cpu}, {os.cpu_count()} cores, {mem_gib:.0f} GiB, Python {platform.python_version()}, "
            f"{platform.system()} {platform.release()}")


def git_revision() -> str:
    """Short hash of the checked-out commit (+dirty)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=HERE, capture_output=True,
                               text=True, check=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def discover() -> list[str]:
    """Names of the benchmark modules (bench_*.py), sorted."""
    return sorted(p.stem for p in HERE.glob("bench_*.py"))


def format_table(rows: list[dict]) -> str:
    """Markdown table of the rows."""
    lines = ["| benchmark | value | unit | note |", "|---|---:|---|---|"]
    for r in rows:
        value = r["value"]
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        lines.append(f"| {r['benchmark']} | {text} | {r['unit']} | {r.get('note', '')} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks, print the table, append it to RESULTS.md."""
    parser = argparse.ArgumentParser(prog="python3 -m benchmarks.run")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument("--only", nargs="*", default=None, help="module names, e.g. bench_loop")
    parser.add_argument("--no-record", action="store_true", help="do not append to RESULTS.md")
    args = parser.parse_args(argv)
    names = args.only or discover()
    rows: list[dict] = []
    for name in names:
        try:
            module = importlib.import_module(f"benchmarks.{name}")
            rows.extend(module.run(args.quick))
        except Exception as exc:  # noqa: BLE001 - a failing benchmark is reported, not fatal
            traceback.print_exc()
            rows.append({"benchmark": name, "value": "FAILED", "unit": "", "note": repr(exc)[:120]})
    table = format_table(rows)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = (f"## {stamp}, commit {git_revision()}{' (quick)' if args.quick else ''}\n\n"
              f"Machine: {machine_line()}\n\nBuild: {visafe_sim_compiled.status().reason}\n\n"
              f"Command: `python3 -m benchmarks.run "
              f"{' '.join(argv if argv is not None else sys.argv[1:])}`\n")
    print(header)
    print(table)
    if not args.no_record:
        if not RESULTS.exists():
            RESULTS.write_text("# Benchmark results\n\nAppended by `python3 -m benchmarks.run`; "
                               "newest last. Medians of repeats within one run.\n\n")
        with RESULTS.open("a", encoding="utf-8") as fh:
            fh.write(f"\n{header}\n{table}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
