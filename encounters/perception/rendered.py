"""``rendered`` perception: the full stack. Renderer -> AirTrack-style detector -> fusion.

At every perception tick the active cameras are rendered from the truth (the card's site,
weather and rig), each frame goes through :class:`visafe.detection.AirTrackDetector`, and
the image tracks reach the onboard :class:`visafe.fusion.MultiViewTracker` after the card's
latency. The simulation is lockstep: a slow render or detection slows the run, it never
drops a frame. The pipeline keeps a reduced copy of each frame with its detections so that
:func:`write_rendered_video` can draw detections, image tracks and the fused track.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from aircraft import AircraftState
from encounters.cards import Card
from encounters.perception.pipeline import _Delayed
from encounters.perception.rig import camera_models, card_camera_rig, scene_config
from encounters.perception.surrogate import load_surrogate_model
from visafe.fusion import MultiViewTracker
from visafe.types import ImageTrack, IntruderEstimate, Odometry


@dataclass(frozen=True)
class RecordedFrame:
    """One camera frame as kept for the video.

    Attributes:
        time_s: capture time, s.
        camera_id: the camera.
        image: (H s, W s) uint8 grayscale frame at the video scale s.
        tracks: the detector's image tracks in this frame (full-resolution pixels).
        own: the ownship truth at capture (poses the fused track's projection).
    """

    time_s: float
    camera_id: int
    image: np.ndarray
    tracks: tuple[ImageTrack, ...]
    own: AircraftState


class RenderedPipeline:
    """Renderer + detector + fusion (see the module docstring)."""

    def __init__(self, card: Card, rng: np.random.Generator, latency_ticks: int,
                 video_scale: float = 0.5) -> None:
        from renderer.service import RenderService
        from visafe.detection import AirTrackDetector

        del rng  # the renderer's noise is seeded from the scene and the frame time
        self._cameras = tuple(card.perception.cameras)
        self._platform = card.intruder.platform
        self._service = RenderService(scene_config(card, card.seed), card_camera_rig(card))
        self._detector = AirTrackDetector()
        models = camera_models(card)
        self._tracker = MultiViewTracker([models[c] for c in self._cameras],
                                         load_surrogate_model().fusion_noise(),
                                         frame_period_s=1.0 / card.rates.perception_hz)
        self._delayed = _Delayed(latency_ticks)
        self._scale = video_scale
        self.recorded: list[RecordedFrame] = []
        self.estimates_log: list[tuple[float, tuple[IntruderEstimate, ...]]] = []

    def sense(self, tick: int, time_s: float, own: AircraftState,
              intruders: list[AircraftState]) -> None:
        """Render the active cameras, run the detector on each frame, queue the image tracks."""
        frames = self._service.render(time_s, own, [(self._platform, s) for s in intruders],
                                      cameras=self._cameras)
        tracks: list[ImageTrack] = []
        for frame in frames:
            found = self._detector.process(frame.camera_id, frame.image, time_s)
            tracks.extend(found)
            small = cv2.resize(frame.image, None, fx=self._scale, fy=self._scale,
                               interpolation=cv2.INTER_AREA)
            self.recorded.append(RecordedFrame(time_s, frame.camera_id, small, tuple(found), own))
        self._delayed.push(tick, tracks)

    def estimates(self, tick: int, time_s: float, odometry: Odometry) -> list[IntruderEstimate]:
        """Fuse the image tracks released by now; return (and keep) the confirmed tracks."""
        arrived: list[ImageTrack] = []
        for batch in self._delayed.pop_due(tick):
            arrived.extend(batch)  # type: ignore[arg-type]
        confirmed = [e for e in self._tracker.update(arrived, odometry, time_s) if e.confirmed]
        self.estimates_log.append((time_s, tuple(confirmed)))
        return confirmed

    def close(self) -> None:
        """Release the render window."""
        self._service.close()


def write_rendered_video(pipeline: RenderedPipeline, card: Card, path: Path) -> Path:
    """Write an MP4 of the active cameras side by side, at the frame rate.

    Detector image tracks are drawn as green boxes (id, range), the fused track projected
    into each camera as a red cross (range).
    """
    from renderer.rig import camera_pose, project_ned_points

    rig = card_camera_rig(card)
    by_time: dict[float, list[RecordedFrame]] = {}
    for rec in pipeline.recorded:
        by_time.setdefault(rec.time_s, []).append(rec)
    fused_at = sorted(pipeline.estimates_log, key=lambda x: x[0])
    times = sorted(by_time)
    if not times:
        return path
    s = pipeline._scale
    h, w = by_time[times[0]][0].image.shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"),
                             float(card.rates.perception_hz), (w * len(by_time[times[0]]), h))
    j = 0
    for t in times:
        while j + 1 < len(fused_at) and fused_at[j + 1][0] <= t:
            j += 1
        fused = fused_at[j][1] if fused_at and fused_at[j][0] <= t else ()
        tiles = []
        for rec in sorted(by_time[t], key=lambda r: r.camera_id):
            bgr = cv2.cvtColor(rec.image, cv2.COLOR_GRAY2BGR)
            for it in rec.tracks:
                cu, cv_ = it.center_px * s
                half = np.maximum(it.box_wh_px * s / 2.0, 3.0)
                cv2.rectangle(bgr, (int(cu - half[0]), int(cv_ - half[1])),
                              (int(cu + half[0]), int(cv_ + half[1])), (0, 220, 0), 1)
                cv2.putText(bgr, f"#{it.track_id} {it.range_m:.0f}m", (int(cu + half[0]) + 2, int(cv_)),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 220, 0), 1, cv2.LINE_AA)
            camera = rig.camera(rec.camera_id)
            pose = camera_pose(camera, rec.own.p_ned, rec.own.euler_rad)
            for est in fused:
                rel = np.array([est.d_m * np.cos(est.theta_rad), est.d_m * np.sin(est.theta_rad), -est.dz_m])
                uv, depth = project_ned_points(camera, pose, (rec.own.p_ned + rel)[None, :])
                if depth[0] > 0:
                    u, v = uv[0] * s
                    if 0 <= u < w and 0 <= v < h:
                        cv2.drawMarker(bgr, (int(u), int(v)), (0, 0, 255), cv2.MARKER_CROSS, 14, 1)
                        cv2.putText(bgr, f"fused {est.track_id}: {est.d_m:.0f}m", (int(u) + 6, int(v) + 14),
                                    cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 255), 1, cv2.LINE_AA)
            cv2.putText(bgr, f"cam {rec.camera_id} t={t:6.2f}s", (6, 14), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(bgr)
        writer.write(np.hstack(tiles))
    writer.release()
    return path
