"""``rendered`` perception: the full stack. Renderer -> detector part -> tracker part.

At every perception tick the active cameras are rendered from the truth (the card's site,
weather and rig), each frame goes through the card's detector part (``stack.detector``,
default ``airtrack``: :class:`visafe.detection.AirTrackDetector`; it gets the camera's
previous and current frame), and the image tracks reach the card's tracker part
(``stack.tracker``, default ``multiview``: :class:`visafe.fusion.MultiViewTracker`) after the
card's latency. A part that raises or returns malformed output raises StackError (the loop
ends the run as STACK_FAULT). The simulation is lockstep: a slow render or detection slows the run, it never
drops a frame. The pipeline keeps a reduced copy of each frame with its detections so that
:func:`write_rendered_video` can draw detections, image tracks and the fused track.

Cameras that cannot see an intruder (``skip_unseen``, the default). Rendering and detecting
a frame costs about 50 + 80 ms on the 2-core CPU, and in E1 the intruder lies inside a
forward camera's image in only 30-40 % of the frames. A camera's frame is rendered and
detected only when some intruder within the renderer's far plane lies inside the camera's
field of view widened by a margin: 3 deg plus 2.5 frame periods of the intruder's angular
motion (line-of-sight rate plus the ownship's body rate) plus the intruder's angular
radius, so that the camera is running at least two frames before the intruder can enter
its image (the detector needs a previous frame, its image tracker two hits). On every other
frame the camera can show nothing but false alarms: those are drawn from the calibrated
surrogate's false-alarm model (:class:`SurrogateSensorModel` ``false_alarms_per_frame``,
range and size; rate measured on this detector), so the fusion still sees false alarms at
the detector's rate. What changes against rendering every frame: (1) the false alarms of
unseen frames are statistical, not the detector's own (the detector's may be correlated
from frame to frame, e.g. on a cloud edge; the surrogate's are independent); (2) a camera
that resumes starts with a fresh detector state (its first frame only primes the pair, its
image tracks keep unique ids), as a camera that had been running would have had stale
false-alarm tracks instead. Frames that are rendered are rendered and detected exactly as
without skipping (the renderer's noise depends only on the scene seed, time and camera).
``skip_unseen=False``, or the card's ``perception.render_unseen_cameras = true`` (for runs
built by the loop), renders every active camera at every frame.

Overlap (``overlap``, default on): the detector runs in one worker thread, so that it
works on one camera's frame while the next camera's frame renders (VTK and torch release
the GIL); the detector gets the same frames in the same order, so the results are those of
the serial loop.

Detector threads (``detector_threads``, default 1): the pipeline sets torch's intra-op
threads while it lives (restored by :meth:`RenderedPipeline.close`). On the shared 2-core
machine two threads spin against the renderer's and other processes' threads: measured
under load, 355-884 ms per frame with two threads against 53-181 ms with one (45-70 ms of
CPU); on an idle machine two threads are about 20 % faster (64 against 79 ms). With one
thread the results no longer depend on the machine's core count (torch's default); they
differ from two threads' by float32 rounding in the CNN's sums: heatmap peak centres by up
to 5e-7 px, scores, classifier probabilities and ranges identical on the test sequence.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import aircraft
from aircraft import AircraftState
from encounters.core.cards import Card
from encounters.core.perception.delay import Delayed
from encounters.core.perception.parts import confirmed_estimates, track_uncertainty
from encounters.core.perception.rig import camera_models, card_camera_rig, scene_config
from encounters.core.perception.surrogate import SurrogateSensorModel, load_surrogate_model
from visafe.fusion.unprojection import rotation_ned_body
from visafe.stack import CameraFrame, DetectorSetup, TrackerSetup, build
from visafe.stack.checks import call_part, check_image_tracks
from visafe.types import CameraModel, ImageTrack, IntruderEstimate, Odometry

# Image-track ids of the surrogate false alarms of unseen frames (the detector's are small).
FALSE_ALARM_ID_BASE = 1_000_000_000
VIEW_MARGIN_RAD = math.radians(3.0)
VIEW_MARGIN_FRAMES = 2.5


@dataclass(frozen=True)
class RecordedFrame:
    """One camera frame as kept for the video.

    Attributes:
        time_s: capture time, s.
        camera_id: the camera.
        image: (H s, W s) uint8 grayscale frame at the video scale s (for a frame that was
            not rendered, a shared dark placeholder).
        tracks: the frame's image tracks (full-resolution pixels): the detector's, or the
            surrogate false alarms of a frame that was not rendered.
        own: the ownship truth at capture (poses the fused track's projection).
        rendered: False if the camera could not see an intruder and was not rendered.
    """

    time_s: float
    camera_id: int
    image: np.ndarray
    tracks: tuple[ImageTrack, ...]
    own: AircraftState
    rendered: bool = True


@dataclass
class RenderedCost:
    """Where the rendered pipeline's time went, and how many frames.

    Attributes:
        render_s: wall time rendering and reading back the frames, s.
        detect_s: wall time of the detector (alignment, CNN, classifier, image tracker), s.
        fusion_s: wall time of the multi-view tracker, s.
        other_s: wall time of the view gating, false alarms, the video's reduced copies, s.
        render_cpu_s: process CPU time of the render spans (llvmpipe's threads; with the
            detector overlapping, also the detector thread's CPU meanwhile), s.
        detect_cpu_s: CPU time of the thread running the detector (torch with one thread
            computes in it; OpenCV's own threads in the alignment are not counted), s.
        setup_s: wall time building the pipeline (scene, render window, detector weights), s.
        sense_s: wall time of every perception frame in all (rendering and detection
            overlap, so this is less than their sum), s.
        frames_rendered: camera frames rendered and detected.
        frames_skipped: camera frames not rendered (no intruder could be in view).
    """

    render_s: float = 0.0
    detect_s: float = 0.0
    fusion_s: float = 0.0
    other_s: float = 0.0
    render_cpu_s: float = 0.0
    detect_cpu_s: float = 0.0
    setup_s: float = 0.0
    sense_s: float = 0.0
    frames_rendered: int = 0
    frames_skipped: int = 0


def camera_may_see(
    camera: CameraModel,
    R_ned_body: np.ndarray,  # noqa: N803
    omega_body_rad_s: float,
    p_rel_ned: np.ndarray,
    v_rel_ned: np.ndarray,
    radius_m: float,
    frame_period_s: float,
) -> bool:
    """Whether an intruder may be in ``camera``'s image within the next frames.

    True when it lies inside the field of view widened by the margin of the module
    docstring (the renderer's far plane is checked by the caller).

    Args:
        camera: the camera.
        R_ned_body: (3, 3) the ownship's attitude.
        omega_body_rad_s: magnitude of the ownship's body rate, rad/s.
        p_rel_ned: (3,) intruder - ownship position, NED, m.
        v_rel_ned: (3,) intruder - ownship velocity, NED, m/s.
        radius_m: the intruder's half size (half its frontal diagonal), m.
        frame_period_s: the camera's frame period, s.
    """
    p_cam = camera.R_body_cam.T @ (R_ned_body.T @ p_rel_ned - camera.t_body_cam_m)
    x, y, z = p_cam.tolist()
    r = math.sqrt(x * x + y * y + z * z)
    if r <= radius_m:
        return True
    c = np.cross(p_rel_ned, v_rel_ned)
    los_rate = math.sqrt(float(c @ c)) / (r * r)
    margin = (VIEW_MARGIN_RAD + VIEW_MARGIN_FRAMES * frame_period_s * (los_rate + omega_body_rad_s)
              + math.asin(min(1.0, radius_m / r)))
    if margin >= math.pi / 2:
        return True
    # Angles off the optical axis in the image's two directions (pinhole: tan = x / (z f)).
    half_w = math.atan(max(camera.cx_px, camera.width_px - camera.cx_px) / camera.fx_px)
    half_h = math.atan(max(camera.cy_px, camera.height_px - camera.cy_px) / camera.fy_px)
    if half_w + margin >= math.pi / 2 or half_h + margin >= math.pi / 2:
        return z > -r * math.sin(margin)
    if z <= 0.0:
        return False
    return abs(math.atan2(x, z)) <= half_w + margin and abs(math.atan2(y, z)) <= half_h + margin


class RenderedPipeline:
    """Renderer + detector + fusion (see the module docstring).

    Args:
        card: the (randomised) card.
        rng: the run's perception generator (draws the false alarms of unseen frames).
        latency_ticks: the card's perception latency in ticks.
        video_scale: scale of the frames kept for the video.
        skip_unseen: render and detect only the cameras that may see an intruder (see the
            module docstring); False renders every active camera at every frame. None (the
            default): not the card's ``perception.render_unseen_cameras``.
        model: the surrogate model whose false-alarm rate stands for the detector's on unseen
            frames (default :func:`load_surrogate_model`).
        detector_threads: torch intra-op threads while the pipeline lives (None: leave as is).
        overlap: run the detector in one worker thread, so that it works on one camera's
            frame while the next camera renders (same calls in the same order per camera).
        tracker_factory, detector_factory: build the tracker and the detector instead of the
            card's ``stack.tracker`` and ``stack.detector`` (the companion process's).
    """

    def __init__(self, card: Card, rng: np.random.Generator, latency_ticks: int,
                 video_scale: float = 0.5, skip_unseen: bool | None = None,
                 model: SurrogateSensorModel | None = None,
                 detector_threads: int | None = 1, overlap: bool = True,
                 tracker_factory: Callable[[TrackerSetup], Any] | None = None,
                 detector_factory: Callable[[DetectorSetup], Any] | None = None) -> None:
        t_setup = time.perf_counter()
        import torch

        from renderer.service import RenderService

        self._torch_threads = torch.get_num_threads()
        if detector_threads is not None:
            torch.set_num_threads(int(detector_threads))

        self._rng = rng
        self._cameras = tuple(card.perception.cameras)
        self._platforms = tuple(i.platform for i in card.intruders)  # one per intruder
        self._service = RenderService(scene_config(card, card.seed), card_camera_rig(card))
        models = camera_models(card)
        self._models = {c: models[c] for c in self._cameras}
        self._model = model if model is not None else load_surrogate_model()
        self._frame_period_s = 1.0 / card.rates.perception_hz
        active = tuple(models[c] for c in self._cameras)
        self._detector_spec, self._tracker_spec = card.stack.detector, card.stack.tracker
        det_setup = DetectorSetup(active, float(card.rates.perception_hz))
        self._detector = (detector_factory(det_setup) if detector_factory is not None
                          else build("detector", self._detector_spec, det_setup))
        self._previous: dict[int, CameraFrame | None] = {c: None for c in self._cameras}
        trk_setup = TrackerSetup(active, self._frame_period_s, self._model.fusion_noise(),
                                 card.perception.coast_out_of_view_s)
        self._tracker = (tracker_factory(trk_setup) if tracker_factory is not None
                         else build("tracker", self._tracker_spec, trk_setup))
        # a companion names itself in the checks' messages
        self._detector_spec = getattr(self._detector, "label", self._detector_spec)
        self._tracker_spec = getattr(self._tracker, "label", self._tracker_spec)
        self._delayed = Delayed(latency_ticks)
        self._scale = video_scale
        if skip_unseen is None:
            skip_unseen = not card.perception.render_unseen_cameras
        self._skip_unseen = skip_unseen
        # the largest intruder's half diagonal: a camera may see any of them
        self._radius_m = max(0.5 * aircraft.dimensions(p).frontal_diagonal_m
                             for p in self._platforms)
        self._far_m = self._service.config.far_m
        self._was_rendered = {c: False for c in self._cameras}
        self._id_base = {c: 0 for c in self._cameras}  # added to the detector's ids
        self._max_id = {c: 0 for c in self._cameras}
        self._next_false_id = {c: FALSE_ALARM_ID_BASE for c in self._cameras}
        m0 = self._models[self._cameras[0]]
        self._placeholder = np.full((round(m0.height_px * video_scale),
                                     round(m0.width_px * video_scale)), 24, np.uint8)
        self._pool = (ThreadPoolExecutor(max_workers=1, thread_name_prefix="detector")
                      if overlap and len(self._cameras) > 1 else None)
        self.cost = RenderedCost(setup_s=time.perf_counter() - t_setup)
        self.recorded: list[RecordedFrame] = []
        self.estimates_log: list[tuple[float, tuple[IntruderEstimate, ...]]] = []
        # per fusion step with confirmed tracks: parts.track_uncertainty's tuple (replay only)
        self.track_uncertainty: list[tuple] = []

    def cameras_in_view(self, own: AircraftState, intruders: list[AircraftState]) -> tuple[int, ...]:
        """The active cameras that may see an intruder now (all of them if not skipping)."""
        if not self._skip_unseen:
            return self._cameras
        R_ned_body = rotation_ned_body(own.euler_rad)
        omega = float(np.linalg.norm(own.omega_body))
        near = []
        for s in intruders:
            p_rel = np.asarray(s.p_ned, dtype=float) - own.p_ned
            if float(np.linalg.norm(p_rel)) <= self._far_m + self._radius_m:
                near.append((p_rel, np.asarray(s.v_ned, dtype=float) - own.v_ned))
        return tuple(
            c for c in self._cameras
            if any(camera_may_see(self._models[c], R_ned_body, omega, p, v, self._radius_m,
                                  self._frame_period_s) for p, v in near)
        )

    def sense(self, tick: int, time_s: float, own: AircraftState,
              intruders: list[AircraftState]) -> None:
        """Render the cameras that may see an intruder, detect, queue the image tracks."""
        t0 = time.perf_counter()
        cost = self.cost
        shown = self.cameras_in_view(own, intruders)
        for c in shown:
            if not self._was_rendered[c]:
                # Resuming: a fresh detector state (no pairing with a stale frame: the part
                # gets no previous frame); its ids restart at 1, so they are offset past
                # every id this camera has used.
                self._previous[c] = None
                self._id_base[c] = self._max_id[c]
        cost.other_s += time.perf_counter() - t0
        specs = [(self._platforms[k], s) for k, s in enumerate(intruders)]
        frames = []
        pending = []
        for c in shown:
            t1, c1 = time.perf_counter(), time.process_time()
            frame = self._service.render(time_s, own, specs, cameras=(c,))[0]
            cost.render_s += time.perf_counter() - t1
            cost.render_cpu_s += time.process_time() - c1
            frames.append(frame)
            # The detector thread works on this camera while the next one renders; one
            # worker, so each camera's frames reach the detector in order, as without it.
            if self._pool is not None:
                pending.append(self._pool.submit(self._detect, frame.camera_id, frame.image, time_s))
            else:
                pending.append(self._detect(frame.camera_id, frame.image, time_s))
        tracks: list[ImageTrack] = []
        by_camera: dict[int, tuple[np.ndarray | None, tuple[ImageTrack, ...]]] = {}
        for frame, job in zip(frames, pending, strict=True):
            found = job.result() if self._pool is not None else job
            t4 = time.perf_counter()
            found = self._offset_ids(frame.camera_id, found)
            tracks.extend(found)
            small = cv2.resize(frame.image, None, fx=self._scale, fy=self._scale,
                               interpolation=cv2.INTER_AREA)
            by_camera[frame.camera_id] = (small, tuple(found))
            cost.other_s += time.perf_counter() - t4
        t5 = time.perf_counter()
        for c in self._cameras:
            self._was_rendered[c] = c in by_camera
            if c not in by_camera:
                false = tuple(self._model.draw_false_alarms(
                    self._models[c], self._rng, time_s, self._new_false_id))
                tracks.extend(false)
                by_camera[c] = (None, false)
        for c in self._cameras:
            small, found = by_camera[c]
            self.recorded.append(RecordedFrame(
                time_s, c, self._placeholder if small is None else small, found, own,
                rendered=small is not None))
        cost.frames_rendered += len(frames)
        cost.frames_skipped += len(self._cameras) - len(frames)
        self._delayed.push(tick, tracks)
        t6 = time.perf_counter()
        cost.other_s += t6 - t5
        cost.sense_s += t6 - t0

    def _detect(self, camera_id: int, image: np.ndarray, time_s: float) -> list[ImageTrack]:
        """The detector part on one frame, timed (wall, and CPU time of the calling thread).

        The part gets this camera's previous frame (None on its first frame or on resuming);
        a part that raises or returns malformed tracks raises StackError.
        """
        t, c = time.perf_counter(), time.thread_time()
        spec = self._detector_spec
        current = CameraFrame(camera_id, time_s, image)
        found = check_image_tracks(spec, call_part(
            "detector", spec, self._detector.detect, self._models[camera_id],
            self._previous[camera_id], current, time_s), camera_id, time_s)
        self._previous[camera_id] = current
        self.cost.detect_s += time.perf_counter() - t
        self.cost.detect_cpu_s += time.thread_time() - c
        return found

    def _offset_ids(self, camera_id: int, found: list[ImageTrack]) -> list[ImageTrack]:
        base = self._id_base[camera_id]
        if found:
            self._max_id[camera_id] = max(self._max_id[camera_id],
                                          base + max(it.track_id for it in found))
        if base == 0:
            return found
        return [replace(it, track_id=it.track_id + base) for it in found]

    def _new_false_id(self, camera_id: int) -> int:
        tid = self._next_false_id[camera_id]
        self._next_false_id[camera_id] = tid + 1
        return tid

    def estimates(self, tick: int, time_s: float, odometry: Odometry) -> list[IntruderEstimate]:
        """Fuse the image tracks released by now; return (and keep) the confirmed tracks."""
        t0 = time.perf_counter()
        arrived: list[ImageTrack] = []
        for batch in self._delayed.pop_due(tick):
            arrived.extend(batch)  # type: ignore[arg-type]
        confirmed = confirmed_estimates(self._tracker_spec, self._tracker, arrived, odometry, time_s)
        self.estimates_log.append((time_s, tuple(confirmed)))
        step = track_uncertainty(self._tracker, confirmed, odometry, time_s)
        if step is not None:
            self.track_uncertainty.append(step)
        self.cost.fusion_s += time.perf_counter() - t0
        return confirmed

    def close(self) -> None:
        """Release the render window; give torch back its thread count."""
        import torch

        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        self._service.close()
        torch.set_num_threads(self._torch_threads)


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
            if not rec.rendered:
                cv2.putText(bgr, "no intruder in view: not rendered (surrogate false alarms)",
                            (6, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (160, 160, 160), 1, cv2.LINE_AA)
            tiles.append(bgr)
        writer.write(np.hstack(tiles))
    writer.release()
    return path
