import cv2
import numpy as np
import pytest

from visafe.detection.alignment import FrameAligner
from visafe.detection.errors import DetectionError


def _texture(seed=0, shape=(256, 320)):
    rng = np.random.default_rng(seed)
    img = rng.uniform(0, 255, (shape[0] // 8, shape[1] // 8)).astype(np.float32)
    img = cv2.resize(img, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_alignment_recovers_a_known_shift():
    prev = _texture()
    M = np.array([[1.0, 0.0, 7.0], [0.0, 1.0, -4.0]])
    cur = cv2.warpAffine(prev, M, prev.shape[::-1], borderMode=cv2.BORDER_REFLECT)
    al = FrameAligner().estimate(prev, cur)
    assert al.ok
    np.testing.assert_allclose(al.H_prev_to_cur[:2, 2], [7.0, -4.0], atol=0.5)
    np.testing.assert_allclose(al.H_prev_to_cur[:2, :2], np.eye(2), atol=0.01)
    np.testing.assert_allclose(al.apply(np.array([100.0, 50.0])), [107.0, 46.0], atol=0.6)
    warped = FrameAligner.warp(prev, al)
    inner = (slice(20, -20), slice(20, -20))
    assert np.abs(warped[inner].astype(int) - cur[inner]).mean() < 4.0
    assert np.abs(prev[inner].astype(int) - cur[inner]).mean() > 20.0


def test_featureless_frames_are_rejected_and_left_unwarped():
    sky = np.full((128, 160), 180, np.uint8)
    al = FrameAligner().estimate(sky, sky)
    assert not al.ok
    np.testing.assert_array_equal(al.H_prev_to_cur, np.eye(3))
    assert FrameAligner.warp(sky, al) is sky


def test_bad_input_names_the_argument():
    with pytest.raises(DetectionError, match="prev"):
        FrameAligner().estimate(np.zeros((8, 8), np.float32), np.zeros((8, 8), np.uint8))
