"""The compiled build flies the same runs as pure Python, byte for byte.

E1 (truth and surrogate perception, and surrogate with the backup barrier; ViSafe, seed 1, 1 s after
the CPA) is flown by ``visafe-sim run`` in six
subprocesses at once: with the compiled build and forced pure (``VISAFE_PURE_PYTHON=1``); each
subprocess reports which build it ran. result.json and trajectory.parquet must be equal bytes.
Skipped where no valid compiled build is present (with the guard's reason); under CI, where
setup.sh has built it, a missing build fails instead.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import visafe_sim_compiled as vc
from visafe_sim_compiled.build import missing_tool

ROOT = Path(__file__).resolve().parents[2]
BUILD, _FILES = vc.check_build(environ={})  # judged whatever this process's own environment

# the run, preceded by the build the subprocess really runs (the flight loop's module is the probe)
CHILD = ("import sys, visafe_sim_compiled as vc, encounters.core.loop as loop; "
         "sys.stderr.write(f'BUILD {vc.status().compiled} {vc.is_compiled(loop)}\\n'); "
         "from encounters.cli import main; sys.exit(main(sys.argv[1:]))")


def _require_build() -> None:
    if BUILD.compiled:
        return
    if (os.environ.get("CI", "").lower() == "true" and missing_tool() is None
            and os.environ.get(vc.PURE_ENV, "") in ("", "0")):
        pytest.fail(f"CI: setup.sh should have built the compiled build (its log: "
                    f".compiled/build.log): {BUILD.reason}")
    pytest.skip(f"no compiled build to compare: {BUILD.reason}")


def test_e1_truth_and_surrogate_compiled_equal_pure_byte_for_byte(tmp_path):
    _require_build()
    env = {k: v for k, v in os.environ.items() if k != vc.PURE_ENV}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    # the backup barrier with its margin, out-of-view coasting and horizon (its own compiled module)
    backup = ["--set", 'cbf.variant="backup"', "--set", "cbf.margin_m=3", "--set", "cbf.horizon_s=120",
              "--set", "perception.coast_out_of_view_s=15"]
    cases = {"truth": ["--perception", "truth"], "surrogate": ["--perception", "surrogate"],
             "surrogate-backup": ["--perception", "surrogate", *backup]}
    procs = {}
    for perception, case_args in cases.items():
        for build, extra in (("compiled", {}), ("pure", {vc.PURE_ENV: "1"})):
            out = tmp_path / f"{perception}-{build}"
            procs[perception, build] = (out, subprocess.Popen(
                [sys.executable, "-c", CHILD, "run", "E1", *case_args,
                 "--policy", "visafe", "--seed", "1", "--set", "thresholds.run_after_cpa_s=1",
                 "--out", str(out)],
                env={**env, **extra}, cwd=tmp_path, stdout=subprocess.PIPE,
                stderr=subprocess.PIPE, text=True))
    for (perception, build), (_out, proc) in procs.items():
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"{perception} {build}: {stderr[-2000:]}"
        expect = "BUILD True True" if build == "compiled" else "BUILD False False"
        assert expect in stderr.splitlines(), f"{perception} {build} ran another build: {stderr}"
    for perception in cases:
        compiled, pure = procs[perception, "compiled"][0], procs[perception, "pure"][0]
        for name in ("result.json", "trajectory.parquet"):
            a, b = (compiled / name).read_bytes(), (pure / name).read_bytes()
            assert a == b, f"E1 {perception}: {name} differs between the compiled build and pure Python"
        assert b"\"message\": \"\"" in (compiled / "result.json").read_bytes()  # flown to the end
