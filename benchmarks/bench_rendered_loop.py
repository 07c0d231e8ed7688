"""Real-time factor of the rendered closed loop: E1 with two cameras at 8 Hz on this CPU.

``visafe-sim run E1 --perception rendered --seed 1`` without the outputs: the encounter
(embedded ownship, ViSafe policy) flown with the renderer, the AirTrack-style detector, the
multi-view fusion and the CBF in lockstep. Rows: the real-time factor (simulated s per
wall s; goal 1.0) with the default view gating (a camera is rendered and detected only
when an intruder may be in its image; see ``encounters.core.perception.rendered``) and with
every camera rendered at every frame; per camera frame the wall and process CPU time of
rendering and of the detector (they overlap: the detector works in its own thread while
the next camera renders), the perception wall per rendered frame (what bounds the factor),
and the share of frames gated out. Quick mode flies a shortened E1 (time to CPA 8 s, 2 s
after it) instead of the whole encounter.

Wall figures depend on the other load of the shared 2-core machine: the load average is
in the notes, and the CPU times are less sensitive to it.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

from encounters.core.cards import load_card
from encounters.core.loop import run_encounter

CARD = "E1"
SEED = 1
QUICK_OVERRIDES = ["intruder.time_to_cpa_s=8", "thresholds.run_after_cpa_s=2"]


def _fly(quick: bool, every_frame: bool) -> dict:
    overrides = ["perception.mode=rendered",
                 f"perception.render_unseen_cameras={'true' if every_frame else 'false'}"]
    overrides += QUICK_OVERRIDES if quick else []
    card = load_card(CARD, overrides)
    if quick:  # keep the shortened time to CPA (the card draws it from 24-28 s)
        card = dataclasses.replace(
            card, randomise=tuple((k, d) for k, d in card.randomise if k != "intruder.time_to_cpa_s")
        )
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    run = run_encounter(card, policy="visafe", run_index=0, seed=SEED)
    wall = time.perf_counter() - t0
    run.perception.close()
    cost = run.perception.cost
    n = max(cost.frames_rendered, 1)
    out = {
        "sim_s": run.result.duration_s,
        "wall_s": wall,
        "rtf": run.result.duration_s / wall,
        "rtf_loop": run.result.duration_s / (wall - cost.setup_s),
        "setup_s": cost.setup_s,
        "render_ms": 1e3 * cost.render_s / n,
        "render_cpu_ms": 1e3 * cost.render_cpu_s / n,
        "detect_ms": 1e3 * cost.detect_s / n,
        "detect_cpu_ms": 1e3 * cost.detect_cpu_s / n,
        "fusion_s": cost.fusion_s,
        "rendered": cost.frames_rendered,
        "skipped": cost.frames_skipped,
        "rest_s": wall - cost.setup_s - cost.sense_s - cost.fusion_s,
        "sense_ms": 1e3 * cost.sense_s / n,
        "load": f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores",
    }
    print(f"bench_rendered_loop: every_frame={every_frame}: {out}", file=sys.stderr, flush=True)
    return out


def _warm_up() -> None:
    """Import and build the renderer and the detector once, so that neither timed run pays
    the first imports, the shader compilation or the weights' first read."""
    from renderer.service import RenderService
    from visafe.detection import AirTrackDetector

    RenderService().close()
    AirTrackDetector()


def run(quick: bool) -> list[dict]:
    what = "shortened E1 (8 s to CPA)" if quick else "E1"
    _warm_up()
    gated = _fly(quick, every_frame=False)
    every = _fly(quick, every_frame=True)
    frames = gated["rendered"] + gated["skipped"]
    rows = [
        {
            "benchmark": "rendered loop real-time factor, view gating",
            "value": gated["rtf"],
            "unit": "x real time",
            "note": f"{what}, seed {SEED}, visafe, cameras 2+3 at 8 Hz: {gated['sim_s']:.1f} s "
            f"simulated in {gated['wall_s']:.0f} s, of which {gated['setup_s']:.1f} s building "
            f"the pipeline (loop alone {gated['rtf_loop']:.2f}x); goal 1.0 ({gated['load']})",
        },
        {
            "benchmark": "rendered loop real-time factor, every frame rendered",
            "value": every["rtf"],
            "unit": "x real time",
            "note": f"same run, perception.render_unseen_cameras=true: {every['sim_s']:.1f} s in "
            f"{every['wall_s']:.0f} s (loop alone {every['rtf_loop']:.2f}x; {every['load']})",
        },
        {
            "benchmark": "rendered loop, camera frames gated out",
            "value": 100.0 * gated["skipped"] / max(frames, 1),
            "unit": "%",
            "note": f"{gated['skipped']} of {frames} camera frames had no intruder near the "
            "field of view (surrogate false alarms instead)",
        },
        {
            "benchmark": "rendered loop, render per camera frame",
            "value": every["render_ms"],
            "unit": "ms",
            "note": f"wall, mean of {every['rendered']} frames (every-frame run); process CPU "
            f"{every['render_cpu_ms']:.0f} ms (llvmpipe threads); gated run "
            f"{gated['render_ms']:.0f} ms",
        },
        {
            "benchmark": "rendered loop, detector per camera frame",
            "value": every["detect_ms"],
            "unit": "ms",
            "note": f"wall, mean of {every['rendered']} frames; process CPU "
            f"{every['detect_cpu_ms']:.0f} ms (torch threads); gated run {gated['detect_ms']:.0f} ms",
        },
        {
            "benchmark": "rendered loop, perception wall per rendered camera frame",
            "value": every["sense_ms"],
            "unit": "ms",
            "note": "render + detect with the detector thread overlapping the next camera's "
            f"render (every-frame run); gated run {gated['sense_ms']:.0f} ms; at 8 Hz with "
            "two cameras a real-time budget of 62.5 ms per frame if every frame is rendered",
        },
        {
            "benchmark": "rendered loop, everything else",
            "value": every["rest_s"] / max(every["sim_s"], 1e-9),
            "unit": "s per simulated s",
            "note": f"physics, control, CBF, outside the perception frames; fusion "
            f"{1e3 * every['fusion_s']:.0f} ms in all (every-frame run)",
        },
    ]
    return rows


if __name__ == "__main__":
    for row in run(quick="--quick" in sys.argv):
        print(row)
