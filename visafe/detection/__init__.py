"""AirTrack-style vision detection (Ghosh et al., ICRA 2023).

Frame alignment, a heatmap detector with five heads, a crop classifier and an offset-based
image tracker.

Public API: :class:`AirTrackDetector` (per camera: consecutive uint8 frames + time ->
:class:`visafe.types.ImageTrack`), :class:`DetectorConfig`, and the modules' building
blocks. Imports only numpy, OpenCV and torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Alignment": "alignment",
    "AlignmentConfig": "alignment",
    "FrameAligner": "alignment",
    "CropClassifier": "classifier",
    "DEFAULT_WEIGHTS": "detector",
    "AirTrackDetector": "detector",
    "DetectorConfig": "detector",
    "FrameResult": "detector",
    "DetectionError": "errors",
    "HeatmapDetector": "model",
    "RawDetections": "model",
    "ImageTracker": "tracker",
    "TrackedDetection": "tracker",
    "TrackerConfig": "tracker",
}


def __getattr__(name: str) -> Any:  # noqa: ANN401 - lazy exports (PEP 562): torch loads on use
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"visafe.detection.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'visafe.detection' has no attribute {name!r}")


__all__ = [
    "DEFAULT_WEIGHTS",
    "AirTrackDetector",
    "Alignment",
    "AlignmentConfig",
    "CropClassifier",
    "DetectionError",
    "DetectorConfig",
    "FrameAligner",
    "FrameResult",
    "HeatmapDetector",
    "ImageTracker",
    "RawDetections",
    "TrackedDetection",
    "TrackerConfig",
]
