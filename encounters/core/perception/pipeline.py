"""Perception pipelines of the loop: what turns the truth into the estimates the CBF sees.

Every pipeline is called at two rates: ``sense`` at each perception tick (the cameras'
frame time: truth sampled now, released after the card's ``perception_latency_s``), and
``estimates`` at each fusion tick (the confirmed estimates the controller may use).

- ``truth``: exact relative states (:mod:`encounters.core.perception.truth`), no fusion (no
  detector or tracker part: the exact estimates go straight to the avoidance).
- ``surrogate``: image tracks drawn from the calibrated sensor model, fused by the card's
  tracker part (``stack.tracker``, default ``multiview``: the onboard
  :class:`visafe.fusion.MultiViewTracker`), exactly as detector output would be. A user's
  tracker gets the same image tracks (after the latency) with the odometry at every fusion
  tick, and only its ``confirmed`` estimates reach the avoidance. The loop's
  latency is the card's ``rates.perception_latency_s``; the sensor model's own latency is not
  added on top.
- ``rendered``: see :mod:`encounters.core.perception.rendered` (renderer + detector + fusion).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import aircraft
from aircraft import AircraftState
from encounters.core.cards import Card
from encounters.core.perception.delay import Delayed
from encounters.core.perception.parts import confirmed_estimates, track_uncertainty
from encounters.core.perception.rig import camera_models
from encounters.core.perception.surrogate import (
    IntruderTruth,
    SurrogatePerception,
    load_surrogate_model,
)
from encounters.core.perception.truth import TruthPerception
from visafe.stack import DetectorSetup, TrackerSetup, build
from visafe.types import ImageTrack, IntruderEstimate, Odometry


class PerceptionPipeline(Protocol):
    """Truth in, confirmed estimates out (see the module docstring)."""

    def sense(self, tick: int, time_s: float, own: AircraftState,
              intruders: list[AircraftState]) -> None:
        """Take one camera frame's worth of observations at a perception tick."""
        ...

    def estimates(self, tick: int, time_s: float, odometry: Odometry) -> list[IntruderEstimate]:
        """The confirmed estimates available to the controller at a fusion tick."""
        ...


class TruthPipeline:
    """``truth`` mode: exact estimates, held between perception frames."""

    def __init__(self, max_range_m: float | Sequence[float], latency_ticks: int) -> None:
        self._truth = TruthPerception(max_range_m)
        self._delayed = Delayed(latency_ticks)
        self._latest: list[IntruderEstimate] = []

    def sense(self, tick: int, time_s: float, own: AircraftState,
              intruders: list[AircraftState]) -> None:
        """Sample the exact estimates now; they are released after the latency."""
        self._delayed.push(tick, self._truth.estimates(own, intruders, time_s))

    def estimates(self, tick: int, time_s: float, odometry: Odometry) -> list[IntruderEstimate]:
        """The newest released sample (held between perception frames)."""
        for batch in self._delayed.pop_due(tick):
            self._latest = batch  # type: ignore[assignment]
        return self._latest


class SurrogatePipeline:
    """``surrogate`` mode: sensor-model image tracks -> onboard multi-view fusion."""

    def __init__(self, card: Card, frontal_diagonal_m: float | Sequence[float], rng,  # noqa: ANN001
                 latency_ticks: int, tracker_factory: Callable[[TrackerSetup], Any] | None = None
                 ) -> None:
        model = load_surrogate_model()
        rig = camera_models(card)
        cameras = [rig[c] for c in card.perception.cameras]
        self._sensor = SurrogatePerception(rig, model, weather=card.environment.weather,
                                           active_camera_ids=card.perception.cameras,
                                           frame_rate_hz=card.rates.perception_hz)
        self._tracker_spec = card.stack.tracker
        setup = TrackerSetup(tuple(cameras), 1.0 / card.rates.perception_hz, model.fusion_noise(),
                             card.perception.coast_out_of_view_s)
        self._tracker = (tracker_factory(setup) if tracker_factory is not None
                         else build("tracker", self._tracker_spec, setup))
        self._tracker_spec = getattr(self._tracker, "label", self._tracker_spec)
        self._rng = rng
        # one frontal diagonal per intruder, m (a single value for every intruder)
        self._diagonals_m = ((float(frontal_diagonal_m),) if isinstance(frontal_diagonal_m, (int, float))
                             else tuple(float(x) for x in frontal_diagonal_m))
        self._delayed = Delayed(latency_ticks)
        # per fusion step with confirmed tracks: parts.track_uncertainty's tuple (replay only)
        self.track_uncertainty: list[tuple] = []

    def sense(self, tick: int, time_s: float, own: AircraftState,
              intruders: list[AircraftState]) -> None:
        """Draw one frame of image tracks from the sensor model."""
        diagonals = self._diagonals_m
        truths = [IntruderTruth(s, diagonals[min(k, len(diagonals) - 1)])
                  for k, s in enumerate(intruders)]
        self._delayed.push(tick, self._sensor.capture(own, truths, self._rng, time_s))

    def estimates(self, tick: int, time_s: float, odometry: Odometry) -> list[IntruderEstimate]:
        """Fuse the image tracks released by now; return the confirmed tracks."""
        arrived: list[ImageTrack] = []
        for batch in self._delayed.pop_due(tick):
            arrived.extend(batch)  # type: ignore[arg-type]
        confirmed = confirmed_estimates(self._tracker_spec, self._tracker, arrived, odometry, time_s)
        step = track_uncertainty(self._tracker, confirmed, odometry, time_s)
        if step is not None:
            self.track_uncertainty.append(step)
        return confirmed


def build_pipeline(card: Card,
                   intruder_dimensions: aircraft.AirframeDimensions
                   | Sequence[aircraft.AirframeDimensions],
                   rng, latency_ticks: int,  # noqa: ANN001
                   tracker_factory: Callable[[TrackerSetup], Any] | None = None,
                   detector_factory: Callable[[DetectorSetup], Any] | None = None
                   ) -> PerceptionPipeline:
    """The card's perception mode as a pipeline.

    ``tracker_factory``, ``detector_factory``: build the tracker (surrogate, rendered) and the
    detector (rendered) instead of the card's ``stack.tracker`` and ``stack.detector`` (the
    companion process's).

    ``intruder_dimensions``: the intruder's dimensions, or one per intruder in the loop's order
    (truth mode's range and the surrogate's target size are then each intruder's own).
    """
    mode = card.perception.mode
    dims = ((intruder_dimensions,) if isinstance(intruder_dimensions, aircraft.AirframeDimensions)
            else tuple(intruder_dimensions))
    if mode == "truth":
        if card.perception.max_range_m:
            return TruthPipeline(card.perception.max_range_m, latency_ticks)
        ranges = [d.reliable_detection_range_m for d in dims]
        return TruthPipeline(ranges[0] if len(ranges) == 1 else ranges, latency_ticks)
    if mode == "surrogate":
        diagonals = [d.frontal_diagonal_m for d in dims]
        return SurrogatePipeline(card, diagonals[0] if len(diagonals) == 1 else diagonals, rng,
                                 latency_ticks, tracker_factory)
    from encounters.core.perception.rendered import RenderedPipeline

    return RenderedPipeline(card, rng, latency_ticks, tracker_factory=tracker_factory,
                            detector_factory=detector_factory)
