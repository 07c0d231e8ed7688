"""The secondary crop classifier: rejects the heatmap's false positives.

Every candidate of the heatmap detector is cut out of the two normalised input frames (the
aligned previous one and the current one) as a square crop of side ``CROP_SCALE`` times the
predicted box (at least :data:`MIN_CROP_PX`, at most :data:`MAX_CROP_PX`), resized to
:data:`CROP_PX` x :data:`CROP_PX`, and scored by a small CNN: P(aircraft | crop).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torch import nn

from visafe.detection.errors import DetectionError

CROP_PX = 32
MIN_CROP_PX = 24.0
MAX_CROP_PX = 160.0
CROP_SCALE = 2.5


def crop_side_px(box_wh_px: np.ndarray) -> np.ndarray:
    """(N,) side of the crop around boxes (N, 2), px."""
    wh = np.asarray(box_wh_px, dtype=float).reshape(-1, 2)
    return np.clip(CROP_SCALE * wh.max(axis=1), MIN_CROP_PX, MAX_CROP_PX)


def extract_crops(
    x_norm: np.ndarray, centers_px: np.ndarray, sides_px: np.ndarray
) -> np.ndarray:
    """(N, 2, 32, 32) float32 crops of the (2, H, W) normalised pair around ``centers_px``."""
    if x_norm.ndim != 3 or x_norm.shape[0] != 2:
        raise DetectionError(f"x_norm: shape {x_norm.shape}; allowed: (2, H, W)")
    c = np.asarray(centers_px, dtype=float).reshape(-1, 2)
    s = np.asarray(sides_px, dtype=float).reshape(-1)
    out = np.empty((len(c), 2, CROP_PX, CROP_PX), np.float32)
    for n in range(len(c)):
        side = int(round(s[n]))
        for ch in range(2):
            patch = cv2.getRectSubPix(x_norm[ch], (side, side), (float(c[n, 0]), float(c[n, 1])))
            out[n, ch] = cv2.resize(patch, (CROP_PX, CROP_PX), interpolation=cv2.INTER_AREA)
    return out


class CropClassifier(nn.Module):
    """Small CNN: (N, 2, 32, 32) crops -> (N,) logits of P(aircraft)."""

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        w = int(width)
        self.width = w
        self.features = nn.Sequential(
            nn.Conv2d(2, w, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2),
            nn.Conv2d(w, 2 * w, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2),
            nn.Conv2d(2 * w, 2 * w, 3, padding=1), nn.ReLU(inplace=True),
            nn.AdaptiveMaxPool2d(1),
        )
        self.fc = nn.Linear(2 * w, 1)

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        """(N, 2, 32, 32) crops -> (N,) logits."""
        return self.fc(self.features(crops).flatten(1))[:, 0]

    def probability(self, crops: np.ndarray) -> np.ndarray:
        """(N,) P(aircraft) of (N, 2, 32, 32) float32 crops."""
        if len(crops) == 0:
            return np.zeros(0)
        with torch.inference_mode():
            return torch.sigmoid(self(torch.from_numpy(crops))).numpy().astype(float)
