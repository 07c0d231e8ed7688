"""The shipped ViSafe stack as implementations of the role interfaces.

- ``airtrack`` (detector): :class:`visafe.detection.AirTrackDetector` (frame alignment,
  heatmap CNN, crop classifier, offset-based image tracker), torch on the CPU.
- ``multiview`` (tracker): :class:`visafe.fusion.MultiViewTracker` (two constant-velocity
  Kalman filters per intruder track, several cameras).
- ``cbf-qp`` (avoidance): :class:`visafe.control.SafetyFilter` (the CBF-QP on OSQP). The
  nominal input it certifies is the route follower's (:class:`visafe.control.NominalController`),
  which stays with the mission, outside the avoidance role.

Each adapter only forwards: its output is the built-in part's own (tests check it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from visafe.stack.messages import (
    AvoidanceCommand,
    AvoidanceSetup,
    CameraFrame,
    DetectorSetup,
    TrackerSetup,
)
from visafe.stack.protocols import API_VERSION
from visafe.types import CameraModel, ImageTrack, IntruderEstimate, Odometry


class AirTrackDetectorPart:
    """``airtrack``: the AirTrack-style detector behind the detector interface.

    The wrapped detector keeps each camera's previous frame and image tracks itself. When the
    ``previous`` frame passed is the one it saw last for that camera (same capture time), only
    ``current`` is processed, exactly as calling ``AirTrackDetector.process`` frame by frame;
    otherwise the camera is restarted from ``previous`` (or from ``current`` when it is None).
    """

    api_version = API_VERSION

    def __init__(self, setup: DetectorSetup) -> None:
        from visafe.detection import AirTrackDetector

        self.detector = AirTrackDetector(setup.model_path or None)
        self._last_time_s: dict[int, float] = {}

    def detect(
        self, camera: CameraModel, previous: CameraFrame | None, current: CameraFrame, time_s: float
    ) -> list[ImageTrack]:
        """The confirmed image tracks of ``camera`` in ``current`` (none on a first frame)."""
        cam = int(camera.camera_id)
        if previous is None or self._last_time_s.get(cam) != previous.time_s:
            self.detector.reset(cam)
            if previous is not None:
                self.detector.process(cam, previous.image, previous.time_s)
        self._last_time_s[cam] = current.time_s
        return self.detector.process(cam, current.image, current.time_s)

    @property
    def min_hits(self) -> int:
        """Detections before an image track is reported (the weights' operating point)."""
        return int(self.detector.config.tracker.min_hits)

    def reset(self) -> None:
        """Forget every camera's frame and image tracks."""
        self.detector.reset()
        self._last_time_s.clear()


class MultiViewTrackerPart:
    """``multiview``: the multi-view Kalman fusion behind the tracker interface."""

    api_version = API_VERSION

    def __init__(self, setup: TrackerSetup) -> None:
        from visafe.fusion import MultiViewTracker

        self.tracker = MultiViewTracker(list(setup.cameras), setup.fusion_noise,
                                        frame_period_s=setup.frame_period_s,
                                        coast_out_of_view_s=setup.coast_out_of_view_s)

    def track(
        self, image_tracks: Sequence[ImageTrack], odometry: Odometry, time_s: float
    ) -> list[IntruderEstimate]:
        """``MultiViewTracker.update``: every live track's estimate at ``time_s``."""
        return self.tracker.update(image_tracks, odometry, time_s)

    def uncertainty(self) -> dict[int, tuple[float, float, float]]:
        """Each live track's 1-sigma (range m, azimuth rad, elevation rad), by track id.

        From the filters' covariances at the latest fusion step (the states predicted there,
        else those of the last update). Not part of the tracker interface: the replay recorder
        reads it where a tracker has it.
        """
        out: dict[int, tuple[float, float, float]] = {}
        for track in self.tracker.tracks:
            angle = track.angle_now if track.angle_now is not None else track.angle
            rng = track.range_now if track.range_now is not None else track.range
            out[track.track_id] = (math.sqrt(max(rng.P[0, 0], 0.0)),
                                   math.sqrt(max(angle.P[0, 0], 0.0)),
                                   math.sqrt(max(angle.P[1, 1], 0.0)))
        return out

    def reset(self) -> None:
        """Forget every track, link and odometry sample."""
        self.tracker.reset()


class CbfQpAvoidance:
    """``cbf-qp``: the CBF-QP safety filter behind the avoidance interface.

    ``reset`` keeps the QPs: the filter's answers do not depend on its warm-start history.
    """

    api_version = API_VERSION

    def __init__(self, setup: AvoidanceSetup) -> None:
        from visafe.control import SafetyFilter

        self.safety_filter = SafetyFilter(setup.cbf, setup.limits, slack_weight=setup.slack_weight,
                                          variant=setup.variant)

    def certify(
        self,
        estimates: Sequence[IntruderEstimate],
        odometry: Odometry,
        u_nom: np.ndarray,
        time_s: float,
    ) -> AvoidanceCommand:
        """``SafetyFilter.certify``; the CertifiedCommand is the answer's ``detail``."""
        c = self.safety_filter.certify(estimates, odometry, u_nom)
        return AvoidanceCommand(u_safe=c.u_safe, status=c.status, active=c.active, detail=c)

    def reset(self) -> None:
        """Nothing to forget (see the class docstring)."""
