"""Cost of one MultiViewTracker.update call (unproject, associate, two KFs, confirm, delete,
estimate), with two cameras and one intruder.

Inputs are recorded from a head-on encounter (ownship 10 m/s North, hexarotor closing at
20 m/s from 300 m, surrogate perception with its default noise and false alarms, the two
forward cameras at 8 Hz) and replayed in order at the 24 Hz fusion rate through a fresh
tracker. Two of three fusion steps receive no image track (the detector runs at 8 Hz);
the third receives one per camera that saw the intruder (two in the cameras' overlap).
Rows: the median over all calls, over calls with image tracks (the goal < 100 us applies to
these, the expensive ones: unprojection, association and both Kalman updates per image
track), over prediction-only calls, and the surrogate's cost per 24 Hz step.
"""

from __future__ import annotations

import math
import os
import statistics
import time

import numpy as np

from aircraft import AircraftState
from encounters.core.perception.rig import rig_cameras
from encounters.core.perception.surrogate import (
    PAPER_ACTIVE_CAMERA_IDS,
    IntruderTruth,
    SurrogatePerception,
    SurrogateSensorModel,
)
from renderer.rig import CameraRig
from visafe.fusion import MultiViewTracker
from visafe.types import Odometry


def _state(t, p, v):
    return AircraftState(t, p, v, np.array([0.0, 0.0, math.atan2(v[1], v[0])]), np.zeros(3))


def _record(duration_s: float, seed: int = 0):
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    model = SurrogateSensorModel()
    sp = SurrogatePerception(rig, model, active_camera_ids=PAPER_ACTIVE_CAMERA_IDS)
    rng = np.random.default_rng(seed)
    v_own, v_int = np.array([10.0, 0.0, 0.0]), np.array([-10.0, 0.0, 0.0])
    p_own0, p_int0 = np.array([0.0, 0.0, -100.0]), np.array([300.0, 0.0, -105.0])
    calls, sp_times = [], []
    for k in range(int(duration_s * 24)):
        t = k / 24
        own = _state(t, p_own0 + v_own * t, v_own)
        intr = [IntruderTruth(_state(t, p_int0 + v_int * t, v_int), 1.76)]
        t0 = time.perf_counter()
        its = sp.update(own, intr, rng, t)
        sp_times.append(time.perf_counter() - t0)
        calls.append((its, Odometry(t, own.p_ned, own.v_ned, own.euler_rad, own.omega_body), t))
    return calls, sp_times, model


def _replay(calls, model, repeats: int):
    """Per-call wall times (perf_counter) and CPU times of this thread (thread_time), s."""
    rig = rig_cameras(CameraRig(t_body_cam_m=np.zeros(3)))
    cams = [rig[c] for c in PAPER_ACTIVE_CAMERA_IDS]
    wall: dict[bool, list[float]] = {True: [], False: []}
    cpu: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(repeats):
        tracker = MultiViewTracker(cams, model.fusion_noise())
        for its, odo, t in calls:
            c0 = time.thread_time()
            t0 = time.perf_counter()
            tracker.update(its, odo, t)
            t1 = time.perf_counter()
            c1 = time.thread_time()
            wall[bool(its)].append(t1 - t0)
            cpu[bool(its)].append(c1 - c0)
    return wall, cpu


def run(quick: bool) -> list[dict]:
    calls, sp_times, model = _record(13.5)
    repeats = 2 if quick else 10
    wall, cpu = _replay(calls, model, repeats)
    n_its = sum(len(c[0]) for c in calls)
    n_with = max(1, sum(1 for c in calls if c[0]))
    load = f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"

    def us(x):
        return statistics.median(x) * 1e6

    every = wall[True] + wall[False]
    p90 = statistics.quantiles(every, n=10)[-1] * 1e6
    return [
        {
            "benchmark": "fusion update (2 cameras, 1 intruder), all calls",
            "value": us(every),
            "unit": "us",
            "note": f"wall, median of {len(every)} calls at 24 Hz, p90 {p90:.0f} us ({load})",
        },
        {
            "benchmark": "fusion update, CPU time",
            "value": us(cpu[True] + cpu[False]),
            "unit": "us",
            "note": "thread CPU time of the same calls (on this VM it tracks the wall time)",
        },
        {
            "benchmark": "fusion update with image tracks",
            "value": us(wall[True]),
            "unit": "us",
            "note": f"wall, median of {len(wall[True])} calls, {n_its / n_with:.2f} image "
            f"tracks per call; CPU time {us(cpu[True]):.0f} us; goal < 100 us",
        },
        {
            "benchmark": "fusion update, prediction only",
            "value": us(wall[False]),
            "unit": "us",
            "note": f"wall, median of {len(wall[False])} calls (no image track arrived); "
            f"CPU time {us(cpu[False]):.0f} us",
        },
        {
            "benchmark": "surrogate perception step (2 cameras)",
            "value": us(sp_times),
            "unit": "us",
            "note": f"wall, median of {len(sp_times)} 24 Hz steps (captures at 8 Hz)",
        },
        {
            "benchmark": "surrogate capture (2 cameras, 1 intruder)",
            "value": us(sp_times[::3]),
            "unit": "us",
            "note": f"wall, median of the {len(sp_times[::3])} steps that capture a frame "
            "(views, draws, image tracks, false alarms)",
        },
    ]


if __name__ == "__main__":
    for row in run(quick=False):
        print(row)
