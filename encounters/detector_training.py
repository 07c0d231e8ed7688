"""Training and evaluation of the AirTrack-style detector; the surrogate's calibration.

The CLI entries are ``visafe-sim train-detector`` and ``visafe-sim eval-detector``.

Training (CPU by default; ``--device cuda`` where a GPU is lent): the heatmap detector on
random 160 x 160 sub-crops of the rendered training crops (:mod:`encounters.detection_data`)
with CenterNet's focal loss on the centre heatmap and L1 losses on box size, centre offset,
track offset and log distance at the centre cell; then the crop classifier on the
detector's own candidates on the same crops (hard negatives) and jittered true targets.
The weights and a JSON record (seed, command line, data set, losses, wall time) go to
``visafe/detection/weights/``.

Evaluation: held-out sequences (scene seed :data:`~encounters.detection_data.EVAL_SCENE_SEEDS`,
other geometry seeds, every preset including the never-trained
:data:`~encounters.detection_data.HELD_OUT_WEATHER`) through the full
:class:`~visafe.detection.AirTrackDetector`; see :func:`evaluate`.
"""

from __future__ import annotations

import argparse
import json
import math
import platform as _platform
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from encounters.detection_data import (
    EVAL_SCENE_SEEDS,
    HELD_OUT_WEATHER,
    DetectionDataError,
    EvalFrame,
    TrainingSetConfig,
    build_training_set,
    check_weather,
    eval_sequences_cached,
)
from renderer.weather import PRESET_NAMES

if TYPE_CHECKING:  # torch and the detector load lazily: the CLI starts without them
    import torch

    from visafe.detection.detector import AirTrackDetector, DetectorConfig
    from visafe.detection.model import HeatmapDetector

Log = Callable[[str], None]


# ---------------------------------------------------------------------------- training


@dataclass(frozen=True)
class TrainConfig:
    """Settings of :func:`train`.

    Attributes:
        data: the training set.
        seed: seed of the initialisation and the batches.
        steps: detector optimisation steps (fewer if ``time_budget_s`` runs out).
        batch: crops per detector step.
        crop_px: side of the training sub-crops, px (multiple of 8).
        lr: Adam learning rate (cosine decay to 5 %).
        widths: detector widths (see :class:`~visafe.detection.model.HeatmapDetector`).
        classifier_steps: classifier optimisation steps.
        classifier_width: classifier width.
        classifier_large_weight: sampling weight of the positives of targets of at least
            :data:`LARGE_TARGET_PX` (near targets: rarer in the crops, and the ones whose
            miss matters most), relative to the other samples; 1 = uniform draws.
        classifier_cosine_lr: cosine decay of the classifier's learning rate (else constant).
        The defaults are the recipe of the shipped weights (with ``--alignment similarity``);
        the evening retrain of 2026-12-13 (not shipped, see airtrack.json) used
        ``--pairs-per-preset 200 --classifier-steps 3000 --classifier-width 16
        --classifier-large-weight 3 --classifier-cosine-lr``.
        time_budget_s: wall-time budget of the detector's optimisation, s.
        threads: torch CPU threads.
        device: torch device ("cpu" or "cuda").
    """

    data: TrainingSetConfig = field(default_factory=TrainingSetConfig)
    seed: int = 0
    steps: int = 4000
    batch: int = 24
    crop_px: int = 160
    lr: float = 3e-3
    widths: tuple[int, int, int] = (8, 16, 32)
    classifier_steps: int = 800
    classifier_width: int = 8
    classifier_large_weight: float = 1.0
    classifier_cosine_lr: bool = False
    time_budget_s: float = 1200.0
    threads: int = 1
    device: str = "cpu"


class _Data:
    """The training crops in memory, with the batch sampler."""

    def __init__(self, path: Path, val_fraction: float, rng: np.random.Generator) -> None:
        d = np.load(path)
        self.images = d["images"]
        self.stats = d["stats"]
        self.center = d["center"]
        self.prev = d["prev_center"]
        self.wh = d["wh"]
        self.range_m = d["range_m"]
        self.size_px = d["size_px"]
        self.has = d["has_target"]
        self.above = d["above"]
        n = len(self.images)
        perm = rng.permutation(n)
        n_val = int(round(val_fraction * n))
        self.val = np.sort(perm[:n_val])
        self.train = np.sort(perm[n_val:])

    def normalized(self, i: int) -> np.ndarray:
        """(2, S, S) float32 crop ``i`` normalised with its frame's statistics."""
        m, s = self.stats[i]
        return (self.images[i].astype(np.float32) - m) / s

    def batch(self, rng: np.random.Generator, n: int, side: int) -> tuple[np.ndarray, list]:
        """(n, 2, side, side) inputs and per-crop target dicts (or None)."""
        idx = rng.choice(self.train, n)
        full = self.images.shape[-1]
        x = np.empty((n, 2, side, side), np.float32)
        tgts = []
        for b, i in enumerate(idx):
            img = self.normalized(int(i))
            if self.has[i]:
                c = self.center[i]
                lo = np.clip(np.ceil(c - side + 8), 0, full - side)
                hi = np.clip(np.floor(c - 8), 0, full - side)
                o = np.array([rng.integers(int(lo[k]), int(max(hi[k], lo[k])) + 1) for k in (0, 1)])
            else:
                o = rng.integers(0, full - side + 1, 2)
            crop = img[:, o[1] : o[1] + side, o[0] : o[0] + side]
            gain = rng.uniform(0.8, 1.25)
            crop = crop * gain + rng.normal(0.0, 0.1)
            flip = rng.random() < 0.5
            if flip:
                crop = crop[:, :, ::-1]
            x[b] = crop
            t = None
            if self.has[i]:
                c = self.center[i] - o
                p = self.prev[i] - o
                if 0 <= c[0] < side and 0 <= c[1] < side:
                    if flip:
                        c = np.array([side - 1 - c[0], c[1]])
                        p = np.array([side - 1 - p[0], p[1]])
                    t = {"c": c, "p": p, "wh": self.wh[i], "r": float(self.range_m[i])}
            tgts.append(t)
        return x, tgts


def _targets(tgts: list, side: int) -> tuple[torch.Tensor, ...]:
    """Heatmap (B, 1, g, g), regression (B, 6, g, g), mask and log range (B, g, g)."""
    import torch

    from visafe.detection.model import RANGE_REF_M, STRIDE

    g = side // STRIDE
    b = len(tgts)
    heat = np.zeros((b, 1, g, g), np.float32)
    reg = np.zeros((b, 6, g, g), np.float32)
    mask = np.zeros((b, g, g), np.float32)
    logr = np.zeros((b, g, g), np.float32)
    jj, ii = np.meshgrid(np.arange(g) + 0.5, np.arange(g) + 0.5)
    for n, t in enumerate(tgts):
        if t is None:
            continue
        cu, cv = (t["c"][0] + 0.5) / STRIDE, (t["c"][1] + 0.5) / STRIDE
        j, i = min(int(cu), g - 1), min(int(cv), g - 1)
        sigma = max(0.6, float(np.hypot(*t["wh"])) / STRIDE / 4.0)
        heat[n, 0] = np.exp(-((jj - cu) ** 2 + (ii - cv) ** 2) / (2.0 * sigma**2))
        heat[n, 0, i, j] = 1.0
        reg[n, :, i, j] = [*np.log(np.maximum(t["wh"], 1.0)), cu - j, cv - i,
                           *((t["p"] - t["c"]) / STRIDE)]
        mask[n, i, j] = 1.0
        logr[n, i, j] = math.log(max(t["r"], 1.0) / RANGE_REF_M)
    return (torch.from_numpy(heat), torch.from_numpy(reg), torch.from_numpy(mask),
            torch.from_numpy(logr))


def detector_loss(
    out: torch.Tensor, heat: torch.Tensor, reg: torch.Tensor, mask: torch.Tensor,
    logr: torch.Tensor,
) -> tuple[torch.Tensor, dict[str, float]]:
    """CenterNet loss: focal heatmap loss + L1 size (0.2), offset, track (0.5), distance (0.5)."""
    import torch

    p = torch.sigmoid(out[:, 0:1]).clamp(1e-4, 1.0 - 1e-4)
    pos = (heat >= 1.0).float()
    neg = 1.0 - pos
    n_pos = pos.sum().clamp(min=1.0)
    l_pos = -(torch.log(p) * (1.0 - p) ** 2 * pos).sum()
    l_neg = -(torch.log(1.0 - p) * p**2 * (1.0 - heat) ** 4 * neg).sum()
    l_heat = (l_pos + l_neg) / n_pos
    m = mask[:, None]
    n_m = mask.sum().clamp(min=1.0)
    l1 = (out[:, 1:7] - reg).abs() * m
    l_size = l1[:, 0:2].sum() / n_m
    l_off = l1[:, 2:4].sum() / n_m
    l_trk = l1[:, 4:6].sum() / n_m
    l_dist = ((out[:, 7] - logr).abs() * mask).sum() / n_m
    total = l_heat + 0.2 * l_size + l_off + 0.5 * l_trk + 0.5 * l_dist
    parts = {k: float(v.detach()) for k, v in (("heat", l_heat), ("size", l_size),
                                               ("offset", l_off), ("track", l_trk),
                                               ("dist", l_dist))}
    return total, parts


LARGE_TARGET_PX = 20.0
"""Targets at least this size (f l / d, px) are up-weighted in the classifier's training."""


def _classifier_samples(
    net: HeatmapDetector, data: _Data, idx: np.ndarray, rng: np.random.Generator,
    device: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crops (N, 2, 32, 32), labels (N,) and target size (N,) px (NaN: negative)."""
    import torch

    from visafe.detection.classifier import crop_side_px, extract_crops
    from visafe.detection.model import decode

    xs: list[np.ndarray] = []
    ys: list[float] = []
    sz: list[float] = []
    fused = net.fused().to(device)
    for i in idx:
        x = data.normalized(int(i))
        with torch.inference_mode():
            out = fused(torch.from_numpy(x)[None].to(device)).cpu()
        cand = decode(out, 0.05, 8)
        c_t = data.center[i] if data.has[i] else None
        gate = max(4.0, 0.5 * float(np.max(data.wh[i]))) if data.has[i] else 0.0
        centers, sides, labels = [], [], []
        for k in range(len(cand)):
            pos = c_t is not None and float(np.linalg.norm(cand.center_px[k] - c_t)) <= gate
            centers.append(cand.center_px[k])
            sides.append(crop_side_px(cand.box_wh_px[k : k + 1])[0])
            labels.append(1.0 if pos else 0.0)
        if c_t is not None:
            for _ in range(2):
                centers.append(c_t + rng.normal(0.0, 1.0, 2))
                wh = data.wh[i] * math.exp(rng.normal(0.0, 0.2))
                sides.append(crop_side_px(wh[None])[0])
                labels.append(1.0)
        for _ in range(2):
            c = rng.uniform(8, x.shape[-1] - 8, 2)
            if c_t is not None and np.linalg.norm(c - c_t) < 3 * gate + 8:
                continue
            centers.append(c)
            sides.append(float(rng.uniform(24.0, 60.0)))
            labels.append(0.0)
        if centers:
            xs.append(extract_crops(x, np.array(centers), np.array(sides)))
            ys.extend(labels)
            s_t = float(data.size_px[i]) if c_t is not None else math.nan
            sz.extend(s_t if lab > 0.5 else math.nan for lab in labels)
    return np.concatenate(xs), np.asarray(ys, np.float32), np.asarray(sz, np.float32)


def _validate_pipeline(net: HeatmapDetector, clf: Any, data: _Data, heat_thr: float,
                       cls_thr: float) -> dict[str, float]:
    """Measure the detection rate and false detections per crop on the validation crops.

    Detector + classifier per 224-px crop; the full-frame evaluation is :func:`evaluate`.
    """
    import torch

    from visafe.detection.classifier import crop_side_px, extract_crops
    from visafe.detection.model import decode

    fused = net.fused()
    hits = n_t = false = 0
    for i in data.val:
        x = data.normalized(int(i))
        with torch.inference_mode():
            cand = decode(fused(torch.from_numpy(x)[None]), heat_thr, 20)
        keep = np.zeros(0, bool)
        if len(cand):
            keep = clf.probability(extract_crops(x, cand.center_px,
                                                 crop_side_px(cand.box_wh_px))) >= cls_thr
        kept = cand.center_px[keep] if len(cand) else np.zeros((0, 2))
        if data.has[i]:
            n_t += 1
            gate = max(5.0, 0.6 * float(np.max(data.wh[i])))
            d = np.linalg.norm(kept - data.center[i], axis=1) if len(kept) else np.zeros(0)
            hits += int(np.any(d <= gate))
            false += int(np.sum(d > gate))
        else:
            false += len(kept)
    return {"val_crop_detection_rate": hits / max(n_t, 1),
            "val_false_detections_per_crop": false / max(len(data.val), 1),
            "val_crops": int(len(data.val))}


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train` produced.

    Attributes:
        weights_path: the weights file.
        record_path: the JSON record beside it.
        record: its content.
    """

    weights_path: Path
    record_path: Path
    record: dict[str, Any]


def train(
    config: TrainConfig,
    out: Path | None = None,
    cache_dir: Path | None = None,
    command_line: str = "",
    log: Log = print,
) -> TrainResult:
    """Render (or reuse) the training set, train detector and classifier, write the weights."""
    import torch
    from torch import nn

    from visafe.detection.classifier import CropClassifier
    from visafe.detection.detector import DEFAULT_WEIGHTS, DetectorConfig
    from visafe.detection.model import HeatmapDetector

    t_all = time.time()
    torch.set_num_threads(int(config.threads))
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(1,)))
    path = build_training_set(config.data, cache_dir, log)
    t_data = time.time() - t_all
    data = _Data(path, 0.1, rng)
    log(f"train: {len(data.train)} training crops, {len(data.val)} validation crops "
        f"({int(data.has.sum())} with a target)")
    dev = torch.device(config.device)
    net = HeatmapDetector(config.widths).to(dev)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=1e-5)
    t0 = time.time()
    hist: list[dict[str, float]] = []
    step = 0
    run_avg: dict[str, float] = {}
    while step < config.steps and time.time() - t0 < config.time_budget_s:
        frac = min(1.0, max(step / config.steps, (time.time() - t0) / config.time_budget_s))
        for gparam in opt.param_groups:
            gparam["lr"] = config.lr * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * frac)))
        x, tg = data.batch(rng, config.batch, config.crop_px)
        heat, reg, mask, logr = (t.to(dev) for t in _targets(tg, config.crop_px))
        net.train()
        outp = net(torch.from_numpy(x).to(dev))
        loss, parts = detector_loss(outp, heat, reg, mask, logr)
        opt.zero_grad()
        loss.backward()
        opt.step()
        for k, v in parts.items():
            run_avg[k] = 0.98 * run_avg.get(k, v) + 0.02 * v
        step += 1
        if step % 200 == 0:
            hist.append({"step": step, **{k: round(v, 4) for k, v in run_avg.items()}})
            log(f"train: step {step} {time.time() - t0:.0f} s " +
                " ".join(f"{k} {v:.3f}" for k, v in run_avg.items()))
    t_det = time.time() - t0
    net.eval()
    net_cpu = net.to("cpu")
    # ------------------------------------------------------------------ classifier
    t1 = time.time()
    cx, cy, cs = _classifier_samples(net_cpu, data, data.train, rng, "cpu")
    vx, vy, vs = _classifier_samples(net_cpu, data, data.val, rng, "cpu")
    log(f"classifier: {len(cy)} samples ({int(cy.sum())} positive), {len(vy)} validation")
    clf = CropClassifier(config.classifier_width)
    copt = torch.optim.Adam(clf.parameters(), lr=2e-3)
    pos_w = torch.tensor(max(1.0, float((1 - cy).sum() / max(cy.sum(), 1.0))) ** 0.5)
    bce = nn.BCEWithLogitsLoss(pos_weight=pos_w)
    cxt, cyt = torch.from_numpy(cx), torch.from_numpy(cy)
    w_s = np.where((cy > 0.5) & (np.nan_to_num(cs, nan=0.0) >= LARGE_TARGET_PX),
                   config.classifier_large_weight, 1.0)
    cdf = np.cumsum(w_s) / w_s.sum()
    for s in range(config.classifier_steps):
        if config.classifier_cosine_lr:
            for gparam in copt.param_groups:
                gparam["lr"] = 2e-3 * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(
                    math.pi * s / config.classifier_steps)))
        if config.classifier_large_weight == 1.0:  # the shipped weights' recipe: uniform draws
            b = torch.from_numpy(rng.integers(0, len(cy), 96))
        else:
            b = torch.from_numpy(np.minimum(np.searchsorted(cdf, rng.random(96)), len(cy) - 1))
        xb = cxt[b]
        if rng.random() < 0.5:
            xb = torch.flip(xb, dims=[3])
        xb = xb * float(rng.uniform(0.8, 1.25))
        loss = bce(clf(xb), cyt[b])
        copt.zero_grad()
        loss.backward()
        copt.step()
        if (s + 1) % 200 == 0:
            log(f"classifier: step {s + 1} loss {float(loss):.4f}")
    clf.eval()
    vp = clf.probability(vx)
    thr = 0.5
    val = {
        "classifier_val_recall": float(((vp >= thr) & (vy > 0.5)).sum() / max((vy > 0.5).sum(), 1)),
        "classifier_val_false_pos_rate": float(
            ((vp >= thr) & (vy < 0.5)).sum() / max((vy < 0.5).sum(), 1)
        ),
        "classifier_val_samples": len(vy),
        "classifier_val_recall_per_size_px": {
            f"{lo:g}-{hi:g}": _rate(int(((vp >= thr) & (vy > 0.5) & (vs >= lo) & (vs < hi)).sum()),
                                    int(((vy > 0.5) & (vs >= lo) & (vs < hi)).sum()))
            for lo, hi in ((0, 5), (5, 10), (10, 20), (20, 40), (40, math.inf))
        },
    }
    t_clf = time.time() - t1
    val.update(_validate_pipeline(net_cpu, clf, data, DetectorConfig().heat_threshold, thr))
    log("validation: " + json.dumps(val))
    out_dir = Path(out) if out is not None else DEFAULT_WEIGHTS.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    wpath = out_dir / "airtrack.pt"
    det_cfg = DetectorConfig()
    blob = {
        "widths": list(config.widths),
        "detector": net_cpu.state_dict(),
        "classifier_width": config.classifier_width,
        "classifier": clf.state_dict(),
        "config": {"heat_threshold": det_cfg.heat_threshold, "classifier_threshold": thr,
                   "min_hits": det_cfg.tracker.min_hits},
    }
    torch.save(blob, wpath)
    record = {
        "format": "visafe-airtrack-weights",
        "command_line": command_line,
        "seed": config.seed,
        "train_config": _jsonable(asdict(config)),
        "training_set": {"file": path.name, "crops": int(len(data.images)),
                         "with_target": int(data.has.sum()), "key": config.data.key()},
        "held_out_weather": HELD_OUT_WEATHER,
        "detector_steps": step,
        "wall_s": {"data": round(t_data, 1), "detector": round(t_det, 1),
                   "classifier": round(t_clf, 1), "total": round(time.time() - t_all, 1)},
        "loss_history": hist,
        "validation": val,
        "torch": torch.__version__,
        "machine": f"{_platform.machine()} {_platform.processor()} threads={config.threads} "
                   f"device={config.device}",
        "weights_bytes": wpath.stat().st_size,
    }
    rpath = out_dir / "airtrack.json"
    rpath.write_text(json.dumps(record, indent=2) + "\n")
    log(f"train: wrote {wpath} ({record['weights_bytes']} bytes) and {rpath}")
    return TrainResult(wpath, rpath, record)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


# ---------------------------------------------------------------------------- evaluation

SIZE_BINS_PX = (0.0, 3.0, 5.0, 7.0, 10.0, 14.0, 20.0, 40.0, math.inf)
RANGE_BINS_M = (0.0, 100.0, 200.0, 300.0, 500.0, 800.0, math.inf)
CLEAR_PRESETS = ("clear_noon", "clear_morning")
CAMERA_RATE_HZ = 8.0


@dataclass(frozen=True)
class EvalConfig:
    """Settings of :func:`evaluate`.

    Attributes:
        weather: presets evaluated (default: all ten, the held-out one included).
        scene_seed: scene seed (not a training one).
        sequences_per_preset: sequences rendered per preset.
        frames_per_sequence: 8 Hz frames per sequence.
        clear_factor: the clear presets (the goal's condition) get this many times the
            sequences.
        seed: geometry seed (not the training one).
        threads: torch CPU threads.
    """

    weather: tuple[str, ...] = PRESET_NAMES
    scene_seed: int = EVAL_SCENE_SEEDS[0]
    sequences_per_preset: int = 8
    frames_per_sequence: int = 10
    clear_factor: int = 2
    seed: int = 1000
    threads: int = 1

    def __post_init__(self) -> None:
        check_weather(self.weather)
        if self.sequences_per_preset < 1 or self.frames_per_sequence < 3 or self.clear_factor < 1:
            raise DetectionDataError(
                "sequences_per_preset, frames_per_sequence, clear_factor: allowed: >= 1, >= 3, >= 1"
            )


@dataclass(frozen=True)
class FrameRecord:
    """The outcome of one evaluation frame.

    Attributes:
        weather: preset.
        sequence: sequence index within the preset.
        index: frame index within the sequence.
        target: a visible intruder's centre is in the frame.
        platform: its platform ("" if none).
        size_px: its size f l / d, px (NaN without target).
        range_m: its range, m (NaN without target).
        above: it is above the horizon.
        detected: a kept detection lies on it.
        tracked: a confirmed image track lies on it.
        range_pred_m: the track's (else the detection's) predicted range, m (NaN if none).
        center_err_px: (2,) the track's centre error, px (NaN if none).
        false_detections: kept detections on no target.
        false_track_ids: ids of confirmed image tracks on no target.
        candidates: heatmap candidates before the classifier.
        aligned: the frame alignment was accepted.
    """

    weather: str
    sequence: int
    index: int
    target: bool
    platform: str
    size_px: float
    range_m: float
    above: bool
    detected: bool
    tracked: bool
    range_pred_m: float
    center_err_px: tuple[float, float]
    false_detections: int
    false_track_ids: tuple[int, ...]
    candidates: int
    aligned: bool


def _gate_px(label: Any) -> float:
    wh = np.nan_to_num(np.asarray(label.box_wh_px, float), nan=1.0)
    return max(5.0, 0.6 * float(np.max(wh)))


def _score(fr: EvalFrame, detections: Sequence[Any], n_candidates: int, aligned: bool
           ) -> FrameRecord:
    lab = fr.label
    target = bool(lab is not None and lab.visible and lab.center_in_frame)
    c = np.asarray(lab.center_px, float) if target else None
    gate = _gate_px(lab) if target else 0.0
    detected = tracked = False
    rng_pred = math.nan
    err = (math.nan, math.nan)
    n_false = 0
    false_ids: list[int] = []
    for d in detections:
        on = c is not None and float(np.linalg.norm(d.center_px - c)) <= gate
        if on:
            detected = True
            if d.confirmed and not tracked:
                tracked = True
                rng_pred = d.range_m
                err = (float(d.center_px[0] - c[0]), float(d.center_px[1] - c[1]))
            elif math.isnan(rng_pred):
                rng_pred = d.range_m
        else:
            n_false += 1
            if d.confirmed:
                false_ids.append(int(d.track_id))
    return FrameRecord(
        weather=fr.weather, sequence=fr.sequence, index=fr.index, target=target,
        platform=fr.platform if target else "",
        size_px=float(lab.size_px) if target else math.nan,
        range_m=float(lab.range_m) if target else math.nan,
        above=bool(lab.above_horizon) if target else False,
        detected=detected, tracked=tracked, range_pred_m=float(rng_pred), center_err_px=err,
        false_detections=n_false, false_track_ids=tuple(false_ids),
        candidates=int(n_candidates), aligned=bool(aligned),
    )


@dataclass(frozen=True)
class RawFrame:
    """The detector's threshold-independent output on one evaluation frame.

    Attributes:
        frame: the frame's metadata and label (image dropped).
        H_prev_to_cur: (3, 3) frame alignment.
        aligned: the alignment was accepted.
        candidates: heatmap peaks above the recording threshold.
        classifier_prob: (N,) classifier probability of each.
    """

    frame: EvalFrame
    H_prev_to_cur: np.ndarray  # noqa: N815
    aligned: bool
    candidates: Any
    classifier_prob: np.ndarray


RECORD_HEAT_THRESHOLD = 0.1
"""Heatmap threshold of the recorded candidates (every swept threshold is above it)."""


def record_evaluation(
    detector: AirTrackDetector, config: EvalConfig, log: Log = print,
    frame_cache: Path | None = None,
) -> list[RawFrame]:
    """Render the held-out sequences and record the detector's candidates frame by frame.

    A camera's first frame of a sequence yields no pair and is not recorded. With
    ``frame_cache`` the rendered frames are cached there (and reused when present).
    """
    from dataclasses import replace as _replace

    import torch

    torch.set_num_threads(int(config.threads))
    out: list[RawFrame] = []
    t0 = time.time()
    rec_cfg = _replace(detector.config, heat_threshold=RECORD_HEAT_THRESHOLD)
    saved = detector.config
    detector.config = rec_cfg
    try:
        for weather in config.weather:
            n0 = len(out)
            n_seq = config.sequences_per_preset * (
                config.clear_factor if weather in CLEAR_PRESETS else 1
            )
            prev = None
            for fr in eval_sequences_cached(weather, config.scene_seed, n_seq,
                                            config.frames_per_sequence, config.seed,
                                            frame_cache):
                if fr.index > 0 and prev is not None:
                    al, cand, prob, _ = detector.detect_pair(prev, fr.image)
                    meta = _replace(fr, image=np.zeros((0, 0), np.uint8))
                    out.append(RawFrame(meta, al.H_prev_to_cur, bool(al.ok), cand, prob))
                prev = fr.image
            log(f"eval: {weather}: {len(out) - n0} frames, {time.time() - t0:.0f} s")
    finally:
        detector.config = saved
    return out


def replay(raws: Sequence[RawFrame], config: DetectorConfig) -> list[FrameRecord]:
    """Score recorded frames at ``config``'s thresholds (classifier, heatmap, tracker)."""
    from visafe.detection.detector import select_detections
    from visafe.detection.tracker import ImageTracker

    out = []
    tracker = None
    for rf in raws:
        if tracker is None or rf.frame.index == 1:
            tracker = ImageTracker(config.tracker)
        c = rf.candidates
        keep = select_detections(c, rf.classifier_prob, config)
        k = c.take(keep)
        conf = np.sqrt(k.score * rf.classifier_prob[keep])
        dets = tracker.update(k.center_px, k.prev_center_px, k.box_wh_px, conf, k.range_m,
                              rf.H_prev_to_cur)
        out.append(_score(rf.frame, dets, len(c), rf.aligned))
    return out


def _rate(num: int, den: int) -> float | None:
    return None if den == 0 else num / den


def _rows(records: Sequence[FrameRecord], min_hits: int) -> dict[str, Any]:
    tgt = [r for r in records if r.target]
    pt = [r for r in tgt if r.index >= min_hits]
    rel = [abs(r.range_pred_m - r.range_m) / r.range_m for r in tgt
           if r.tracked and math.isfinite(r.range_pred_m)]
    return {
        "frames": len(records),
        "target_frames": len(tgt),
        "pd": _rate(sum(r.detected for r in tgt), len(tgt)),
        "pt": _rate(sum(r.tracked for r in pt), len(pt)),
        "pt_frames": len(pt),
        "range_err_median_rel": float(np.median(rel)) if rel else None,
        "false_det_per_frame": _rate(sum(r.false_detections for r in records), len(records)),
    }


def _binned(records: Sequence[FrameRecord], key: str, edges: Sequence[float], min_hits: int
            ) -> list[dict[str, Any]]:
    rows = []
    tgt = [r for r in records if r.target]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = [r for r in tgt if lo <= getattr(r, key) < hi]
        row = _rows(sel, min_hits)
        row.pop("false_det_per_frame")
        row.pop("frames")
        rows.append({"bin": [lo, hi if math.isfinite(hi) else None], **row})
    return rows


def _false_tracks(records: Sequence[FrameRecord]) -> dict[str, Any]:
    from scipy.stats import chi2

    ids = {(r.weather, r.sequence, t) for r in records for t in r.false_track_ids}
    outputs = sum(len(r.false_track_ids) for r in records)
    n = len(records)
    hours = n / CAMERA_RATE_HZ / 3600.0
    return {
        "frames": n,
        "camera_hours": hours,
        "false_tracks": len(ids),
        "false_track_outputs": outputs,
        "false_track_outputs_per_frame": _rate(outputs, n),
        "hfar_per_camera_hour": (len(ids) / hours) if hours > 0 else None,
        # one-sided 95 % Poisson upper bound on the count (3.0 for none seen)
        "hfar_upper95_per_camera_hour": (
            float(chi2.ppf(0.95, 2 * len(ids) + 2)) / 2.0 / hours
        ) if hours > 0 else None,
    }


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

    from encounters.perception.surrogate import TrackProbabilityTable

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
    from encounters.perception.surrogate import (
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
    ft = _false_tracks(records)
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


def summarize(records: Sequence[FrameRecord], min_hits: int) -> dict[str, Any]:
    """Tables of the evaluation (JSON-ready): overall, per weather/horizon/size/range."""
    by_w = {w: _rows([r for r in records if r.weather == w], min_hits)
            for w in dict.fromkeys(r.weather for r in records)}
    tgt = [r for r in records if r.target]
    by_h = {h: _rows([r for r in tgt if r.above == (h == "above")], min_hits)
            for h in ("above", "below")}
    clear_above = [r for r in tgt if r.weather in CLEAR_PRESETS and r.above]
    haze = [r for r in records if r.weather in ("haze", "light_fog", "low_contrast_rain")]
    return {
        "overall": _rows(records, min_hits),
        "false_tracks": _false_tracks(records),
        "per_weather": by_w,
        "per_horizon": by_h,
        "per_size_px": _binned(tgt, "size_px", SIZE_BINS_PX, min_hits),
        "per_range_m": _binned(tgt, "range_m", RANGE_BINS_M, min_hits),
        "clear_above_per_size_px": _binned(clear_above, "size_px", SIZE_BINS_PX, min_hits),
        "clear_above_ge7px": _rows([r for r in clear_above if r.size_px >= 7.0], min_hits),
        "below_per_size_px": _binned([r for r in tgt if not r.above], "size_px", SIZE_BINS_PX,
                                     min_hits),
        "haze_fog_rain_per_size_px": _binned([r for r in haze if r.target], "size_px",
                                             SIZE_BINS_PX, min_hits),
        "alignment_accepted": _rate(sum(r.aligned for r in records), len(records)),
    }


def _f(v: Any, pct: bool = True) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.0f} %" if pct else f"{v:.3g}"


def markdown_table(summary: dict[str, Any], fit: dict[str, Any], header: str) -> str:
    """Render the evaluation as markdown."""
    lines = [header, ""]
    ft = summary["false_tracks"]
    ref = fit["reference"]
    lines += [
        f"- frames scored: {ft['frames']} "
        f"({ft['camera_hours'] * 3600:.0f} s of one camera at 8 Hz)",
        f"- false image tracks: {ft['false_tracks']} distinct "
        f"({ft['false_track_outputs']} outputs); HFAR {_f(ft['hfar_per_camera_hour'], False)} "
        f"per camera-hour (95 % upper bound {_f(ft['hfar_upper95_per_camera_hour'], False)})",
        f"- logistic fit (for reference; the surrogate uses the binned table), above the "
        f"horizon, clear presets: 50 % at "
        f"{ref['px50_px']:.2f} px, scale {ref['scale_px']:.2f} px, plateau {ref['p_max']:.3f}; "
        f"P(7 px) = {fit['p_track_7px_clear_above']:.3f}",
        "",
        "| condition | frames | target frames | P(detection) | P(track) | median range error "
        "| false detections / frame |",
        "|---|---|---|---|---|---|---|",
    ]

    def row(name: str, r: dict[str, Any]) -> str:
        return (f"| {name} | {r.get('frames', '-')} | {r['target_frames']} | {_f(r['pd'])} | "
                f"{_f(r['pt'])} | {_f(r['range_err_median_rel'])} | "
                f"{_f(r.get('false_det_per_frame'), False)} |")

    op = summary.get("operating_point")
    if op:
        large = (f"; or heatmap >= {op['large_heat_threshold']} with a box of >= "
                 f"{op['large_box_px']:g} px whatever the classifier" if op.get("large_box_px")
                 else "")
        supp = ("; a detection inside a more confident one's box dropped"
                if op.get("suppress_inside_box") else "")
        lines.insert(2, f"- operating point: heatmap >= {op['heat_threshold']}, classifier >= "
                        f"{op['classifier_threshold']}{large}{supp}; track confirmed after "
                        f"{op['min_hits']} detections (P(track) counted from the frame where "
                        "that is possible)")
    lines.append(row("all", summary["overall"]))
    for w, r in summary["per_weather"].items():
        tag = " (held out)" if w == HELD_OUT_WEATHER else ""
        lines.append(row(f"{w}{tag}", r))
    for h, r in summary["per_horizon"].items():
        lines.append(row(f"{h} horizon", r))
    lines.append(row("clear, above, >= 7 px", summary["clear_above_ge7px"]))
    for title, key in (("size (px)", "per_size_px"), ("range (m)", "per_range_m"),
                       ("size (px), clear presets above the horizon", "clear_above_per_size_px"),
                       ("size (px), below the horizon", "below_per_size_px"),
                       ("size (px), haze / fog / rain", "haze_fog_rain_per_size_px")):
        lines += ["", f"| {title} | target frames | P(detection) | P(track) | "
                  "median range error |", "|---|---|---|---|---|"]
        for r in summary[key]:
            lo, hi = r["bin"]
            name = f"{lo:g}-{hi:g}" if hi is not None else f">= {lo:g}"
            lines.append(f"| {name} | {r['target_frames']} | {_f(r['pd'])} | {_f(r['pt'])} | "
                         f"{_f(r['range_err_median_rel'])} |")
    if summary.get("threshold_sweep"):
        lines += ["", "| heatmap | classifier | min hits | P(track) all | clear above >= 7 px | "
                  "clear above 3-7 px | below horizon | false tracks | HFAR / camera-hour |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in summary["threshold_sweep"]:
            lines.append(f"| {r['heat_threshold']} | {r['classifier_threshold']} | "
                         f"{r['min_hits']} | {_f(r['pt_all'])} | {_f(r['pt_clear_above_ge7px'])}"
                         f" | {_f(r['pt_clear_above_3_7px'])} | {_f(r['pt_below'])} | "
                         f"{r['false_tracks']} | {_f(r['hfar_per_camera_hour'], False)} |")
    return "\n".join(lines) + "\n"


def _op(cfg: DetectorConfig) -> dict[str, float]:
    return {"heat_threshold": cfg.heat_threshold, "classifier_threshold": cfg.classifier_threshold,
            "min_hits": cfg.tracker.min_hits, "large_box_px": cfg.large_box_px,
            "large_heat_threshold": cfg.large_heat_threshold,
            "suppress_inside_box": cfg.suppress_inside_box}


SWEEP_HEAT = (0.25, 0.4)
SWEEP_CLASSIFIER = (0.5, 0.7, 0.85, 0.95)
SWEEP_MIN_HITS = (2, 3)


def sweep(raws: Sequence[RawFrame], base: DetectorConfig) -> list[dict[str, Any]]:
    """Probability of track and false tracks over a grid of operating points."""
    from dataclasses import replace as _replace

    rows = []
    for heat in SWEEP_HEAT:
        for cls in SWEEP_CLASSIFIER:
            for mh in SWEEP_MIN_HITS:
                cfg = _replace(base, heat_threshold=heat, classifier_threshold=cls,
                               tracker=_replace(base.tracker, min_hits=mh))
                rec = replay(raws, cfg)
                tgt = [r for r in rec if r.target]
                ca = [r for r in tgt if r.weather in CLEAR_PRESETS and r.above]
                rows.append({
                    **_op(cfg),
                    "pt_all": _rows(rec, mh)["pt"],
                    "pt_clear_above_ge7px": _rows([r for r in ca if r.size_px >= 7.0], mh)["pt"],
                    "pt_clear_above_3_7px": _rows([r for r in ca if 3.0 <= r.size_px < 7.0],
                                                  mh)["pt"],
                    "pt_below": _rows([r for r in tgt if not r.above], mh)["pt"],
                    **{k: v for k, v in _false_tracks(rec).items()
                       if k in ("false_tracks", "hfar_per_camera_hour")},
                })
    return rows


@dataclass(frozen=True)
class EvalResult:
    """What :func:`evaluate` produced.

    Attributes:
        summary: the tables (JSON-ready).
        markdown_path: the markdown table.
        json_path: the JSON (summary, fit, settings).
        calibration_path: the surrogate calibration written (None if not written).
    """

    summary: dict[str, Any]
    markdown_path: Path
    json_path: Path
    calibration_path: Path | None


def evaluate(
    config: EvalConfig,
    out_dir: Path,
    weights: Path | None = None,
    calibration: Path | None | bool = None,
    command_line: str = "",
    log: Log = print,
    thresholds: DetectorConfig | None = None,
    frame_cache: Path | None = None,
) -> EvalResult:
    """Evaluate the detector on held-out renders; write eval.md, eval.json and the calibration.

    Args:
        config: what to render.
        out_dir: where eval.md and eval.json go.
        weights: the weights file (default: the package's).
        calibration: where the surrogate calibration goes (None: the surrogate's default
            file; False: not written).
        command_line: recorded in the JSON.
        log: progress messages.
        thresholds: the operating point (default: the one stored with the weights).
        frame_cache: cache of the rendered evaluation frames (None: render, keep nothing).
    """
    from visafe.detection.detector import AirTrackDetector

    det = AirTrackDetector(weights)
    if thresholds is not None:
        det.config = thresholds
    t0 = time.time()
    raws = record_evaluation(det, config, log, frame_cache)
    return evaluate_recorded(raws, det, config, out_dir, calibration, command_line, log, t0)


def evaluate_recorded(
    raws: Sequence[RawFrame],
    det: AirTrackDetector,
    config: EvalConfig,
    out_dir: Path,
    calibration: Path | None | bool = None,
    command_line: str = "",
    log: Log = print,
    t0: float | None = None,
) -> EvalResult:
    """The part of :func:`evaluate` after the recording: score ``raws`` at ``det.config``."""
    t0 = time.time() if t0 is None else t0
    records = replay(raws, det.config)
    mh, mm = det.config.tracker.min_hits, det.config.tracker.max_missed
    summary = summarize(records, mh)
    summary["operating_point"] = _op(det.config)
    summary["threshold_sweep"] = sweep(raws, det.config)
    model, fit = fit_surrogate(records, mh, mm, config.weather)
    fit["p_track_7px_clear_above"] = float(
        model.p_max / (1.0 + math.exp(-(7.0 - model.px50_px) / model.scale_px))
    )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    header = (f"### Detector evaluation (held-out scene seed {config.scene_seed}, geometry seed "
              f"{config.seed}, {config.sequences_per_preset} sequences x "
              f"{config.frames_per_sequence} frames per preset, x{config.clear_factor} for "
              f"{', '.join(CLEAR_PRESETS)}; `{HELD_OUT_WEATHER}` never trained on)")
    md = markdown_table(summary, fit, header)
    mdp = out_dir / "eval.md"
    mdp.write_text(md)
    cal_path = None
    if calibration is not False:
        from encounters.perception.surrogate import write_surrogate_calibration

        fit_doc = {"eval": asdict(config), "weights": str(det.weights_path), **_jsonable(fit)}
        cal_path = write_surrogate_calibration(
            model, None if calibration is None else Path(calibration), fit_doc
        )
    doc = {"command_line": command_line, "config": _jsonable(asdict(config)),
           "weights": str(det.weights_path), "wall_s": round(time.time() - t0, 1),
           "summary": summary, "surrogate_fit": _jsonable(fit),
           "surrogate_model": model.to_dict(),
           "calibration_path": str(cal_path) if cal_path else None,
           "records": [asdict(r) for r in records]}
    jp = out_dir / "eval.json"
    jp.write_text(json.dumps(_jsonable(doc), indent=2) + "\n")
    log(md)
    log(f"eval: wrote {mdp}, {jp}" + (f", {cal_path}" if cal_path else ""))
    return EvalResult(summary, mdp, jp, cal_path)


# ---------------------------------------------------------------------------- CLI


def add_parser(subparsers: Any) -> None:
    """Register ``train-detector`` and ``eval-detector`` on the CLI's subparsers."""
    d = TrainConfig()
    p = subparsers.add_parser("train-detector", help="render data and train the detector")
    p.add_argument("--seed", type=int, default=d.seed, help="training seed")
    p.add_argument("--steps", type=int, default=d.steps, help="detector steps")
    p.add_argument("--pairs-per-preset", type=int, default=d.data.pairs_per_preset)
    p.add_argument("--alignment", choices=("homography", "similarity"),
                   default=d.data.alignment, help="frame alignment of the training pairs")
    p.add_argument("--time-budget-s", type=float, default=d.time_budget_s,
                   help="wall-time budget of the detector's optimisation, s")
    p.add_argument("--classifier-steps", type=int, default=d.classifier_steps)
    p.add_argument("--classifier-width", type=int, default=d.classifier_width)
    p.add_argument("--classifier-large-weight", type=float, default=d.classifier_large_weight,
                   help="sampling weight of large-target positives (1 = uniform)")
    p.add_argument("--classifier-cosine-lr", action="store_true",
                   help="cosine decay of the classifier's learning rate")
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    p.add_argument("--device", default=d.device, help="torch device (cpu, cuda)")
    p.add_argument("--out", type=Path, help="weights directory (default: the package's)")
    p.add_argument("--cache-dir", type=Path, help="rendered data cache (default: "
                   "$VISAFE_DETECTION_CACHE or ~/.cache/visafe-sim/detection)")
    p.add_argument("--no-nice", action="store_true", help="do not lower the priority (nice 10)")
    e = subparsers.add_parser("eval-detector", help="evaluate the detector on held-out renders "
                              "and calibrate the surrogate")
    c = EvalConfig()
    e.add_argument("--weights", type=Path, help="weights file (default: the package's)")
    e.add_argument("--sequences", type=int, default=c.sequences_per_preset,
                   help="sequences per preset")
    e.add_argument("--frames", type=int, default=c.frames_per_sequence, help="frames per sequence")
    e.add_argument("--clear-factor", type=int, default=c.clear_factor,
                   help="sequence multiplier of the clear presets")
    e.add_argument("--seed", type=int, default=c.seed, help="geometry seed")
    e.add_argument("--scene-seed", type=int, default=c.scene_seed)
    e.add_argument("--weather", nargs="+", default=list(c.weather), help="presets")
    e.add_argument("--threads", type=int, default=c.threads)
    e.add_argument("--out", type=Path, default=Path("out/detector-eval"))
    e.add_argument("--calibration", type=Path, help="surrogate calibration file (default: the "
                   "one the surrogate perception reads)")
    e.add_argument("--frame-cache", type=Path, help="cache the rendered evaluation frames here "
                   "(and reuse them: evaluating other weights then renders nothing)")
    e.add_argument("--no-calibrate", action="store_true", help="do not write the calibration")
    e.add_argument("--heat-threshold", type=float, help="override the stored heatmap threshold")
    e.add_argument("--classifier-threshold", type=float,
                   help="override the stored classifier threshold")
    e.add_argument("--min-hits", type=int, help="override the stored track confirmation count")
    e.add_argument("--large-box-px", type=float, help="override the stored large-box rule: a "
                   "candidate with a box side >= this and a strong heatmap score is kept "
                   "whatever the classifier (0: off)")
    e.add_argument("--large-heat-threshold", type=float,
                   help="override the stored heatmap threshold of the large-box rule")
    e.add_argument("--suppress-inside-box", choices=("on", "off"),
                   help="override the stored suppression of detections inside a stronger one")
    e.add_argument("--store-thresholds", action="store_true",
                   help="store the given thresholds with the weights (the shipped operating point)")
    e.add_argument("--no-nice", action="store_true", help="do not lower the priority (nice 10)")


def _command_line() -> str:
    return "visafe-sim " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _nice(args: argparse.Namespace) -> None:
    import os

    if not getattr(args, "no_nice", False):
        try:
            os.nice(10)
        except OSError:
            pass


def cmd_train_detector(args: argparse.Namespace) -> int:
    """``visafe-sim train-detector``."""
    _nice(args)
    d = TrainConfig()
    cfg = TrainConfig(
        data=TrainingSetConfig(pairs_per_preset=args.pairs_per_preset, alignment=args.alignment),
        seed=args.seed, steps=args.steps, time_budget_s=args.time_budget_s,
        classifier_steps=args.classifier_steps, classifier_width=args.classifier_width,
        classifier_large_weight=args.classifier_large_weight,
        classifier_cosine_lr=args.classifier_cosine_lr, threads=args.threads,
        device=args.device, widths=d.widths,
    )
    train(cfg, args.out, args.cache_dir, _command_line())
    return 0


def cmd_eval_detector(args: argparse.Namespace) -> int:
    """``visafe-sim eval-detector``."""
    _nice(args)
    cfg = EvalConfig(weather=tuple(args.weather), scene_seed=args.scene_seed,
                     sequences_per_preset=args.sequences, frames_per_sequence=args.frames,
                     clear_factor=args.clear_factor,
                     seed=args.seed, threads=args.threads)
    cal: Path | None | bool = False if args.no_calibrate else args.calibration
    from dataclasses import replace as _replace

    from visafe.detection.detector import DEFAULT_WEIGHTS, AirTrackDetector

    base = AirTrackDetector(args.weights).config
    thr = _replace(
        base,
        heat_threshold=base.heat_threshold if args.heat_threshold is None else args.heat_threshold,
        classifier_threshold=(base.classifier_threshold if args.classifier_threshold is None
                              else args.classifier_threshold),
        tracker=_replace(base.tracker, min_hits=base.tracker.min_hits if args.min_hits is None
                         else args.min_hits),
    )
    if args.large_box_px is not None:
        thr = _replace(thr, large_box_px=args.large_box_px)
    if args.large_heat_threshold is not None:
        thr = _replace(thr, large_heat_threshold=args.large_heat_threshold)
    if args.suppress_inside_box is not None:
        thr = _replace(thr, suppress_inside_box=args.suppress_inside_box == "on")
    evaluate(cfg, args.out, args.weights, cal, _command_line(), thresholds=thr,
             frame_cache=args.frame_cache)
    if args.store_thresholds:
        store_thresholds(args.weights or DEFAULT_WEIGHTS, thr, _command_line())
    return 0


def store_thresholds(weights: Path, cfg: DetectorConfig, command_line: str) -> None:
    """Store the operating point ``cfg`` in the weights file and note it in its JSON record."""
    import torch

    weights = Path(weights)
    blob = torch.load(weights, map_location="cpu", weights_only=True)
    blob["config"] = _op(cfg)
    torch.save(blob, weights)
    rec_path = weights.with_suffix(".json")
    if rec_path.is_file():
        rec = json.loads(rec_path.read_text())
        rec["operating_point"] = {**_op(cfg), "set_by": command_line}
        rec_path.write_text(json.dumps(rec, indent=2) + "\n")
