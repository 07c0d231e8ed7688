import numpy as np
import pytest
import torch

from visafe.detection.errors import DetectionError
from visafe.detection.model import N_OUT, STRIDE, HeatmapDetector, decode, normalize_pair


def test_output_shape_has_the_five_heads_on_the_stride_8_grid():
    net = HeatmapDetector().eval()
    with torch.inference_mode():
        out = net(torch.zeros(2, 2, 64, 96))
    assert out.shape == (2, N_OUT, 64 // STRIDE, 96 // STRIDE)
    assert N_OUT == 1 + 2 + 2 + 2 + 1


def test_fused_model_matches_the_trained_one():
    torch.manual_seed(0)
    net = HeatmapDetector()
    net.train()
    with torch.no_grad():
        for _ in range(3):  # give the BatchNorms non-trivial running statistics
            net(torch.randn(4, 2, 32, 40) * 2.0 + 0.5)
    net.eval()
    x = torch.randn(1, 2, 48, 64)
    with torch.inference_mode():
        a = net(x)
        b = net.fused()(x)
    assert torch.allclose(a, b, atol=1e-4)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.fused().modules())


def test_decode_recovers_a_planted_peak():
    out = torch.full((1, N_OUT, 16, 20), -10.0)
    out[0, 1:3] = 0.0
    out[0, 5:8] = 0.0
    out[0, 0, 5, 7] = 3.0
    out[0, 1, 5, 7] = np.log(12.0)
    out[0, 2, 5, 7] = np.log(6.0)
    out[0, 3, 5, 7] = 0.25
    out[0, 4, 5, 7] = 0.75
    out[0, 5, 5, 7] = -1.0  # previous centre one cell (8 px) left
    out[0, 7, 5, 7] = np.log(2.0)
    d = decode(out, 0.5)
    assert len(d) == 1
    np.testing.assert_allclose(d.center_px[0], [8 * 7.25 - 0.5, 8 * 5.75 - 0.5])
    np.testing.assert_allclose(d.box_wh_px[0], [12.0, 6.0], rtol=1e-6)
    np.testing.assert_allclose(d.prev_center_px[0] - d.center_px[0], [-8.0, 0.0], atol=1e-9)
    assert d.range_m[0] == pytest.approx(200.0)
    assert d.score[0] == pytest.approx(1.0 / (1.0 + np.exp(-3.0)))


def test_decode_rejects_a_wrong_shape():
    with pytest.raises(DetectionError, match="allowed"):
        decode(torch.zeros(1, 3, 4, 4), 0.5)


def test_normalize_pair_uses_the_current_frame_statistics():
    cur = np.full((16, 16), 100, np.uint8)
    cur[::2] = 120
    prev = np.full((16, 16), 110, np.uint8)
    x = normalize_pair(prev, cur, (110.0, 10.0))
    assert x.shape == (2, 16, 16) and x.dtype == np.float32
    assert np.allclose(x[0], 0.0)
    assert set(np.unique(x[1])) == {-1.0, 1.0}
