"""``AirTrackDetector``: frame alignment, heatmap detector, crop classifier, image tracker.

Per camera, feed consecutive (H, W) uint8 grayscale frames (1224 x 1024 on the rig) with
their capture times; from the second frame on, each call returns the camera's confirmed
image tracks detected in that frame (:class:`visafe.types.ImageTrack`: box, centre,
confidence, predicted range). Weights ship with the package (``weights/airtrack.pt``, with
``airtrack.json`` beside it recording how they were trained).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from visafe.detection.alignment import Alignment, FrameAligner
from visafe.detection.classifier import CropClassifier, crop_side_px, extract_crops
from visafe.detection.errors import DetectionError
from visafe.detection.model import (
    STRIDE,
    HeatmapDetector,
    RawDetections,
    decode,
    frame_stats,
    normalize_pair,
)
from visafe.detection.tracker import ImageTracker, TrackedDetection, TrackerConfig
from visafe.types import ImageTrack

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "airtrack.pt"


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds of the detection pipeline.

    Attributes:
        heat_threshold: least heatmap score of a candidate.
        classifier_threshold: least crop-classifier probability of a detection.
        large_box_px: a candidate whose predicted box side is at least this and whose
            heatmap score is at least ``large_heat_threshold`` is kept whatever the
            classifier says (near, large targets: the 32-px classifier crop sees them
            worst), px; 0 turns this off.
        large_heat_threshold: see ``large_box_px``.
        suppress_inside_box: drop a detection whose centre lies inside the box of a more
            confident one (the parts of a near, large target).
        top_k: most candidates per frame.
        max_gap_s: a longer gap between frames restarts the camera's tracks, s.
        tracker: image-tracker settings.
    """

    heat_threshold: float = 0.25
    classifier_threshold: float = 0.5
    large_box_px: float = 0.0
    large_heat_threshold: float = 0.7
    suppress_inside_box: bool = False
    top_k: int = 20
    max_gap_s: float = 0.5
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        for key in ("heat_threshold", "classifier_threshold", "large_heat_threshold"):
            v = getattr(self, key)
            if not 0.0 <= v < 1.0:
                raise DetectionError(f"{key}: {v!r}; allowed: [0, 1)")
        if self.top_k < 1:
            raise DetectionError(f"top_k: {self.top_k!r}; allowed: >= 1")
        if not self.large_box_px >= 0.0:
            raise DetectionError(f"large_box_px: {self.large_box_px!r}; allowed: >= 0")


def select_detections(
    cand: RawDetections, prob: np.ndarray, config: DetectorConfig
) -> np.ndarray:
    """(N,) boolean mask of the candidates kept as detections at ``config``'s thresholds.

    Kept: heatmap score >= ``heat_threshold`` and classifier probability >=
    ``classifier_threshold``, or a large box with a strong heatmap score (``large_box_px``);
    then, with ``suppress_inside_box``, those whose centre is inside the box of a more
    confident kept one are dropped.
    """
    prob = np.asarray(prob, float)
    keep = (cand.score >= config.heat_threshold) & (prob >= config.classifier_threshold)
    if config.large_box_px > 0.0 and len(cand):
        keep |= (cand.score >= max(config.large_heat_threshold, config.heat_threshold)) & (
            cand.box_wh_px.max(axis=1) >= config.large_box_px
        )
    if config.suppress_inside_box and int(keep.sum()) > 1:
        idx = np.nonzero(keep)[0]
        idx = idx[np.argsort(-(cand.score[idx] * np.maximum(prob[idx], 1e-3)))]
        alive: list[int] = []
        for i in idx:
            c = cand.center_px[i]
            if any(np.all(np.abs(c - cand.center_px[j]) <= 0.5 * cand.box_wh_px[j])
                   for j in alive):
                keep[i] = False
            else:
                alive.append(int(i))
    return keep


@dataclass(frozen=True)
class FrameResult:
    """Everything the pipeline produced for one frame of one camera.

    Attributes:
        camera_id: camera.
        time_s: capture time, s.
        alignment: previous -> current frame alignment.
        candidates: heatmap peaks before the classifier.
        classifier_prob: (N,) classifier probability of each candidate.
        detections: detections kept, with their image tracks (tentative included).
        tracks: the confirmed image tracks of this frame (what the fusion gets).
    """

    camera_id: int
    time_s: float
    alignment: Alignment
    candidates: RawDetections
    classifier_prob: np.ndarray
    detections: tuple[TrackedDetection, ...]
    tracks: tuple[ImageTrack, ...]


@dataclass
class _CameraState:
    prev: np.ndarray
    time_s: float
    tracker: ImageTracker


class AirTrackDetector:
    """The AirTrack-style pipeline for any number of cameras (one state per camera id).

    Args:
        weights: the weights file (default: the package's ``weights/airtrack.pt``).
        config: thresholds (default: those stored with the weights, else the defaults).
    """

    def __init__(
        self, weights: Path | str | None = None, config: DetectorConfig | None = None
    ) -> None:
        path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
        if not path.is_file():
            raise DetectionError(f"weights: {str(path)!r} not found; allowed: a weights file "
                                 "written by `visafe-sim train-detector`")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        net = HeatmapDetector(tuple(blob["widths"]))
        net.load_state_dict(blob["detector"])
        self.model = net.fused()
        self.classifier = CropClassifier(int(blob["classifier_width"]))
        self.classifier.load_state_dict(blob["classifier"])
        self.classifier.eval()
        if config is None:
            stored = blob.get("config", {})
            d = DetectorConfig()
            config = DetectorConfig(
                heat_threshold=float(stored.get("heat_threshold", 0.25)),
                classifier_threshold=float(stored.get("classifier_threshold", 0.5)),
                large_box_px=float(stored.get("large_box_px", d.large_box_px)),
                large_heat_threshold=float(stored.get("large_heat_threshold",
                                                      d.large_heat_threshold)),
                suppress_inside_box=bool(stored.get("suppress_inside_box",
                                                    d.suppress_inside_box)),
                tracker=TrackerConfig(min_hits=int(stored.get("min_hits", 2))),
            )
        self.config = config
        self.weights_path = path
        self.aligner = FrameAligner()
        self._cams: dict[int, _CameraState] = {}

    def with_config(self, config: DetectorConfig) -> AirTrackDetector:
        """Change the thresholds (and reset every camera)."""
        self.config = config
        self.reset()
        return self

    def reset(self, camera_id: int | None = None) -> None:
        """Forget the previous frame and tracks of one camera (default: all)."""
        if camera_id is None:
            self._cams.clear()
        else:
            self._cams.pop(int(camera_id), None)

    def process(self, camera_id: int, image: np.ndarray, time_s: float) -> list[ImageTrack]:
        """Return the confirmed image tracks of ``camera_id`` in ``image`` (none at first)."""
        res = self.process_frame(camera_id, image, time_s)
        return [] if res is None else list(res.tracks)

    def process_frame(
        self, camera_id: int, image: np.ndarray, time_s: float
    ) -> FrameResult | None:
        """Full result for a frame; None for a camera's first frame (no pair yet)."""
        if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
            raise DetectionError("image: allowed: a (H, W) uint8 grayscale array")
        cam = int(camera_id)
        st = self._cams.get(cam)
        if st is not None and (st.prev.shape != image.shape or time_s <= st.time_s):
            if time_s <= st.time_s:
                raise DetectionError(
                    f"time_s: {time_s!r} for camera {cam}; allowed: > the previous {st.time_s!r}"
                )
            st = None
        if st is not None and time_s - st.time_s > self.config.max_gap_s:
            st.tracker.reset()
        if st is None:
            self._cams[cam] = _CameraState(image, float(time_s), ImageTracker(self.config.tracker))
            return None
        res = self._pair(cam, st, image, float(time_s))
        st.prev, st.time_s = image, float(time_s)
        return res

    def detect_pair(
        self, prev: np.ndarray, cur: np.ndarray
    ) -> tuple[Alignment, RawDetections, np.ndarray, np.ndarray]:
        """(alignment, candidates, classifier probabilities, keep mask) of one frame pair."""
        prev_al, al = self.aligner.align(prev, cur)
        x = normalize_pair(prev_al, cur, frame_stats(cur))
        h, w = cur.shape
        ph, pw = (-h) % STRIDE, (-w) % STRIDE
        xt = torch.from_numpy(x)[None]
        if ph or pw:
            xt = torch.nn.functional.pad(xt, (0, pw, 0, ph), mode="replicate")
        with torch.inference_mode():
            out = self.model(xt)
        cand = decode(out, self.config.heat_threshold, self.config.top_k)
        if len(cand):
            crops = extract_crops(x, cand.center_px, crop_side_px(cand.box_wh_px))
            prob = self.classifier.probability(crops)
        else:
            prob = np.zeros(0)
        keep = select_detections(cand, prob, self.config)
        return al, cand, prob, keep

    def _pair(self, cam: int, st: _CameraState, cur: np.ndarray, time_s: float) -> FrameResult:
        al, cand, prob, keep = self.detect_pair(st.prev, cur)
        kept = cand.take(keep)
        conf = np.sqrt(kept.score * prob[keep])
        dets = st.tracker.update(
            kept.center_px, kept.prev_center_px, kept.box_wh_px, conf, kept.range_m,
            al.H_prev_to_cur,
        )
        tracks = tuple(
            ImageTrack(
                camera_id=cam, time_s=time_s, track_id=d.track_id, center_px=d.center_px,
                box_wh_px=d.box_wh_px, confidence=d.confidence, range_m=d.range_m,
            )
            for d in dets
            if d.confirmed
        )
        return FrameResult(cam, time_s, al, cand, prob, tuple(dets), tracks)


def config_with_thresholds(
    config: DetectorConfig, heat: float | None = None, classifier: float | None = None
) -> DetectorConfig:
    """``config`` with the given thresholds replaced."""
    out = config
    if heat is not None:
        out = replace(out, heat_threshold=float(heat))
    if classifier is not None:
        out = replace(out, classifier_threshold=float(classifier))
    return out
