"""Offset-based image tracking (AirTrack): one tracker per camera.

Each detection carries the detector's track offset, its predicted position in the previous
frame (in the aligned previous frame's pixels). Each existing track's last centre is mapped
through the frame alignment into those same pixels; a detection whose predicted previous
position lies within the gate of a track's mapped centre continues that track (greedy, best
first). Detections and tracks left over are then paired, if at all, by the detection's
current centre within a wider motion gate of the track's predicted centre: the mapped
centre plus the track's last image motion per frame (constant image velocity; a fallback
for a poor offset prediction, e.g. a near target crossing faster than the network's
receptive field shows: 50-100 px per frame at 30 m);
any detection still unpaired starts a new tentative track. A track is confirmed after ``min_hits``
detections, is reported only on frames where it is detected, and is deleted after more than
``max_missed`` frames without one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from visafe.detection.alignment import apply_homography
from visafe.detection.errors import DetectionError


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of :class:`ImageTracker`.

    Attributes:
        gate_px: least association gate of the offset-predicted position, px.
        gate_box_factor: the gates grow by this times the larger box side.
        motion_gate_px: gate of the fallback association by current position, px (0: off).
        predict_velocity: the fallback gate is centred on the track's mapped centre plus its
            last image motion per frame (else on the mapped centre).
        min_hits: detections before a track is confirmed (reported).
        max_missed: frames without a detection before a track is deleted.
    """

    gate_px: float = 12.0
    gate_box_factor: float = 0.5
    motion_gate_px: float = 40.0
    predict_velocity: bool = True
    min_hits: int = 2
    max_missed: int = 2

    def __post_init__(self) -> None:
        if self.gate_px <= 0.0:
            raise DetectionError(f"gate_px: {self.gate_px!r}; allowed: > 0")
        if self.min_hits < 1 or self.max_missed < 0:
            raise DetectionError(
                f"min_hits, max_missed: {self.min_hits!r}, {self.max_missed!r}; "
                "allowed: min_hits >= 1, max_missed >= 0"
            )


@dataclass
class _Track:
    track_id: int
    center_px: np.ndarray
    box_wh_px: np.ndarray
    confidence: float
    range_m: float
    hits: int = 1
    missed: int = 0
    matched: bool = True
    velocity_px: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass(frozen=True)
class TrackedDetection:
    """A detection with the image track it was assigned to.

    Attributes:
        track_id: image track id (per camera).
        center_px: (2,) u, v, px.
        box_wh_px: (2,) width, height, px.
        confidence: in [0, 1].
        range_m: predicted range, m.
        hits: detections of the track so far.
        confirmed: the track has at least ``min_hits`` detections.
    """

    track_id: int
    center_px: np.ndarray
    box_wh_px: np.ndarray
    confidence: float
    range_m: float
    hits: int
    confirmed: bool


@dataclass
class ImageTracker:
    """Associates each frame's detections with image tracks by the predicted track offset."""

    config: TrackerConfig = field(default_factory=TrackerConfig)
    _tracks: list[_Track] = field(default_factory=list)
    _next_id: int = 1

    def reset(self) -> None:
        """Forget every track (ids keep increasing)."""
        self._tracks = []

    @property
    def n_tracks(self) -> int:
        """Live tracks (tentative and confirmed)."""
        return len(self._tracks)

    def update(
        self,
        center_px: np.ndarray,
        prev_center_px: np.ndarray,
        box_wh_px: np.ndarray,
        confidence: np.ndarray,
        range_m: np.ndarray,
        H_prev_to_cur: np.ndarray | None = None,  # noqa: N803
    ) -> list[TrackedDetection]:
        """Assign N detections of the current frame; return every detection with its track.

        Args:
            center_px: (N, 2) current centres, px.
            prev_center_px: (N, 2) predicted centres in the aligned previous frame, px.
            box_wh_px: (N, 2) boxes, px.
            confidence: (N,) in [0, 1].
            range_m: (N,) m.
            H_prev_to_cur: (3, 3) frame alignment homography (default: identity).
        """
        c = np.asarray(center_px, dtype=float).reshape(-1, 2)
        p = np.asarray(prev_center_px, dtype=float).reshape(-1, 2)
        wh = np.asarray(box_wh_px, dtype=float).reshape(-1, 2)
        conf = np.asarray(confidence, dtype=float).reshape(-1)
        rng = np.asarray(range_m, dtype=float).reshape(-1)
        n = len(c)
        if not (len(p) == len(wh) == len(conf) == len(rng) == n):
            raise DetectionError("update: center_px, prev_center_px, box_wh_px, confidence, "
                                 "range_m must have the same length N")
        H = np.eye(3) if H_prev_to_cur is None else np.asarray(H_prev_to_cur, float)  # noqa: N806
        det_track = [-1] * n
        if self._tracks and n:
            last = np.array([t.center_px for t in self._tracks])
            last_aligned = apply_homography(H, last)
            pred = last_aligned + (np.array([t.velocity_px for t in self._tracks])
                                   if self.config.predict_velocity else 0.0)
            size = np.array([max(t.box_wh_px) for t in self._tracks])
            grow = self.config.gate_box_factor * np.maximum(size[None, :], wh.max(axis=1)[:, None])
            used: set[int] = set()
            for pos, ref, gate0 in ((p, last_aligned, self.config.gate_px),
                                    (c, pred, self.config.motion_gate_px)):
                if gate0 <= 0.0:
                    continue
                d = np.linalg.norm(pos[:, None, :] - ref[None, :, :], axis=2)  # (N, T)
                pairs = sorted(
                    (float(d[i, k]), int(i), int(k)) for i, k in zip(*np.nonzero(d <= gate0 + grow),
                                                                     strict=True)
                )
                for _, i, k in pairs:
                    if det_track[i] < 0 and k not in used:
                        det_track[i] = k
                        used.add(k)
        aligned_prev = {}
        if self._tracks:
            lp = apply_homography(H, np.array([t.center_px for t in self._tracks]))
            aligned_prev = {id(t): lp[k] for k, t in enumerate(self._tracks)}
        for t in self._tracks:
            t.matched = False
        out = []
        for i in range(n):
            if det_track[i] >= 0:
                t = self._tracks[det_track[i]]
                if t.missed == 0:  # image motion per frame (kept through missed frames)
                    t.velocity_px = c[i] - aligned_prev[id(t)]
                t.hits += 1
                t.missed = 0
            else:
                t = _Track(self._next_id, c[i], wh[i], float(conf[i]), float(rng[i]))
                self._next_id += 1
                self._tracks.append(t)
            t.center_px, t.box_wh_px = c[i].copy(), wh[i].copy()
            t.confidence, t.range_m, t.matched = float(conf[i]), float(rng[i]), True
            out.append(
                TrackedDetection(
                    t.track_id, t.center_px.copy(), t.box_wh_px.copy(), t.confidence,
                    t.range_m, t.hits, t.hits >= self.config.min_hits,
                )
            )
        keep = []
        for t in self._tracks:
            if not t.matched:
                t.missed += 1
                t.center_px = apply_homography(H, t.center_px) + (
                    t.velocity_px if self.config.predict_velocity else 0.0)
            if t.missed <= self.config.max_missed:
                keep.append(t)
        self._tracks = keep
        return out
