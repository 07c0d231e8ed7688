"""certify of the backup barrier with visafe/control/backup_cbf.py compiled by mypyc.

The project ships backup_cbf as pure Python; this benchmark builds a mypyc extension of that
same source in a temporary directory (with the two modules it imports beside it, for the
types; only backup_cbf is compiled), checks that it answers exactly as the pure module on 2000
random states (every returned number equal), and then measures SafetyFilter.certify on the
recorded active ticks of bench_certify (closed-loop head-on run, see there) three ways in one
run, alternating: the paper barrier, the backup barrier pure, the backup barrier with the
compiled row (``safety_filter.backup_row_scalars`` pointed at the extension). The build is not
timed. Without mypyc (or a C compiler) the rows say so and carry no figure.
"""

from __future__ import annotations

import importlib.util
import math
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import visafe.control.backup_cbf as pure
import visafe.control.safety_filter as sfm
from benchmarks.bench_certify import _cases, _replay
from visafe.control import ActuationLimits

_SRC = Path(pure.__file__).resolve().parent


def _build(tmp: Path):
    """The compiled backup_cbf module (loaded from tmp), or None with the reason."""
    pkg = tmp / "visafe" / "control"
    pkg.mkdir(parents=True)
    for name in ("backup_cbf.py", "nominal.py", "errors.py"):
        shutil.copy(_SRC / name, pkg / name)
    (tmp / "visafe" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    mypyc = shutil.which("mypyc") or str(Path(sys.executable).with_name("mypyc"))
    try:
        proc = subprocess.run([mypyc, "--ignore-missing-imports", "visafe/control/backup_cbf.py"],
                              cwd=tmp, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return None, f"mypyc did not run: {exc}"
    so = sorted(pkg.glob("backup_cbf.cpython-*.so"))
    if proc.returncode != 0 or not so:
        return None, f"mypyc failed: {(proc.stderr or proc.stdout).strip().splitlines()[-1:]}"
    import visafe.control

    visafe.control.__path__.append(str(pkg))  # the shim finds its backup_cbf__mypyc here
    saved = sys.modules.pop("visafe.control.backup_cbf")
    try:
        spec = importlib.util.spec_from_file_location("visafe.control.backup_cbf", so[0])
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.modules["visafe.control.backup_cbf"] = saved
    return module, ""


def _same_answers(compiled, n: int = 2000) -> int:
    """How many of n random states the compiled row answers differently (any number)."""
    lim, rng, diff = ActuationLimits(), random.Random(15), 0
    for _ in range(n):
        args = (rng.uniform(31.0, 1500.0), rng.uniform(-math.pi, math.pi), rng.uniform(1.0, 10.15),
                rng.uniform(-math.pi, math.pi), rng.uniform(-30.0, 30.0), rng.uniform(-30.0, 30.0),
                0.2, 33.0, lim, rng.choice([math.inf, 120.0]))
        diff += pure.backup_row_scalars(*args) != compiled.backup_row_scalars(*args)
    return diff


def run(quick: bool) -> list[dict]:
    repeats = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="visafe-mypyc-") as tmp:
        compiled, why = _build(Path(tmp))
        if compiled is None:
            return [{"benchmark": "certify backup active, mypyc-compiled row", "value": float("nan"),
                     "unit": "us", "note": why}]
        diff = _same_answers(compiled)
        active_b = _cases("backup")[1]["active"]
        active_p = _cases("paper")[1]["active"]
        if quick:
            active_b, active_p = active_b[:300], active_p[:300]
        times: dict[str, list[float]] = {"paper": [], "pure": [], "compiled": []}
        real = sfm.backup_row_scalars
        try:
            for _ in range(3):  # alternate, so that a change of load hits all three alike
                times["paper"].append(_replay(active_p, repeats, "paper")[0])
                sfm.backup_row_scalars = pure.backup_row_scalars
                times["pure"].append(_replay(active_b, repeats, "backup")[0])
                sfm.backup_row_scalars = compiled.backup_row_scalars
                times["compiled"].append(_replay(active_b, repeats, "backup")[0])
        finally:
            sfm.backup_row_scalars = real
    med = {k: statistics.median(v) for k, v in times.items()}
    rounds = "median of 3 alternating rounds, each the median over the recorded active ticks"
    return [
        {"benchmark": "certify paper active (same run)", "value": med["paper"], "unit": "us",
         "note": rounds},
        {"benchmark": "certify backup active, pure Python", "value": med["pure"], "unit": "us",
         "note": f"{rounds}; goal < 50 us"},
        {"benchmark": "certify backup active, mypyc-compiled backup_cbf", "value": med["compiled"],
         "unit": "us", "note": f"{rounds}; goal < 50 us; the compiled row answered "
         f"{'exactly as the pure one' if diff == 0 else f'differently on {diff}'} on 2000 states"},
        {"benchmark": "certify backup compiled / pure, active", "value": med["compiled"] / med["pure"],
         "unit": "ratio", "note": "medians of this run"},
    ]


if __name__ == "__main__":
    for row in run(quick=False):
        print(row)
