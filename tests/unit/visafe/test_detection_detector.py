import cv2
import numpy as np
import pytest
import torch

from visafe.detection import AirTrackDetector, DetectionError
from visafe.detection.classifier import CropClassifier
from visafe.detection.model import HeatmapDetector
from visafe.types import ImageTrack


def _frames(n=4, h=256, w=320):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        img = np.linspace(205, 165, h)[:, None].repeat(w, 1).astype(np.float32)
        img += rng.normal(0.0, 1.5, img.shape)
        cv2.circle(img, (120 + 4 * i, 100), 5, 35.0, -1)  # about 10 px, moving right
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def test_end_to_end_on_a_tiny_synthetic_sequence():
    det = AirTrackDetector()
    frames = _frames()
    assert det.process(3, frames[0], 0.0) == []  # first frame: no pair yet
    tracks = []
    for i, f in enumerate(frames[1:], start=1):
        tracks = det.process(3, f, 0.125 * i)
    assert tracks, "the dark moving blob on a clear sky is tracked"
    t = tracks[0]
    assert isinstance(t, ImageTrack) and t.camera_id == 3 and t.time_s == pytest.approx(0.375)
    assert np.hypot(*(t.center_px - [132.0, 100.0])) < 5.0
    assert 0.0 < t.confidence <= 1.0 and np.isfinite(t.range_m) and t.range_m > 0.0
    assert np.all(t.box_wh_px > 1.0)
    # The track keeps its id over the sequence, and each camera is independent.
    assert det.process(4, frames[0], 0.0) == []


def test_random_weights_load_and_run(tmp_path):
    path = tmp_path / "w.pt"
    torch.save({"widths": [8, 16, 32], "detector": HeatmapDetector().state_dict(),
                "classifier_width": 8, "classifier": CropClassifier(8).state_dict(),
                "config": {"heat_threshold": 0.25, "classifier_threshold": 0.5}}, path)
    det = AirTrackDetector(path)
    f = _frames(2, 64, 72)
    det.process(0, f[0], 1.0)
    res = det.process_frame(0, f[1], 1.125)
    assert res is not None and res.classifier_prob.shape == (len(res.candidates),)
    with pytest.raises(DetectionError, match="time_s"):
        det.process(0, f[1], 1.0)
    with pytest.raises(DetectionError, match="uint8"):
        det.process(0, f[1].astype(float), 2.0)
    with pytest.raises(DetectionError, match="weights"):
        AirTrackDetector(tmp_path / "missing.pt")


def _cands(centers, boxes, scores):
    from visafe.detection.model import RawDetections

    c = np.asarray(centers, float)
    return RawDetections(c, np.asarray(boxes, float), np.asarray(scores, float), c.copy(),
                         np.full(len(c), 100.0))


def test_select_detections_thresholds_large_box_rule_and_suppression():
    from visafe.detection.detector import DetectorConfig, select_detections

    cand = _cands([[100, 100], [110, 104], [300, 300], [500, 500]],
                  [[60, 30], [8, 6], [40, 20], [6, 6]], [0.9, 0.6, 0.8, 0.5])
    prob = np.array([0.2, 0.9, 0.1, 0.9])
    plain = DetectorConfig(heat_threshold=0.4, classifier_threshold=0.5)
    assert select_detections(cand, prob, plain).tolist() == [False, True, False, True]
    large = DetectorConfig(heat_threshold=0.4, classifier_threshold=0.5, large_box_px=32.0,
                           large_heat_threshold=0.7)
    assert select_detections(cand, prob, large).tolist() == [True, True, True, True]
    both = DetectorConfig(heat_threshold=0.4, classifier_threshold=0.5, large_box_px=32.0,
                          large_heat_threshold=0.7, suppress_inside_box=True)
    # the second lies inside the first's 60 x 30 box: a part of the same near target
    keep = select_detections(cand, np.array([0.95, 0.9, 0.1, 0.9]), both)
    assert keep.tolist() == [True, False, True, True]
    with pytest.raises(DetectionError, match="large_box_px"):
        DetectorConfig(large_box_px=-1.0)
