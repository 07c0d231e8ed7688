"""Types shared by the fusion roles.

The error, the noise parameters, Gaussian states, unprojected measurements, hypotheses
and 3D tracks.

Frames: NED centred on the ownship (the relative position intruder - ownship); angles are
the azimuth (from North towards East) and elevation (positive up) of that vector.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class FusionError(ValueError):
    """Bad input to the fusion: the message names the key and the allowed values."""


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi), rad."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class FusionNoise:
    """Noise and tuning parameters of the two constant-velocity filters (defaults documented).

    Attributes:
        q_angle_rad2_s3: PSD of the white angular acceleration driving azimuth and elevation,
            rad^2/s^3. Default 1e-4 (the rates random-walk by 0.01 rad/s in 1 s): the
            compromise of a sweep over 1e-5..1e-3 between smoothing (azimuth RMSE about
            0.8 mrad with 1 px noise on straight encounters) and lag when the ownship turns
            close to the intruder.
        q_range_m2_s3: PSD of the white range acceleration, m^2/s^3. Default 2.0 (the range
            rate random-walks by 1.4 m/s in 1 s): the ownship's actuation box (about
            +-2.5 m/s^2) acts along the line of sight only while it manoeuvres; the range
            rate's error is dominated by the range noise, not by this value.
        sigma_angle_px: 1-sigma detector centre noise, px (converted to rad through the
            camera's focal length). Default 1.0 px, the surrogate's default.
        sigma_log_range: 1-sigma of the log of the detector's range (log-normal range noise).
            Default 0.1 (10 % of the range), the surrogate's default.
        sigma_angle_rate0_rad_s: initial 1-sigma of the angle rates of a new track, rad/s.
            Default 0.1: a 10 m/s tangential speed at 100 m.
        sigma_range_rate0_mps: initial 1-sigma of the range rate of a new track, m/s.
            Default 20: closures up to 40 m/s (E4) at 2 sigma.
        range_gate_sigma: a range measurement whose normalised innovation exceeds this many
            sigma is not used for the range filter (the angles still are). Default 4.
        range_reset_after: after this many consecutive rejected ranges the range filter is
            re-initialised from the measurement. Default 3.
    """

    q_angle_rad2_s3: float = 1e-4
    q_range_m2_s3: float = 2.0
    sigma_angle_px: float = 1.0
    sigma_log_range: float = 0.1
    sigma_angle_rate0_rad_s: float = 0.1
    sigma_range_rate0_mps: float = 20.0
    range_gate_sigma: float = 4.0
    range_reset_after: int = 3

    def __post_init__(self) -> None:
        for key in (
            "q_angle_rad2_s3",
            "q_range_m2_s3",
            "sigma_angle_px",
            "sigma_log_range",
            "sigma_angle_rate0_rad_s",
            "sigma_range_rate0_mps",
            "range_gate_sigma",
        ):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise FusionError(f"FusionNoise.{key}: {value!r}; allowed: a finite value > 0")
        if self.range_reset_after < 1:
            raise FusionError(
                f"FusionNoise.range_reset_after: {self.range_reset_after!r}; allowed: an int >= 1"
            )


def _readonly(values: tuple[float, ...], shape: tuple[int, ...]) -> np.ndarray:
    a = np.array(values, dtype=float).reshape(shape)
    a.flags.writeable = False
    return a


def _floats(value: object, size: int, key: str) -> tuple[float, ...]:
    """``value`` (array-like) as a flat tuple of ``size`` floats, else FusionError."""
    flat = np.asarray(value, dtype=float).ravel()
    if flat.size != size:
        raise FusionError(f"{key}: {flat.size} values; allowed: {size}")
    return tuple(flat.tolist())


_tuple_new = tuple.__new__


class _GaussianFields(NamedTuple):
    xt: tuple[float, ...]
    Pt: tuple[float, ...]
    time_s: float


class GaussianState(_GaussianFields):
    """A Gaussian state estimate at one time (immutable: a named tuple of floats).

    The filters work on the floats ``xt`` and ``Pt``; the arrays ``x`` and ``P`` are built
    from them when read (read-only), so the filters' many states cost no numpy allocation.

    Attributes:
        x: (n,) state mean (angles: az rad, el rad, az_dot rad/s, el_dot rad/s;
            range: r m, r_dot m/s).
        P: (n, n) covariance, in the units of x squared.
        time_s: time of validity, s.
        xt: x as a tuple of n floats.
        Pt: P as a tuple of n * n floats, row-major.
    """

    __slots__ = ()

    def __new__(cls, x: np.ndarray, P: np.ndarray, time_s: float) -> GaussianState:  # noqa: N803
        """A state from (n,) x and (n, n) P (any array-likes); FusionError on a size mismatch."""
        xt = _floats(x, np.size(x), "GaussianState.x")
        return _tuple_new(cls, (xt, _floats(P, len(xt) * len(xt), "GaussianState.P"), time_s))

    @classmethod
    def from_floats(
        cls,
        xt: tuple[float, ...],
        Pt: tuple[float, ...],  # noqa: N803
        time_s: float,
    ) -> GaussianState:
        """A state from n floats of x and n * n floats of P (row-major); no checks."""
        return _tuple_new(cls, (xt, Pt, time_s))

    @property
    def x(self) -> np.ndarray:
        """(n,) state mean (read-only)."""
        return _readonly(self.xt, (len(self.xt),))

    @property
    def P(self) -> np.ndarray:  # noqa: N802
        """(n, n) covariance (read-only)."""
        n = len(self.xt)
        return _readonly(self.Pt, (n, n))

    def __repr__(self) -> str:
        """GaussianState(x=..., P=..., time_s=...)."""
        return f"GaussianState(x={self.x!r}, P={self.P!r}, time_s={self.time_s!r})"


class _LosFields(NamedTuple):
    camera_id: int
    image_track_id: int
    time_s: float
    u_los_t: tuple[float, float, float]
    azimuth_rad: float
    elevation_rad: float
    range_m: float
    p_rel_t: tuple[float, float, float]
    J_t: tuple[float, float, float, float]
    confidence: float


class LosMeasurement(_LosFields):
    """An image track unprojected into the ownship-centred NED frame (immutable).

    A named tuple of floats; as for :class:`GaussianState`, the arrays are built when read.

    Attributes:
        camera_id: camera that saw it.
        image_track_id: image-level track id (unique per camera).
        time_s: capture time, s.
        u_los_ned: (3,) unit line of sight ownship -> intruder, NED.
        azimuth_rad: azimuth of u_los_ned from North towards East, rad in [-pi, pi).
        elevation_rad: elevation of u_los_ned, positive up, rad.
        range_m: distance ownship -> intruder from the detector's range, m.
        p_rel_ned: (3,) relative position intruder - ownship, NED, m.
        J_angles_px: (2, 2) Jacobian d(az, el) / d(u, v), rad/px.
        confidence: detector confidence in [0, 1].
        u_los_t, p_rel_t: u_los_ned, p_rel_ned as 3 floats.
        J_t: J_angles_px as 4 floats, row-major.
    """

    __slots__ = ()

    def __new__(
        cls,
        camera_id: int,
        image_track_id: int,
        time_s: float,
        u_los_ned: np.ndarray,
        azimuth_rad: float,
        elevation_rad: float,
        range_m: float,
        p_rel_ned: np.ndarray,
        J_angles_px: np.ndarray,  # noqa: N803
        confidence: float,
    ) -> LosMeasurement:
        """A measurement from arrays (as the fields are documented)."""
        return cls.from_floats(
            camera_id, image_track_id, time_s,
            _floats(u_los_ned, 3, "LosMeasurement.u_los_ned"), azimuth_rad, elevation_rad,
            range_m, _floats(p_rel_ned, 3, "LosMeasurement.p_rel_ned"),
            _floats(J_angles_px, 4, "LosMeasurement.J_angles_px"), confidence,
        )

    @classmethod
    def from_floats(
        cls,
        camera_id: int,
        image_track_id: int,
        time_s: float,
        u_los_t: tuple[float, float, float],
        azimuth_rad: float,
        elevation_rad: float,
        range_m: float,
        p_rel_t: tuple[float, float, float],
        J_t: tuple[float, float, float, float],  # noqa: N803
        confidence: float,
    ) -> LosMeasurement:
        """A measurement from floats (the vectors and the Jacobian as tuples, row-major)."""
        return _tuple_new(
            cls,
            (
                camera_id,
                image_track_id,
                time_s,
                u_los_t,
                azimuth_rad,
                elevation_rad,
                range_m,
                p_rel_t,
                J_t,
                confidence,
            ),
        )

    @property
    def u_los_ned(self) -> np.ndarray:
        """(3,) unit line of sight, NED (read-only)."""
        return _readonly(self.u_los_t, (3,))

    @property
    def p_rel_ned(self) -> np.ndarray:
        """(3,) relative position, NED, m (read-only)."""
        return _readonly(self.p_rel_t, (3,))

    @property
    def J_angles_px(self) -> np.ndarray:  # noqa: N802
        """(2, 2) Jacobian d(az, el) / d(u, v), rad/px (read-only)."""
        return _readonly(self.J_t, (2, 2))


@dataclass
class Track:
    """A 3D intruder track: two filter states and its bookkeeping (mutated by the tracker).

    Attributes:
        track_id: fused 3D track id.
        angle: state [az, el, az_dot, el_dot] (rad, rad/s) at its last update.
        range: state [r, r_dot] (m, m/s) at its last update.
        created_s: time of the first measurement, s.
        last_update_s: capture time of the last measurement, s.
        hit_times_s: capture times of recent frames with a measurement (distinct), s.
        confirmed: True once the initiator's rule confirmed it (stays True until deleted).
        n_updates: number of measurements used.
        last_frame_by_camera: camera id -> capture time of its last measurement used, s.
        range_rejections: consecutive range measurements rejected by the range gate.
        angle_now, range_now: the two states predicted to the latest fusion step (set by
            the tracker before it asks the deleter; None before the first step).
    """

    track_id: int
    angle: GaussianState
    range: GaussianState
    created_s: float
    last_update_s: float
    hit_times_s: deque[float] = field(default_factory=lambda: deque(maxlen=32))
    confirmed: bool = False
    n_updates: int = 1
    last_frame_by_camera: dict[int, float] = field(default_factory=dict)
    range_rejections: int = 0
    angle_now: GaussianState | None = None
    range_now: GaussianState | None = None


class Hypothesis(NamedTuple):
    """A measurement's association to a track, with the angle prediction it was gated on.

    Attributes:
        track: the associated track.
        prediction: the track's angle state predicted to the measurement's time.
        distance_rad: angle between the predicted and the measured line of sight, rad.
    """

    track: Track
    prediction: GaussianState
    distance_rad: float
