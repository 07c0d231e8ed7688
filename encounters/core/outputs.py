"""Writing a run's outputs.

All files are made in a staging folder and moved in at the end, so an error leaves nothing
half-written in ``--out``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from encounters.core.errors import OutputError
from encounters.core.loop import EncounterRun
from encounters.core.output_paths import check_output_dir
from encounters.core.plots import plot_estimate, plot_run

RESULT_FILE = "result.json"
LOG_FILE = "trajectory.parquet"
PLOT_FILE = "trajectory.png"
TIMING_FILE = "timing.json"
ESTIMATE_PLOT_FILE = "estimate.png"
VIDEO_FILE = "cameras.mp4"


def write_run_outputs(run: EncounterRun, out_dir: Path) -> dict[str, Path]:
    """Write result.json, trajectory.parquet, trajectory.png and timing.json into out_dir.

    With fused perception also estimate.png, and with rendered perception cameras.mp4.

    ``timing.json`` holds wall-clock figures (run time, QP solve times); it is the only file
    that differs between two runs of the same card and seed.
    """
    check_output_dir(out_dir)
    try:
        return _write_run_outputs(run, out_dir)
    except OSError as exc:
        raise OutputError(f"--out {out_dir}: cannot write the outputs: {exc}") from None


def _write_run_outputs(run: EncounterRun, out_dir: Path) -> dict[str, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=out_dir))
    try:
        run.result.write_json(staging / RESULT_FILE)
        run.log.write_parquet(staging / LOG_FILE)
        plot_run(run.log, run.result, staging / PLOT_FILE)
        solve = run.solve_times_s
        timing = {
            "wall_time_s": run.wall_time_s,
            "simulated_s": run.result.duration_s,
            "real_time_factor": run.result.duration_s / run.wall_time_s if run.wall_time_s else None,
            "qp_solves": int(solve.size),
            "qp_solve_median_us": float(np.median(solve) * 1e6) if solve.size else None,
            "qp_solve_max_us": float(np.max(solve) * 1e6) if solve.size else None,
            "autopilot_link": run.link_stats,  # SITL: MAVLink packets received / lost / corrupted
        }
        (staging / TIMING_FILE).write_text(json.dumps(timing, indent=2) + "\n", encoding="utf-8")
        names = [RESULT_FILE, LOG_FILE, PLOT_FILE, TIMING_FILE]
        if run.result.perception != "truth":
            plot_estimate(run.log, run.result, staging / ESTIMATE_PLOT_FILE)
            names.append(ESTIMATE_PLOT_FILE)
        if run.result.perception == "rendered":
            from encounters.core.perception.rendered import write_rendered_video

            write_rendered_video(run.perception, run.card, staging / VIDEO_FILE)
            names.append(VIDEO_FILE)
        written = {}
        for name in names:
            os.replace(staging / name, out_dir / name)
            written[name] = out_dir / name
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)
