"""Frame alignment: cancel the ownship's motion between two consecutive frames.

AirTrack aligns the previous frame onto the current one before the detector sees them, so
that a static background cancels and a moving intruder stands out. The paper used a flow
network on the below-horizon crop; here a classical equivalent: Shi-Tomasi corners of the
previous frame (at half resolution, optionally only below a given image row), pyramidal
Lucas-Kanade flow into the current frame, and a RANSAC homography (the exact model of a
pure camera rotation over the 56-degree field of view; the near ground's parallax falls
out as outliers) or, optionally, a similarity transform. A low-confidence estimate (too
few corners or inliers, or a too large motion) is rejected and the identity is used
instead; the result says so.

Pixels: u right, v down, full-resolution coordinates (1224 x 1024 frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from visafe.detection.errors import DetectionError


@dataclass(frozen=True)
class Alignment:
    """Result of aligning a previous frame onto the current one.

    Attributes:
        H_prev_to_cur: (3, 3) homography taking previous-frame pixels (u, v, 1) to
            current-frame pixels, px (the identity where rejected).
        n_inliers: RANSAC inliers behind the estimate.
        inlier_ratio: inliers / tracked corners, in [0, 1].
        ok: True if the estimate was accepted.
    """

    H_prev_to_cur: np.ndarray  # noqa: N815
    n_inliers: int
    inlier_ratio: float
    ok: bool

    def apply(self, uv_px: np.ndarray) -> np.ndarray:
        """Map (N, 2) or (2,) previous-frame pixels to current-frame pixels, px."""
        return apply_homography(self.H_prev_to_cur, uv_px)


IDENTITY = np.eye(3)


def apply_homography(H: np.ndarray, uv_px: np.ndarray) -> np.ndarray:  # noqa: N803
    """Map (N, 2) or (2,) pixels through the (3, 3) homography ``H``, px."""
    uv = np.asarray(uv_px, dtype=float)
    q = uv @ H[:2, :2].T + H[:2, 2]
    w = uv @ H[2, :2] + H[2, 2]
    return q / np.expand_dims(w, -1)


@dataclass(frozen=True)
class AlignmentConfig:
    """Settings of :class:`FrameAligner`.

    Attributes:
        scale: working scale of the feature tracking (0.5 = half resolution).
        max_corners: corners tracked.
        quality: Shi-Tomasi quality level.
        min_distance_px: least distance between corners at working scale, px.
        min_inliers: fewer inliers than this reject the estimate.
        min_inlier_ratio: a lower inlier ratio rejects the estimate.
        ransac_px: RANSAC reprojection threshold at working scale, px.
        max_shift_px: a displacement of the image centre beyond this rejects the estimate, px.
        homography: fit a homography (else a similarity transform).
    """

    scale: float = 0.5
    max_corners: int = 200
    quality: float = 0.01
    min_distance_px: int = 8
    min_inliers: int = 15
    min_inlier_ratio: float = 0.25
    ransac_px: float = 1.5
    max_shift_px: float = 250.0
    homography: bool = True


class FrameAligner:
    """Estimates the previous -> current warp of two grayscale frames and warps the previous."""

    def __init__(self, config: AlignmentConfig | None = None) -> None:
        self.config = config if config is not None else AlignmentConfig()
        if not 0.0 < self.config.scale <= 1.0:
            raise DetectionError(f"scale: {self.config.scale!r}; allowed: (0, 1]")

    def estimate(self, prev: np.ndarray, cur: np.ndarray, top_row: int = 0) -> Alignment:
        """Warp of ``prev`` onto ``cur`` (both (H, W) uint8), from corners below ``top_row``."""
        _check_pair(prev, cur)
        c = self.config
        if c.scale != 1.0:
            size = (int(round(prev.shape[1] * c.scale)), int(round(prev.shape[0] * c.scale)))
            p_s = cv2.resize(prev, size, interpolation=cv2.INTER_AREA)
            c_s = cv2.resize(cur, size, interpolation=cv2.INTER_AREA)
        else:
            p_s, c_s = prev, cur
        mask = None
        if top_row > 0:
            mask = np.zeros(p_s.shape, np.uint8)
            mask[int(top_row * c.scale) :, :] = 255
        pts = cv2.goodFeaturesToTrack(
            p_s, c.max_corners, c.quality, c.min_distance_px, mask=mask, blockSize=5
        )
        if pts is None or len(pts) < c.min_inliers:
            return Alignment(IDENTITY.copy(), 0, 0.0, False)
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(
            p_s, c_s, pts, None, winSize=(21, 21), maxLevel=3,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
        )
        good = status.reshape(-1) == 1
        if int(good.sum()) < c.min_inliers:
            return Alignment(IDENTITY.copy(), int(good.sum()), 0.0, False)
        src = pts.reshape(-1, 2)[good]
        dst = nxt.reshape(-1, 2)[good]
        if c.homography:
            M, inl = cv2.findHomography(  # noqa: N806
                src, dst, cv2.RANSAC, c.ransac_px, maxIters=500, confidence=0.995
            )
        else:
            M, inl = cv2.estimateAffinePartial2D(  # noqa: N806
                src, dst, method=cv2.RANSAC, ransacReprojThreshold=c.ransac_px, maxIters=500
            )
        if M is None or inl is None:
            return Alignment(IDENTITY.copy(), 0, 0.0, False)
        n_in = int(inl.sum())
        ratio = n_in / float(len(src))
        H = np.eye(3)  # noqa: N806
        H[: M.shape[0]] = M
        S = np.diag([c.scale, c.scale, 1.0])  # noqa: N806
        H = np.linalg.inv(S) @ H @ S  # noqa: N806 - to full-resolution pixels
        H /= H[2, 2]
        centre = np.array([prev.shape[1] / 2.0, prev.shape[0] / 2.0])
        shift = float(np.linalg.norm(apply_homography(H, centre) - centre))
        ok = n_in >= c.min_inliers and ratio >= c.min_inlier_ratio and shift <= c.max_shift_px
        return Alignment(H if ok else IDENTITY.copy(), n_in, ratio, bool(ok))

    @staticmethod
    def warp(prev: np.ndarray, alignment: Alignment) -> np.ndarray:
        """``prev`` warped into the current frame's pixels ((H, W) uint8, border replicated)."""
        if not alignment.ok:
            return prev
        h, w = prev.shape
        return cv2.warpPerspective(
            prev, alignment.H_prev_to_cur, (w, h), flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )

    def align(
        self, prev: np.ndarray, cur: np.ndarray, top_row: int = 0
    ) -> tuple[np.ndarray, Alignment]:
        """(previous frame warped onto the current one, the alignment)."""
        a = self.estimate(prev, cur, top_row)
        return self.warp(prev, a), a


def _check_pair(prev: np.ndarray, cur: np.ndarray) -> None:
    for name, img in (("prev", prev), ("cur", cur)):
        if not isinstance(img, np.ndarray) or img.ndim != 2 or img.dtype != np.uint8:
            raise DetectionError(f"{name}: allowed: a (H, W) uint8 grayscale image")
    if prev.shape != cur.shape:
        raise DetectionError(f"prev, cur: shapes differ ({prev.shape} vs {cur.shape})")
