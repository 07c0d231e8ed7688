"""Association of a new measurement (from any camera) with an existing 3D track.

An image track the detector keeps under the same id follows the 3D track it joined
(checked against a loose gate); any other measurement goes to the nearest track whose
predicted line of sight lies within an angular gate, else to none (the initiator then
starts a track). A track takes at most one measurement per camera frame.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

from visafe.fusion.predictor import Predictor
from visafe.fusion.states import FusionError, Hypothesis, LosMeasurement, Track


class Associator(ABC):
    """Chooses the track a measurement belongs to."""

    @abstractmethod
    def associate(self, tracks: Sequence[Track], measurement: LosMeasurement) -> Hypothesis | None:
        """Return the hypothesis of ``measurement`` with one of ``tracks``, or None."""

    def link(self, measurement: LosMeasurement, track: Track) -> None:  # noqa: B027
        """Note that ``measurement`` went to ``track`` (optional hook)."""

    def forget(self, track: Track) -> None:  # noqa: B027
        """Drop what the associator remembers of a deleted track (optional hook)."""


class AngularGatingAssociator(Associator):
    """Nearest-neighbour association by the angle between lines of sight.

    The gate of a track is n_sigma times the 1-sigma angular uncertainty of its predicted
    line of sight (prediction and measurement together), clamped to
    [gate_min_rad, gate_max_rad].

    Args:
        predictor: the angle predictor (to predict each track to the measurement's time).
        sigma_angle_rad: the measurement's 1-sigma angle, rad (pixel noise / focal length).
        n_sigma: gate size in sigma. Default 4.
        gate_min_rad: smallest gate, rad. Default 0.3 deg (about 6 px at f = 1142 px).
        gate_max_rad: largest gate, rad; also the gate of an image track that continues
            under its id. Default 6 deg.
    """

    def __init__(
        self,
        predictor: Predictor,
        sigma_angle_rad: float,
        n_sigma: float = 4.0,
        gate_min_rad: float = math.radians(0.3),
        gate_max_rad: float = math.radians(6.0),
    ) -> None:
        if not 0.0 < gate_min_rad <= gate_max_rad:
            raise FusionError(
                f"gate_min_rad, gate_max_rad: {gate_min_rad!r}, {gate_max_rad!r}; "
                "allowed: 0 < gate_min_rad <= gate_max_rad"
            )
        self._predictor = predictor
        self._var_meas = sigma_angle_rad * sigma_angle_rad
        self._n_sigma = n_sigma
        self._gate_min = gate_min_rad
        self._gate_max = gate_max_rad
        self._links: dict[tuple[int, int], int] = {}
        self._keys_of: dict[int, list[tuple[int, int]]] = {}

    def _hypothesis(self, track: Track, measurement: LosMeasurement) -> tuple[Hypothesis, float]:
        prediction = self._predictor.predict(track.angle, measurement.time_s)
        x, P = prediction.xt, prediction.Pt
        az, el = x[0], x[1]
        ce = math.cos(el)
        un, ue, ud = measurement.u_los_t
        c = ce * math.cos(az) * un + ce * math.sin(az) * ue - math.sin(el) * ud
        distance = math.acos(max(-1.0, min(1.0, c)))
        var = P[0] * ce * ce + P[len(x) + 1] + self._var_meas
        gate = min(self._gate_max, max(self._gate_min, self._n_sigma * math.sqrt(var)))
        return Hypothesis(track=track, prediction=prediction, distance_rad=distance), gate

    def associate(self, tracks: Sequence[Track], measurement: LosMeasurement) -> Hypothesis | None:
        """Return the linked track if its id continues in the loose gate, else the nearest."""
        key = (measurement.camera_id, measurement.image_track_id)
        linked_id = self._links.get(key)
        candidates = [
            t
            for t in tracks
            if t.last_frame_by_camera.get(measurement.camera_id, -math.inf) < measurement.time_s
        ]
        if linked_id is not None:
            for track in candidates:
                if track.track_id == linked_id:
                    hyp, _ = self._hypothesis(track, measurement)
                    if hyp.distance_rad <= self._gate_max:
                        return hyp
                    break
        best: Hypothesis | None = None
        for track in candidates:
            hyp, gate = self._hypothesis(track, measurement)
            if hyp.distance_rad <= gate and (best is None or hyp.distance_rad < best.distance_rad):
                best = hyp
        return best

    def link(self, measurement: LosMeasurement, track: Track) -> None:
        """Remember that the measurement's image track belongs to ``track``."""
        key = (measurement.camera_id, measurement.image_track_id)
        if self._links.get(key) != track.track_id:
            self._links[key] = track.track_id
            self._keys_of.setdefault(track.track_id, []).append(key)

    def forget(self, track: Track) -> None:
        """Drop the image-track links of a deleted track."""
        for key in self._keys_of.pop(track.track_id, ()):
            if self._links.get(key) == track.track_id:
                del self._links[key]
