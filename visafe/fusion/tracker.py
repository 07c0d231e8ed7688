"""The multi-view tracker: image tracks from several cameras -> one 3D track per intruder.

It composes the roles of this package (unprojector, predictors, updaters, associator,
initiator, deleter) and outputs, at each call (the 24 Hz fusion rate), the horizontal
estimate the CBF needs (DESIGN.md section 5), predicted to the call's time so that the
detector's latency is compensated.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from visafe.fusion.associator import AngularGatingAssociator, Associator
from visafe.fusion.coasting import OutOfViewCoaster
from visafe.fusion.deleter import (
    CompositeDeleter,
    CovarianceDeleter,
    Deleter,
    DuplicateDeleter,
    UpdateTimeDeleter,
)
from visafe.fusion.initiator import Initiator, MOfNInitiator
from visafe.fusion.predictor import AnglePredictor, Predictor, RangePredictor
from visafe.fusion.states import FusionError, FusionNoise, GaussianState, LosMeasurement, Track
from visafe.fusion.unprojection import PinholeUnprojector, Unprojector
from visafe.fusion.updater import AngleUpdater, LogRangeUpdater, Updater
from visafe.types import CameraModel, ImageTrack, IntruderEstimate, Odometry


def horizontal_estimate(
    angle: GaussianState,
    rng: GaussianState,
    v_own_ne: np.ndarray,
    track_id: int,
    time_s: float,
    confirmed: bool,
) -> IntruderEstimate:
    """Build the CBF's estimate from an angle state and a range state at the same time.

    d = r cos(el), dz = r sin(el), d_dot = r_dot cos(el) - r sin(el) el_dot,
    theta = az, theta_dot = az_dot, and the intruder's ground velocity (DESIGN.md section 5,
    corrected) v_int = v_own + d_dot [cos th, sin th] + d th_dot [-sin th, cos th].

    Args:
        angle: [az, el, az_dot, el_dot] at ``time_s``.
        rng: [r, r_dot] at ``time_s``.
        v_own_ne: (2,) ownship ground velocity North, East, m/s.
        track_id: fused track id.
        time_s: time of the estimate, s.
        confirmed: whether the track is confirmed.
    """
    v_n0, v_e0 = (float(v) for v in v_own_ne[:2])
    return _estimate(angle, rng, v_n0, v_e0, track_id, time_s, confirmed)


def _estimate(
    angle: GaussianState,
    rng: GaussianState,
    v_own_n: float,
    v_own_e: float,
    track_id: int,
    time_s: float,
    confirmed: bool,
) -> IntruderEstimate:
    """:func:`horizontal_estimate` with the ownship's velocity as two floats."""
    az, el, az_dot, el_dot = angle.xt
    r, r_dot = rng.xt
    ce, se = math.cos(el), math.sin(el)
    d = r * ce
    d_dot = r_dot * ce - r * se * el_dot
    ct, st = math.cos(az), math.sin(az)
    v_n = v_own_n + d_dot * ct - d * az_dot * st
    v_e = v_own_e + d_dot * st + d * az_dot * ct
    fields = {
        "track_id": track_id,
        "time_s": time_s,
        "d_m": d,
        "theta_rad": az,
        "d_dot_mps": d_dot,
        "theta_dot_rad_s": az_dot,
        "v_int_ne": np.array([v_n, v_e]),
        "chi_int_rad": math.atan2(v_e, v_n),
        "dz_m": r * se,
        "confirmed": confirmed,
    }
    if _PLAIN_ESTIMATE:
        # The frozen dataclass's __init__ sets each field through object.__setattr__
        # (about 8 us for ten fields here); filling the new instance's __dict__ gives the
        # same object in about 1 us.
        est = _object_new(IntruderEstimate)
        est.__dict__.update(fields)
        return est
    return IntruderEstimate(**fields)


_object_new = object.__new__
# The fast path of _estimate is exactly the dataclass's own __init__ only while
# IntruderEstimate stays a plain (no __slots__, no __post_init__) dataclass of these fields.
_PLAIN_ESTIMATE = (
    tuple(f.name for f in dataclasses.fields(IntruderEstimate))
    == (
        "track_id",
        "time_s",
        "d_m",
        "theta_rad",
        "d_dot_mps",
        "theta_dot_rad_s",
        "v_int_ne",
        "chi_int_rad",
        "dz_m",
        "confirmed",
    )
    and not hasattr(IntruderEstimate, "__post_init__")
    and "__slots__" not in vars(IntruderEstimate)
)


class MultiViewTracker:
    """Multi-camera intruder tracker with two constant-velocity Kalman filters per track.

    Args:
        cameras: the rig's cameras (any subset may report image tracks).
        noise: filter noise parameters (defaults match the surrogate's sensor model).
        frame_period_s: detector frame period per camera, s (for the M-of-N rule). 1/8.
        odometry_history_s: how long odometry is kept to unproject late image tracks at
            their capture time, s. Default 1.0.
        unprojector, angle_predictor, range_predictor, angle_updater, range_updater,
        associator, initiator, deleter: the roles; None builds the defaults from ``noise``.
        coast_out_of_view_s: 0 (default) deletes every track by the deleter's rules alone;
            > 0 keeps a confirmed track whose predicted position has left every camera's
            field of view on a world constant-velocity prediction for up to this long after
            its last measurement, s (:mod:`visafe.fusion.coasting`).
    """

    def __init__(
        self,
        cameras: Sequence[CameraModel],
        noise: FusionNoise | None = None,
        *,
        frame_period_s: float = 1.0 / 8.0,
        odometry_history_s: float = 1.0,
        unprojector: Unprojector | None = None,
        angle_predictor: Predictor | None = None,
        range_predictor: Predictor | None = None,
        angle_updater: Updater | None = None,
        range_updater: Updater | None = None,
        associator: Associator | None = None,
        initiator: Initiator | None = None,
        deleter: Deleter | None = None,
        coast_out_of_view_s: float = 0.0,
    ) -> None:
        if not cameras:
            raise FusionError("cameras: empty; allowed: at least one CameraModel")
        self._cameras = {c.camera_id: c for c in cameras}
        if len(self._cameras) != len(cameras):
            raise FusionError(
                f"cameras: duplicate camera_id in {[c.camera_id for c in cameras]}; "
                "allowed: unique ids"
            )
        self.noise = noise if noise is not None else FusionNoise()
        n = self.noise
        self._unprojector = unprojector or PinholeUnprojector()
        self._angle_predictor = angle_predictor or AnglePredictor(n.q_angle_rad2_s3)
        self._range_predictor = range_predictor or RangePredictor(n.q_range_m2_s3)
        self._angle_updater = angle_updater or AngleUpdater(n.sigma_angle_px)
        self._range_updater = range_updater or LogRangeUpdater(n.sigma_log_range)
        f_min = min(min(c.fx_px, c.fy_px) for c in cameras)
        self._associator = associator or AngularGatingAssociator(
            self._angle_predictor, sigma_angle_rad=n.sigma_angle_px / f_min
        )
        self._initiator = initiator or MOfNInitiator(n, frame_period_s=frame_period_s)
        self._deleter = deleter or CompositeDeleter(
            [
                UpdateTimeDeleter(),
                CovarianceDeleter(self._angle_predictor),
                DuplicateDeleter(self._angle_predictor),
            ]
        )
        self._odometry_history_s = odometry_history_s
        self._odometry: deque[Odometry] = deque()
        self._odometry_at_key = math.nan
        self._odometry_at_value: Odometry | None = None
        self._tracks: list[Track] = []
        self._next_track_id = 1
        self._last_frame_s: dict[int, float] = {}
        self._range_gate2 = n.range_gate_sigma * n.range_gate_sigma
        if not (math.isfinite(coast_out_of_view_s) and coast_out_of_view_s >= 0.0):
            raise FusionError(
                f"coast_out_of_view_s: {coast_out_of_view_s!r}; allowed: a finite value >= 0"
            )
        self._coaster = (
            OutOfViewCoaster(cameras, coast_out_of_view_s) if coast_out_of_view_s > 0.0 else None
        )
        self._coasting: dict[int, IntruderEstimate] = {}

    @property
    def tracks(self) -> tuple[Track, ...]:
        """The live 3D tracks (tentative and confirmed)."""
        return tuple(self._tracks)

    def reset(self) -> None:
        """Forget every track, link and odometry sample."""
        for t in self._tracks:
            self._associator.forget(t)
        self._tracks.clear()
        self._odometry.clear()
        self._odometry_at_key = math.nan
        self._last_frame_s.clear()
        self._next_track_id = 1
        if self._coaster is not None:
            self._coaster.reset()
            self._coasting = {}

    def update(
        self, image_tracks: Sequence[ImageTrack], odometry: Odometry, time_s: float
    ) -> list[IntruderEstimate]:
        """Fuse the image tracks that arrived since the last call; estimate every track at time_s.

        Image tracks of a camera whose capture time is not later than the last frame of
        that camera already processed are ignored (so passing the same batch twice is
        harmless). Each image track is unprojected with the odometry sample closest to its
        capture time (odometry of the last ``odometry_history_s`` is kept). Odometry older
        than the previous call's means a new encounter: the tracker resets itself.

        Args:
            image_tracks: image tracks from any of the tracker's cameras.
            odometry: the ownship's latest odometry (its velocity is used for v_int).
            time_s: time of this fusion step, s.

        Returns:
            One estimate per live track (tentative ones with confirmed=False), by track id.
        """
        if self._odometry and odometry.time_s < self._odometry[-1].time_s:
            self.reset()  # time went backwards: a new encounter
        self._push_odometry(odometry)
        fresh = self._fresh(image_tracks)
        for it in fresh:
            camera = self._cameras[it.camera_id]
            meas = self._unprojector.unproject(it, camera, self._odometry_at(it.time_s))
            self._process(meas)
        for it in fresh:
            if it.time_s > self._last_frame_s.get(it.camera_id, -math.inf):
                self._last_frame_s[it.camera_id] = it.time_s

        if not self._tracks:
            return []
        predict_angle = self._angle_predictor.predict
        predict_range = self._range_predictor.predict
        for t in self._tracks:
            t.angle_now = predict_angle(t.angle, time_s)
            t.range_now = predict_range(t.range, time_s)
        if self._coaster is not None:
            return self._coast_and_delete(odometry, time_s)
        doomed = self._deleter.delete_tracks(self._tracks, time_s)
        if doomed:
            ids = {t.track_id for t in doomed}
            for t in doomed:
                self._associator.forget(t)
            self._tracks = [t for t in self._tracks if t.track_id not in ids]

        v_n, v_e = odometry.v_ned[:2].tolist()
        return [
            _estimate(t.angle_now, t.range_now, v_n, v_e, t.track_id, time_s, t.confirmed)  # type: ignore[arg-type]
            for t in self._tracks
        ]

    @property
    def coasting_ids(self) -> tuple[int, ...]:
        """Ids of the tracks coasting out of view at the latest fusion step."""
        return tuple(self._coasting)

    def _coast_and_delete(self, odometry: Odometry, time_s: float) -> list[IntruderEstimate]:
        """Deletion and estimates with out-of-view coasting (:mod:`visafe.fusion.coasting`).

        A confirmed track measured since its anchor is re-anchored from its estimate now; one
        not measured since, whose anchored prediction is out of every view, coasts (its
        estimate is the prediction; deleted once its last measurement is older than the coast
        time); every other track goes to the deleter as without coasting.
        """
        coaster = self._coaster
        assert coaster is not None
        v_n, v_e = odometry.v_ned[:2].tolist()
        fresh: dict[int, IntruderEstimate] = {}
        coasting: dict[int, IntruderEstimate] = {}
        expired: list[Track] = []
        judged: list[Track] = []
        for t in self._tracks:
            if not t.confirmed:
                judged.append(t)
                continue
            anchor = coaster.anchor(t.track_id)
            if anchor is None or t.last_update_s > anchor.last_update_s:
                est = _estimate(t.angle_now, t.range_now, v_n, v_e, t.track_id, time_s, True)  # type: ignore[arg-type]
                vi = est.v_int_ne.tolist()
                coaster.set_anchor(t.track_id, t.last_update_s, time_s, odometry, est.d_m,
                                   est.theta_rad, est.dz_m, (vi[0], vi[1]))
                fresh[t.track_id] = est
                judged.append(t)
            elif coaster.out_of_view(t.track_id, odometry, time_s):
                if time_s - t.last_update_s > coaster.coast_s:
                    expired.append(t)
                else:
                    coasting[t.track_id] = IntruderEstimate(
                        **coaster.estimate_fields(t.track_id, odometry, time_s))  # type: ignore[arg-type]
            else:
                judged.append(t)
        doomed = expired + self._deleter.delete_tracks(judged, time_s)
        if doomed:
            ids = {t.track_id for t in doomed}
            for t in doomed:
                self._associator.forget(t)
                coaster.forget(t.track_id)
            self._tracks = [t for t in self._tracks if t.track_id not in ids]
        self._coasting = coasting
        out = []
        for t in self._tracks:
            est = coasting.get(t.track_id) or fresh.get(t.track_id)
            if est is None:
                est = _estimate(t.angle_now, t.range_now, v_n, v_e, t.track_id, time_s, t.confirmed)  # type: ignore[arg-type]
            out.append(est)
        return out

    def _fresh(self, image_tracks: Sequence[ImageTrack]) -> list[ImageTrack]:
        fresh = []
        for it in image_tracks:
            if it.camera_id not in self._cameras:
                raise FusionError(
                    f"image_track.camera_id: {it.camera_id}; allowed: {sorted(self._cameras)}"
                )
            if it.time_s > self._last_frame_s.get(it.camera_id, -math.inf):
                fresh.append(it)
        if len(fresh) > 1:
            fresh.sort(key=lambda it: it.time_s)
        return fresh

    def _push_odometry(self, odometry: Odometry) -> None:
        self._odometry_at_key = math.nan  # the history changes: forget the memo
        hist = self._odometry
        hist.append(odometry)
        while len(hist) > 1 and hist[-1].time_s - hist[0].time_s > self._odometry_history_s:
            hist.popleft()

    def _odometry_at(self, time_s: float) -> Odometry:
        """The sample nearest ``time_s`` (the later one of two as near), memoised per call."""
        if time_s == self._odometry_at_key:
            return self._odometry_at_value  # type: ignore[return-value]
        hist = self._odometry
        best = hist[-1]
        best_d = abs(best.time_s - time_s)
        for od in reversed(hist):
            t = od.time_s
            d = abs(t - time_s)
            if d < best_d:
                best, best_d = od, d
            elif t < time_s:
                break
        self._odometry_at_key, self._odometry_at_value = time_s, best
        return best

    def _process(self, meas: LosMeasurement) -> None:
        hyp = self._associator.associate(self._tracks, meas)
        if hyp is None:
            track = self._initiator.initiate(meas, self._next_track_id)
            self._next_track_id += 1
            self._tracks.append(track)
        else:
            track = hyp.track
            track.angle = self._angle_updater.update(hyp.prediction, meas)
            r_pred = self._range_predictor.predict(track.range, meas.time_s)
            if self._range_updater.normalised_innovation(r_pred, meas) <= self._range_gate2:
                track.range = self._range_updater.update(r_pred, meas)
                track.range_rejections = 0
            else:
                track.range_rejections += 1
                if track.range_rejections >= self.noise.range_reset_after:
                    s_r = self.noise.sigma_log_range * meas.range_m
                    s_rdot = self.noise.sigma_range_rate0_mps
                    track.range = GaussianState.from_floats(
                        (meas.range_m, 0.0), (s_r * s_r, 0.0, 0.0, s_rdot * s_rdot), meas.time_s
                    )
                    track.range_rejections = 0
                else:
                    track.range = r_pred
            track.last_update_s = max(track.last_update_s, meas.time_s)
            track.last_frame_by_camera[meas.camera_id] = meas.time_s
            track.n_updates += 1
            self._initiator.record_hit(track, meas.time_s)
        self._associator.link(meas, track)
