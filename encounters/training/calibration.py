"""Stage 4: fit the surrogate sensor model to the scored frames.

Probability of track (binned table and logistic fit), noise, false alarms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from encounters.training.scoring import CAMERA_RATE_HZ, CLEAR_PRESETS, FrameRecord, false_tracks


def _fit_logistic(size: np.ndarray, hit: np.ndarray, scale: float | None = None,
                  base: tuple[float, Any] | None = None) -> dict[str, float]:
    """MLE of P = p_max / (1 + exp(-(s - px50) / scale)).

    With ``base`` (px50, p_max; p_max a number or one per sample) and ``scale`` given, fits
    an offset of px50 and a factor of p_max instead.
    """
    from scipy.optimize import minimize

    s = np.asarray(size, float)
    y = np.asarray(hit, float)

    def p_of(th: np.ndarray) -> np.ndarray:
        if base is None:
            px50, lsc, lpm = th
            sc, pm = math.exp(lsc), 1.0 / (1.0 + math.exp(-lpm))
        else:
            px50, lpm = base[0] + th[0], th[1]
            sc, pm = float(scale), base[1] / (1.0 + math.exp(-lpm))
        return np.clip(pm / (1.0 + np.exp(-np.clip((s - px50) / sc, -60, 60))), 1e-6, 1 - 1e-6)

    def nll(th: np.ndarray) -> float:
        p = p_of(th)
        return float(-(y * np.log(p) + (1 - y) * np.log(1 - p)).sum())

    if base is None:
        x0 = np.array([4.0, 0.0, 3.0])
        bounds = [(0.0, 40.0), (math.log(0.2), math.log(20.0)), (-3.0, 8.0)]
    else:
        x0 = np.array([0.0, 6.0])
        bounds = [(-3.0, 40.0), (-3.0, 8.0)]
    r = minimize(nll, x0, method="L-BFGS-B", bounds=bounds)
    th = r.x
    if base is None:
        return {"px50_px": float(th[0]), "scale_px": float(math.exp(th[1])),
                "p_max": float(1.0 / (1.0 + math.exp(-th[2]))), "n": len(s)}
    return {"px50_offset_px": float(th[0]), "p_max_factor": float(1.0 / (1.0 + math.exp(-th[1]))),
            "n": len(s)}


TABLE_SIZE_EDGES_PX = (0.0, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 14.0, 20.0, 30.0, 40.0, 60.0, math.inf)
"""Size bins of the surrogate's probability-of-track table, px."""


TABLE_WEATHER_SPLIT_PX = 7.0


TABLE_SMOOTHING = 0.1
"""Penalty on the logit difference of neighbouring size bins (a sparse bin leans on its
neighbours; a bin of many frames follows its own)."""


TABLE_MIN_WEATHER_FRAMES = 10
"""A (preset, size class) with fewer frames gets no offset."""


def fit_track_table(
    records: Sequence[FrameRecord], weather: Sequence[str]
) -> tuple[Any, dict[str, Any]]:
    """Fit the surrogate's binned probability of track to the P(track) frames ``records``.

    P_i = sigmoid(a[h_i, b_i] + c[w_i, k_i]) (h horizon, b size bin, w preset, k size class
    below / at or above :data:`TABLE_WEATHER_SPLIT_PX`), a logistic regression on these
    indicators (maximum likelihood, a weak ridge on c and a weak smoothing of a across
    neighbouring bins, :data:`TABLE_SMOOTHING`): its fit reproduces the
    tracked frames of every (horizon, size bin) cell and every (preset, size class), whatever
    the shape of the curve (it need not rise with size). Returns the table and the measured
    samples (size, horizon, preset, tracked) that the test of the surrogate replays.
    """
    from scipy.optimize import minimize

    from encounters.core.perception.surrogate import TrackProbabilityTable

    edges = np.asarray(TABLE_SIZE_EDGES_PX)
    nb = len(edges) - 1
    names = list(dict.fromkeys([*weather, *(r.weather for r in records)]))
    nw = len(names)
    s = np.array([r.size_px for r in records], float)
    y = np.array([r.tracked for r in records], float)
    h = np.array([r.above for r in records], int)
    b = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, nb - 1)
    w = np.array([names.index(r.weather) for r in records], int)
    cell = h * nb + b
    grp = w * 2 + (s >= TABLE_WEATHER_SPLIT_PX).astype(int)
    n_grp = np.bincount(grp, minlength=2 * nw)
    use_grp = n_grp >= TABLE_MIN_WEATHER_FRAMES
    ridge_a, ridge_c, lam = 1e-3, 0.5, TABLE_SMOOTHING

    def nll(th: np.ndarray) -> tuple[float, np.ndarray]:
        a, c = th[: 2 * nb], np.where(use_grp, th[2 * nb :], 0.0)
        z = a[cell] + c[grp]
        p = 1.0 / (1.0 + np.exp(-z))
        d = np.diff(a.reshape(2, nb), axis=1)
        val = float(np.sum(np.logaddexp(0.0, z) - y * z) + ridge_a * np.sum(a**2)
                    + ridge_c * np.sum(c**2) + lam * np.sum(d**2))
        r = p - y
        ga = np.bincount(cell, r, minlength=2 * nb) + 2 * ridge_a * a
        gs = np.zeros((2, nb))
        gs[:, :-1] -= 2 * lam * d
        gs[:, 1:] += 2 * lam * d
        g = np.concatenate([ga + gs.reshape(-1),
                            np.where(use_grp, np.bincount(grp, r, minlength=2 * nw)
                                     + 2 * ridge_c * c, 0.0)])
        return val, g

    res = minimize(nll, np.zeros(2 * nb + 2 * nw), jac=True, method="L-BFGS-B",
                   bounds=[(-12.0, 12.0)] * (2 * nb + 2 * nw))
    a = res.x[: 2 * nb].reshape(2, nb)
    c = np.where(use_grp, res.x[2 * nb :], 0.0).reshape(nw, 2)
    n_cell = np.bincount(cell, minlength=2 * nb).reshape(2, nb)
    y_cell = np.bincount(cell, y, minlength=2 * nb).reshape(2, nb)
    table = TrackProbabilityTable(
        size_edges_px=tuple(float(v) for v in edges),
        logit_above=tuple(float(v) for v in a[1]),
        logit_below=tuple(float(v) for v in a[0]),
        weather_split_px=TABLE_WEATHER_SPLIT_PX,
        weather_logit_offsets=tuple((n, float(c[i, 0]), float(c[i, 1]))
                                    for i, n in enumerate(names)),
    )
    measured = {
        "what": "P(track) frames of the evaluation (from the frame where a track can be "
                "confirmed): one entry per frame",
        "size_edges_px": [None if math.isinf(v) else float(v) for v in edges],
        "weather_names": names,
        "size_px": [round(float(v), 3) for v in s],
        "above": [int(v) for v in h],
        "weather": [int(v) for v in w],
        "tracked": [int(v) for v in y],
        "cells": [
            {"above": bool(hh), "bin": [float(edges[k]),
                                        None if math.isinf(edges[k + 1]) else float(edges[k + 1])],
             "frames": int(n_cell[hh, k]), "tracked": int(y_cell[hh, k]),
             "p_measured": float(y_cell[hh, k] / n_cell[hh, k]) if n_cell[hh, k] else None}
            for hh in (1, 0) for k in range(nb)
        ],
    }
    return table, measured


def fit_surrogate(records: Sequence[FrameRecord], min_hits: int, max_missed: int,
                  weather: Sequence[str]) -> tuple[Any, dict[str, Any]]:
    """Fit the surrogate sensor model (DESIGN.md section 6) to the evaluation's records.

    Reference curve: above the horizon in the clear presets; the below-horizon adjustment:
    below the horizon in the clear presets (scale fixed); each preset's adjustment: all its
    frames with the below-horizon adjustment applied (scale fixed). The logistic is kept
    for reference; the model's probability of track is the binned table of
    :func:`fit_track_table` (the measured curve need not be logistic). Angle noise: robust
    sigma of the tracks' centre errors; range noise: robust sigma of ln(predicted / true
    range); false alarms: false image-track outputs per frame.
    """
    from encounters.core.perception.surrogate import (
        DEFAULT_WEATHER,
        DetectabilityAdjustment,
        SurrogateSensorModel,
    )

    pt = [r for r in records if r.target and r.index >= min_hits]
    clear = [r for r in pt if r.weather in CLEAR_PRESETS]
    if not [r for r in clear if r.above]:
        clear = pt
    ref_set = [r for r in clear if r.above] or clear
    ref = _fit_logistic(np.array([r.size_px for r in ref_set]),
                        np.array([r.tracked for r in ref_set]))
    base = (ref["px50_px"], ref["p_max"])
    below_set = [r for r in clear if not r.above]
    below = (_fit_logistic(np.array([r.size_px for r in below_set]),
                           np.array([r.tracked for r in below_set]), ref["scale_px"], base)
             if len(below_set) >= 5 else {"px50_offset_px": 0.0, "p_max_factor": 1.0, "n": 0})
    adj_b = DetectabilityAdjustment(below["px50_offset_px"], below["p_max_factor"])
    wfits: dict[str, dict[str, float]] = {}
    wadj = []
    for w in weather:
        sel = [r for r in pt if r.weather == w]
        if len(sel) < 5:
            wfits[w] = {"px50_offset_px": 0.0, "p_max_factor": 1.0, "n": len(sel)}
        else:
            # Below-horizon samples carry the horizon adjustment (offset and plateau factor).
            s = np.array([r.size_px - (0.0 if r.above else adj_b.px50_offset_px) for r in sel])
            pm = np.array([ref["p_max"] * (1.0 if r.above else adj_b.p_max_factor) for r in sel])
            wfits[w] = _fit_logistic(s, np.array([r.tracked for r in sel]), ref["scale_px"],
                                     (ref["px50_px"], pm))
        wadj.append((w, DetectabilityAdjustment(wfits[w]["px50_offset_px"],
                                                min(1.0, wfits[w]["p_max_factor"]))))
    for name, adj in DEFAULT_WEATHER:
        if name not in wfits:
            wadj.append((name, adj))
    trk = [r for r in pt if r.tracked]
    errs = np.array([r.center_err_px for r in trk if math.isfinite(r.center_err_px[0])]).reshape(-1)
    sig_a = float(1.4826 * np.median(np.abs(errs - np.median(errs)))) if len(errs) else 1.0
    lr = np.array([math.log(r.range_pred_m / r.range_m) for r in trk
                   if math.isfinite(r.range_pred_m) and r.range_pred_m > 0])
    sig_r = float(1.4826 * np.median(np.abs(lr - np.median(lr)))) if len(lr) else 0.1
    ft = false_tracks(records)
    table, measured = fit_track_table(pt, weather)
    model = SurrogateSensorModel(
        px50_px=ref["px50_px"], scale_px=ref["scale_px"], p_max=ref["p_max"],
        below_horizon=adj_b, weather=tuple(wadj), sigma_angle_px=max(sig_a, 0.1),
        sigma_log_range=max(sig_r, 0.01),
        false_alarms_per_frame=float(ft["false_track_outputs_per_frame"] or 0.0),
        latency_s=1.0 / CAMERA_RATE_HZ, max_missed_frames=int(max_missed), table=table,
        source="fit to `visafe-sim eval-detector` (rendered AirTrack-style detector)",
    )
    fit = {"reference": ref, "below_horizon": below, "weather": wfits,
           "range_log_bias": float(np.median(lr)) if len(lr) else None,
           "angle_samples": int(len(errs)), "range_samples": int(len(lr)),
           "measured_p_track": measured}
    return model, fit
