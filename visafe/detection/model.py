"""The fully convolutional heatmap detector (CenterNet-style heads on a small backbone).

Input: the previous frame aligned onto the current one and the current frame, stacked as
two channels at full resolution (1, 2, H, W), H and W multiples of :data:`STRIDE`, both
normalised by the current frame's mean and standard deviation (:func:`normalize_pair`).
Output, per cell of the stride-8 grid (H/8, W/8), eight channels:

- 0: centre heatmap logit;
- 1, 2: log box width and height, ln(px);
- 3, 4: centre offset within the cell, in cells (the centre is at (j + dx, i + dy) cells,
  i.e. u = 8 (j + dx) - 0.5 px);
- 5, 6: track offset: (previous-frame centre - current centre) / 8, in cells, the previous
  centre in the aligned previous frame's pixels;
- 7: log distance, ln(range / 100 m).

The backbone is six 3x3 convolutions (two channels -> 8 -> 16 -> 16 -> 32 -> 32 -> 32, three
of them strided, the last dilated): about 0.45 GMAC per 1224 x 1024 frame pair, sized for at
least 8 Hz per camera on one core of the development CPU (benchmarks/bench_detector.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from visafe.detection.errors import DetectionError

STRIDE = 8
N_OUT = 8
RANGE_REF_M = 100.0
"""The log-distance head predicts ln(range / RANGE_REF_M)."""


def _block(c_in: int, c_out: int, stride: int = 1, dilation: int = 1) -> list[nn.Module]:
    return [
        nn.Conv2d(c_in, c_out, 3, stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    ]


class HeatmapDetector(nn.Module):
    """The five-head detector; ``forward`` maps (B, 2, H, W) to (B, 8, H/8, W/8)."""

    def __init__(self, widths: tuple[int, int, int] = (8, 16, 32)) -> None:
        super().__init__()
        c1, c2, c3 = widths
        self.widths = tuple(int(c) for c in widths)
        self.backbone = nn.Sequential(
            *_block(2, c1, 2),
            *_block(c1, c2, 2),
            *_block(c2, c2),
            *_block(c2, c3, 2),
            *_block(c3, c3),
            *_block(c3, c3, 1, 2),
        )
        self.head = nn.Conv2d(c3, N_OUT, 1)
        nn.init.constant_(self.head.bias, 0.0)
        with torch.no_grad():
            self.head.bias[0] = -4.6  # prior: centres are rare (sigmoid ~ 0.01)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 2, H, W) normalised frames -> (B, 8, H/8, W/8) raw head outputs."""
        return self.head(self.backbone(x))

    def fused(self) -> HeatmapDetector:
        """Return a copy with every BatchNorm folded into its convolution (inference only)."""
        m = HeatmapDetector(self.widths)
        m.load_state_dict(self.state_dict())
        m.eval()
        layers = list(m.backbone)
        out: list[nn.Module] = []
        i = 0
        while i < len(layers):
            layer = layers[i]
            if isinstance(layer, nn.Conv2d) and i + 1 < len(layers) and isinstance(
                layers[i + 1], nn.BatchNorm2d
            ):
                out.append(_fold(layer, layers[i + 1]))
                i += 2
            else:
                out.append(layer)
                i += 1
        m.backbone = nn.Sequential(*out)
        return m


def _fold(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    w = conv.weight.detach()
    scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
    fused = nn.Conv2d(
        conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
        conv.dilation, bias=True,
    )
    with torch.no_grad():
        fused.weight.copy_(w * scale[:, None, None, None])
        b = conv.bias.detach() if conv.bias is not None else torch.zeros_like(bn.running_mean)
        fused.bias.copy_((b - bn.running_mean) * scale + bn.bias.detach())
    return fused


def frame_stats(img: np.ndarray) -> tuple[float, float]:
    """(mean, standard deviation) of a (H, W) uint8 frame, from every 4th pixel, DN."""
    sub = img[::4, ::4].astype(np.float32)
    return float(sub.mean()), float(max(sub.std(), 2.0))


def normalize_pair(
    prev_aligned: np.ndarray, cur: np.ndarray, stats: tuple[float, float] | None = None
) -> np.ndarray:
    """(2, H, W) float32 input: (frame - mean) / std with the current frame's statistics."""
    mean, std = stats if stats is not None else frame_stats(cur)
    x = np.stack([prev_aligned, cur]).astype(np.float32)
    x -= mean
    x *= 1.0 / std
    return x


@dataclass(frozen=True)
class RawDetections:
    """Decoded heatmap peaks of one frame pair (N candidates).

    Attributes:
        center_px: (N, 2) u, v of the centres, px.
        box_wh_px: (N, 2) width, height, px.
        score: (N,) heatmap score in [0, 1].
        prev_center_px: (N, 2) predicted centre in the aligned previous frame, px.
        range_m: (N,) predicted range, m.
    """

    center_px: np.ndarray
    box_wh_px: np.ndarray
    score: np.ndarray
    prev_center_px: np.ndarray
    range_m: np.ndarray

    def __len__(self) -> int:
        return int(self.score.shape[0])

    def take(self, keep: np.ndarray) -> RawDetections:
        """Select the candidates ``keep`` (a boolean or index array)."""
        return RawDetections(
            self.center_px[keep], self.box_wh_px[keep], self.score[keep],
            self.prev_center_px[keep], self.range_m[keep],
        )


def decode(out: torch.Tensor, threshold: float, top_k: int = 20) -> RawDetections:
    """Peaks of a (1, 8, h, w) output above ``threshold`` (3 x 3 local maxima, best ``top_k``)."""
    if out.ndim != 4 or out.shape[0] != 1 or out.shape[1] != N_OUT:
        raise DetectionError(f"out: shape {tuple(out.shape)}; allowed: (1, {N_OUT}, h, w)")
    heat = torch.sigmoid(out[0, 0])
    peak = torch.nn.functional.max_pool2d(heat[None, None], 3, 1, 1)[0, 0]
    mask = (heat >= peak) & (heat > threshold)
    idx = torch.nonzero(mask, as_tuple=False)
    if idx.shape[0] > top_k:
        s = heat[idx[:, 0], idx[:, 1]]
        idx = idx[torch.argsort(s, descending=True)[:top_k]]
    i, j = idx[:, 0], idx[:, 1]
    o = out[0, :, i, j].T.detach().numpy().astype(float)  # (N, 8)
    ij = idx.numpy().astype(float)
    center = np.stack([STRIDE * (ij[:, 1] + o[:, 3]) - 0.5, STRIDE * (ij[:, 0] + o[:, 4]) - 0.5], 1)
    wh = np.exp(np.clip(o[:, 1:3], -1.0, 6.0))
    prev = center + STRIDE * o[:, 5:7]
    rng = RANGE_REF_M * np.exp(np.clip(o[:, 7], -4.0, 4.0))
    score = torch.sigmoid(out[0, 0, i, j]).detach().numpy().astype(float)
    return RawDetections(center.reshape(-1, 2), wh.reshape(-1, 2), score, prev.reshape(-1, 2), rng)
