"""Track initiation (a tentative track from an unassociated measurement) and confirmation."""

from __future__ import annotations

from abc import ABC, abstractmethod

from visafe.fusion.states import FusionError, FusionNoise, GaussianState, LosMeasurement, Track


class Initiator(ABC):
    """Starts tentative tracks and decides when they are confirmed."""

    @abstractmethod
    def initiate(self, measurement: LosMeasurement, track_id: int) -> Track:
        """Start a tentative track from ``measurement``."""

    @abstractmethod
    def record_hit(self, track: Track, time_s: float) -> None:
        """Note that ``track`` received a measurement captured at ``time_s``; maybe confirm it."""


class MOfNInitiator(Initiator):
    """Confirms a track once it has hits in at least M of the last N camera frames.

    Hits are distinct capture times (two cameras seeing the same frame count once).

    Args:
        noise: the filters' noise (initial covariances).
        m_hits: hits needed, M. Default 4.
        n_frames: window, in frames, N. Default 6.
        frame_period_s: camera frame period, s. Default 1/8 (8 Hz detector).
    """

    def __init__(
        self,
        noise: FusionNoise,
        m_hits: int = 4,
        n_frames: int = 6,
        frame_period_s: float = 1.0 / 8.0,
    ) -> None:
        if not 1 <= m_hits <= n_frames:
            raise FusionError(
                f"m_hits, n_frames: {m_hits!r}, {n_frames!r}; allowed: 1 <= m_hits <= n_frames"
            )
        if not frame_period_s > 0.0:
            raise FusionError(f"frame_period_s: {frame_period_s!r}; allowed: a value > 0")
        self._noise = noise
        self._m = m_hits
        # Half a frame of slack so that jitter in capture times does not drop a frame.
        self._window_s = (n_frames - 0.5) * frame_period_s

    def initiate(self, measurement: LosMeasurement, track_id: int) -> Track:
        """Angles and range from the measurement, rates zero with the default spreads."""
        J = measurement.J_angles_px
        (r00, r01), (r10, r11) = ((self._noise.sigma_angle_px**2) * (J @ J.T)).tolist()
        s_rate = self._noise.sigma_angle_rate0_rad_s
        v_rate = s_rate * s_rate
        angle = GaussianState.from_floats(
            (measurement.azimuth_rad, measurement.elevation_rad, 0.0, 0.0),
            (r00, r01, 0.0, 0.0, r10, r11, 0.0, 0.0, 0.0, 0.0, v_rate, 0.0, 0.0, 0.0, 0.0, v_rate),
            measurement.time_s,
        )
        r = measurement.range_m
        s_r = self._noise.sigma_log_range * r
        s_rdot = self._noise.sigma_range_rate0_mps
        rng = GaussianState.from_floats(
            (r, 0.0), (s_r * s_r, 0.0, 0.0, s_rdot * s_rdot), measurement.time_s
        )
        track = Track(
            track_id=track_id,
            angle=angle,
            range=rng,
            created_s=measurement.time_s,
            last_update_s=measurement.time_s,
        )
        track.last_frame_by_camera[measurement.camera_id] = measurement.time_s
        self.record_hit(track, measurement.time_s)
        return track

    def record_hit(self, track: Track, time_s: float) -> None:
        """Append a distinct hit time and apply the M-of-N rule."""
        hits = track.hit_times_s
        if not hits or abs(hits[-1] - time_s) > 1e-3:
            hits.append(time_s)
        if track.confirmed:
            return
        t0 = time_s - self._window_s
        n = 0
        for t in reversed(hits):
            if t < t0:
                break
            n += 1
        if n >= self._m:
            track.confirmed = True

    @property
    def window_s(self) -> float:
        """Confirmation window, s."""
        return self._window_s

    @property
    def m_hits(self) -> int:
        """Hits needed to confirm."""
        return self._m
