"""Inference rate of the AirTrack-style detector per camera at 1224 x 1024 on this CPU.

Frames: a synthetic 1224 x 1024 pair sequence (smooth sky gradient above a textured ground,
the camera panning 3 px per frame, a dark 8-px target crossing the sky), fed in order to
one camera of :class:`visafe.detection.AirTrackDetector` with the shipped weights. Rows:
the whole pipeline (alignment, heatmap detector, crop classifier, tracker) with one torch
thread (the per-camera figure, goal >= 8 Hz: two cameras on this 2-core machine get one
core each) and with two; and the parts' medians (alignment, CNN) with one thread.
"""

from __future__ import annotations

import os
import statistics
import time

import cv2
import numpy as np
import torch

from visafe.detection import AirTrackDetector
from visafe.detection.model import frame_stats, normalize_pair

W, H = 1224, 1024


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    big_w = W + 3 * n + 8
    ground = rng.uniform(60, 160, (H // 16, big_w // 8)).astype(np.float32)
    ground = cv2.resize(ground, (big_w, H // 2), interpolation=cv2.INTER_CUBIC)
    sky = np.linspace(200, 150, H // 2, dtype=np.float32)[:, None].repeat(big_w, 1)
    world = np.clip(np.vstack([sky, ground]), 0, 255)
    out = []
    for i in range(n):
        img = world[:, 3 * i : 3 * i + W].copy()
        cv2.circle(img, (300 + 6 * i, 300), 4, 40.0, -1)
        img += rng.normal(0.0, 2.0, img.shape).astype(np.float32)
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def _pipeline_hz(det: AirTrackDetector, frames: list[np.ndarray]) -> tuple[float, float, float]:
    """(Hz from the median wall time, p90 wall time s, Hz from the median process CPU time)."""
    det.reset()
    det.process(0, frames[0], 0.0)
    times, cpu = [], []
    for i, f in enumerate(frames[1:], start=1):
        t, c = time.perf_counter(), time.process_time()
        det.process(0, f, i * 0.125)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    med = statistics.median(times)
    p90 = statistics.quantiles(times, n=10)[-1] if len(times) >= 2 else med
    return 1.0 / med, p90, 1.0 / statistics.median(cpu)


def run(quick: bool) -> list[dict]:
    n = 6 if quick else 25
    frames = _frames(n)
    det = AirTrackDetector()
    load = f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    old = torch.get_num_threads()
    rows = []
    try:
        torch.set_num_threads(1)
        hz1, p90, hz1_cpu = _pipeline_hz(det, frames)
        al_t, cnn_t = [], []
        for a, b in zip(frames[:-1], frames[1:], strict=True):
            t = time.perf_counter()
            prev_al, _ = det.aligner.align(a, b)
            al_t.append(time.perf_counter() - t)
            x = torch.from_numpy(normalize_pair(prev_al, b, frame_stats(b)))[None]
            t = time.perf_counter()
            with torch.inference_mode():
                det.model(x)
            cnn_t.append(time.perf_counter() - t)
        torch.set_num_threads(2)
        hz2, _, _ = _pipeline_hz(det, frames)
    finally:
        torch.set_num_threads(old)
    rows.append({"benchmark": "detector pipeline, 1 thread (per camera)", "value": hz1,
                 "unit": "Hz", "note": f"1224x1024, median of {n - 1} frames, p90 "
                 f"{1000 * p90:.0f} ms; goal >= 8 Hz ({load})"})
    rows.append({"benchmark": "detector pipeline, 1 thread, CPU time", "value": hz1_cpu,
                 "unit": "Hz", "note": "1 / median process CPU time per frame (less sensitive to "
                 "other jobs on the shared cores than the wall time)"})
    rows.append({"benchmark": "detector pipeline, 2 threads", "value": hz2, "unit": "Hz",
                 "note": "same frames, torch.set_num_threads(2)"})
    rows.append({"benchmark": "frame alignment", "value": 1000 * statistics.median(al_t),
                 "unit": "ms", "note": "LK corners at half resolution + RANSAC + warp"})
    rows.append({"benchmark": "heatmap CNN forward, 1 thread", "value":
                 1000 * statistics.median(cnn_t), "unit": "ms",
                 "note": "BatchNorm folded, float32, full 1224x1024 frame"})
    return rows


if __name__ == "__main__":
    for r in run(quick=True):
        print(r)
