import cv2
import numpy as np
import pytest

from visafe.detection import AirTrackDetector
from visafe.detection.classifier import CROP_PX, CropClassifier, crop_side_px, extract_crops
from visafe.detection.errors import DetectionError
from visafe.detection.model import frame_stats, normalize_pair


def _sky(h=128, w=160):
    return np.linspace(200, 170, h)[:, None].repeat(w, 1).astype(np.uint8)


def test_crops_have_the_classifier_shape_and_follow_the_box():
    x = np.zeros((2, 64, 80), np.float32)
    x[:, 30:34, 40:44] = 5.0
    crops = extract_crops(x, np.array([[41.5, 31.5], [5.0, 5.0]]), np.array([24.0, 24.0]))
    assert crops.shape == (2, 2, CROP_PX, CROP_PX)
    assert crops[0].max() > 1.0 and crops[1].max() == 0.0
    assert crop_side_px(np.array([[4.0, 2.0], [200.0, 10.0]])).tolist() == [24.0, 160.0]
    with pytest.raises(DetectionError, match="x_norm"):
        extract_crops(np.zeros((64, 80), np.float32), np.zeros((1, 2)), np.ones(1))


def test_untrained_classifier_gives_probabilities():
    p = CropClassifier().eval().probability(np.zeros((3, 2, CROP_PX, CROP_PX), np.float32))
    assert p.shape == (3,) and np.all((p > 0) & (p < 1))


def test_shipped_classifier_rejects_an_obvious_false_positive():
    det = AirTrackDetector()
    prev = _sky()
    cur = prev.copy()
    cv2.circle(cur, (100, 60), 5, 30, -1)  # a dark, moving intruder-sized blob
    prev_t = prev.copy()
    cv2.circle(prev_t, (96, 60), 5, 30, -1)
    x = normalize_pair(prev_t, cur, frame_stats(cur))
    crops = extract_crops(x, np.array([[100.0, 60.0], [40.0, 40.0]]), np.array([28.0, 28.0]))
    p_target, p_sky = det.classifier.probability(crops)
    assert p_sky < det.config.classifier_threshold  # empty sky: rejected
    assert p_target > p_sky
