"""``surrogate`` perception: image tracks drawn from a sensor model instead of rendered frames.

The sensor model (DESIGN.md section 6) gives the probability of track as a logistic
function of the target's size in pixels (s = f l / r, l the frontal diagonal, r the range
from the camera), shifted and scaled by the horizon (target above or below it) and the
weather preset, or, where the detector's measured curve is not logistic (it need not rise
with size), as a binned table of the measured probability (:class:`TrackProbabilityTable`);
angular noise in pixels; log-normal range noise; false alarms per frame;
latency. Its defaults match the paper's figure (95 % probability of track at 7 px on the
1224 x 1024 frames, above the horizon, clear weather) until the detector's evaluation
writes a calibrated fit to ``surrogate_calibration.json`` beside this file.

Frames: NED at the site origin for the truth; camera x right, y down, z forward.
"""

from __future__ import annotations

import bisect
import json
import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from aircraft import AircraftState
from encounters.core.errors import VisafeSimError
from renderer.rig import DEFAULT_ACTIVE_CAMERAS, IMX264_FOCAL_PX
from visafe.fusion.states import FusionNoise
from visafe.fusion.unprojection import rotation_ned_body
from visafe.types import CameraModel, ImageTrack

CALIBRATION_PATH = Path(__file__).resolve().parent / "surrogate_calibration.json"
"""Where the detector's evaluation writes the calibrated sensor model."""

CALIBRATION_FORMAT = "visafe-surrogate-calibration"
CALIBRATION_VERSION = 1

PAPER_FOCAL_PX = IMX264_FOCAL_PX
"""Focal length of the rig's cameras at 1224 x 1024, px (DESIGN.md section 7)."""
PAPER_ACTIVE_CAMERA_IDS = DEFAULT_ACTIVE_CAMERAS
"""The two forward cameras of the six-camera rig (the paper ran AirTrack on two)."""

_P_MAX_DEFAULT = 0.995
_PX50_DEFAULT = 4.0
_Q95 = 0.95 / _P_MAX_DEFAULT
_SCALE_DEFAULT = (7.0 - _PX50_DEFAULT) / math.log(_Q95 / (1.0 - _Q95))
"""Logistic scale that puts the default curve at 0.95 at 7 px (about 0.984 px)."""


class SurrogateCalibrationError(VisafeSimError, ValueError):
    """The surrogate's parameters or calibration file are invalid (names key and allowed)."""


@dataclass(frozen=True)
class DetectabilityAdjustment:
    """How a condition (horizon, weather) changes the probability of track.

    Attributes:
        px50_offset_px: added to the logistic's 50 % point, px (> 0: needs a larger target).
        p_max_factor: multiplies the curve's plateau, in [0, 1].
    """

    px50_offset_px: float = 0.0
    p_max_factor: float = 1.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.px50_offset_px):
            raise SurrogateCalibrationError(
                f"px50_offset_px: {self.px50_offset_px!r}; allowed: a finite number"
            )
        if not 0.0 <= self.p_max_factor <= 1.0:
            raise SurrogateCalibrationError(
                f"p_max_factor: {self.p_max_factor!r}; allowed: a number in [0, 1]"
            )


_NO_CHANGE = DetectabilityAdjustment()


@dataclass(frozen=True)
class TrackProbabilityTable:
    """Measured probability of track, binned by the target's size (piecewise constant).

    P(track | s px, horizon, weather) = sigmoid(a_h[b(s)] + c_w(s)), b(s) the bin holding s
    (sizes beyond the ends fall in the end bins), a_h ``logit_above`` or ``logit_below``,
    c_w the preset's logit offset for sizes below ``weather_split_px`` or for the others
    (0 for a preset not listed). The fit (``visafe-sim eval-detector``, a logistic
    regression on these indicators) reproduces the measured number of tracked frames of
    every (horizon, size bin) cell and every (preset, size class), whatever the shape of
    the curve (it need not rise with size).

    Attributes:
        size_edges_px: (B+1,) increasing bin edges, px (the last may be inf).
        logit_above: (B,) logit of P(track) per bin, target above the horizon.
        logit_below: (B,) logit of P(track) per bin, target below the horizon.
        weather_split_px: size splitting the two weather offsets, px.
        weather_logit_offsets: (name, offset below the split, offset at or above it) per
            preset, logit units.
    """

    size_edges_px: tuple[float, ...]
    logit_above: tuple[float, ...]
    logit_below: tuple[float, ...]
    weather_split_px: float = 7.0
    weather_logit_offsets: tuple[tuple[str, float, float], ...] = ()
    _edges: np.ndarray = field(init=False, repr=False, compare=False)
    _logit: np.ndarray = field(init=False, repr=False, compare=False)
    _offsets: Mapping[str, tuple[float, float]] = field(init=False, repr=False, compare=False)
    _lists: tuple[list[float], list[float], list[float]] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        e = np.asarray(self.size_edges_px, float)
        nb = len(e) - 1
        if nb < 1 or np.any(np.isnan(e)) or np.any(np.diff(e) <= 0.0) or not np.isfinite(e[0]):
            raise SurrogateCalibrationError(
                f"size_edges_px: {self.size_edges_px!r}; allowed: >= 2 increasing edges, px"
            )
        for key in ("logit_above", "logit_below"):
            v = np.asarray(getattr(self, key), float)
            if v.shape != (nb,) or np.any(~np.isfinite(v)):
                raise SurrogateCalibrationError(
                    f"{key}: {getattr(self, key)!r}; allowed: {nb} finite numbers"
                )
        _positive("weather_split_px", self.weather_split_px, allow_zero=True)
        off: dict[str, tuple[float, float]] = {}
        for name, lo, hi in self.weather_logit_offsets:
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise SurrogateCalibrationError(
                    f"weather_logit_offsets.{name}: {(lo, hi)!r}; allowed: finite numbers"
                )
            off[str(name)] = (float(lo), float(hi))
        object.__setattr__(self, "_edges", e)
        object.__setattr__(self, "_logit", np.stack([np.asarray(self.logit_below, float),
                                                     np.asarray(self.logit_above, float)]))
        object.__setattr__(self, "_offsets", off)
        object.__setattr__(self, "_lists", ([float(v) for v in e],
                                            [float(v) for v in self.logit_below],
                                            [float(v) for v in self.logit_above]))

    def bin_index(self, size_px: float | np.ndarray) -> np.ndarray:
        """Bin of each size (end bins for sizes beyond the edges)."""
        b = np.searchsorted(self._edges, np.asarray(size_px, float), side="right") - 1
        return np.clip(b, 0, len(self._edges) - 2)

    def probability(
        self, size_px: float | np.ndarray, above_horizon: bool, weather: str
    ) -> float | np.ndarray:
        """P(track) of targets of ``size_px`` px (a number or an array)."""
        lo, hi = self._offsets.get(weather, (0.0, 0.0))
        if isinstance(size_px, (int, float)):  # the per-frame path: no numpy overhead
            edges, below, above = self._lists
            sz = float(size_px)
            k = min(max(bisect.bisect_right(edges, sz) - 1, 0), len(edges) - 2)
            z = (above if above_horizon else below)[k] + (lo if sz < self.weather_split_px else hi)
            return 1.0 / (1.0 + math.exp(-min(60.0, max(-60.0, z))))
        s = np.asarray(size_px, float)
        z = self._logit[1 if above_horizon else 0][self.bin_index(s)]
        z = z + np.where(s < self.weather_split_px, lo, hi)
        p = 1.0 / (1.0 + np.exp(-np.clip(z, -60.0, 60.0)))
        return float(p) if np.ndim(p) == 0 else p

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready table (an infinite last edge is written as null)."""
        return {
            "size_edges_px": [None if math.isinf(v) else float(v) for v in self.size_edges_px],
            "logit_above": [float(v) for v in self.logit_above],
            "logit_below": [float(v) for v in self.logit_below],
            "weather_split_px": float(self.weather_split_px),
            "weather_logit_offsets": {n: [lo, hi] for n, lo, hi in self.weather_logit_offsets},
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "table") -> TrackProbabilityTable:  # noqa: ANN401
        """Read :meth:`to_dict`'s form; unknown keys raise."""
        allowed = ("size_edges_px", "logit_above", "logit_below", "weather_split_px",
                   "weather_logit_offsets")
        if not isinstance(data, Mapping):
            raise SurrogateCalibrationError(f"{where}: allowed: an object with {allowed}")
        for key in data:
            if key not in allowed:
                raise SurrogateCalibrationError(
                    f"{where}.{key}: unknown key; allowed: {', '.join(allowed)}"
                )
        try:
            edges = tuple(math.inf if v is None else float(v) for v in data["size_edges_px"])
            wo = data.get("weather_logit_offsets", {})
            if not isinstance(wo, Mapping):
                raise TypeError("weather_logit_offsets: an object {preset: [offset, offset]}")
            return cls(
                size_edges_px=edges,
                logit_above=tuple(float(v) for v in data["logit_above"]),
                logit_below=tuple(float(v) for v in data["logit_below"]),
                weather_split_px=float(data.get("weather_split_px", 7.0)),
                weather_logit_offsets=tuple((str(n), float(v[0]), float(v[1]))
                                            for n, v in wo.items()),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            if isinstance(exc, SurrogateCalibrationError):
                raise
            raise SurrogateCalibrationError(
                f"{where}: invalid ({exc}); allowed: {', '.join(allowed)}"
            ) from None


DEFAULT_WEATHER: tuple[tuple[str, DetectabilityAdjustment], ...] = (
    ("clear_noon", _NO_CHANGE),
    ("clear_morning", DetectabilityAdjustment(0.3, 1.0)),
    ("low_sun", DetectabilityAdjustment(1.5, 0.95)),
    ("dusk", DetectabilityAdjustment(2.0, 0.9)),
    ("overcast", DetectabilityAdjustment(0.5, 1.0)),
    ("scattered_clouds", DetectabilityAdjustment(0.5, 0.98)),
    ("broken_clouds", DetectabilityAdjustment(1.0, 0.97)),
    ("haze", DetectabilityAdjustment(3.0, 0.9)),
    ("light_fog", DetectabilityAdjustment(4.0, 0.85)),
    ("low_contrast_rain", DetectabilityAdjustment(3.0, 0.85)),
)
"""Placeholder per-preset adjustments (the cards' ten presets) until calibrated: clear noon
is the reference; the others need a larger target, haze/fog/rain the most."""


@dataclass(frozen=True)
class SurrogateSensorModel:
    """Sensor model of the detector + image tracker, per camera frame.

    P(track | s px, horizon, weather) = clip(p_max f_h f_w) * logistic((s - px50 - o_h - o_w)
    / scale), with f_*, o_* the adjustments' p_max_factor and px50_offset_px (f_h, o_h only
    below the horizon); with a ``table``, the table's binned probability instead
    (:class:`TrackProbabilityTable`; the weather name must still be one of ``weather``).

    Attributes:
        px50_px: size of the 50 % point of the reference curve, px. Default 4.0.
        scale_px: logistic scale, px. Default about 0.984, so that the reference curve is
            0.95 at 7 px (the paper's 14 px on the 2448-px sensor).
        p_max: plateau of the reference curve. Default 0.995.
        below_horizon: adjustment for a target below the horizon (against the ground).
            Default +3 px, x0.85 (a placeholder; the paper's stack struggles there).
        weather: per-preset adjustments, (name, adjustment) pairs; names are the cards'.
        sigma_angle_px: 1-sigma of the box centre, per image axis, px. Default 1.0.
        sigma_log_range: 1-sigma of ln(range estimate / true range). Default 0.1.
        false_alarms_per_frame: mean number of false image tracks per camera frame
            (Poisson). Default 0.01 (one every 12.5 s per camera at 8 Hz).
        false_alarm_range_m: (2,) range of false alarms, log-uniform, m. Default 30-800.
        false_alarm_size_px: (2,) box size of false alarms, uniform, px. Default 2-8.
        latency_s: delay from capture to the image tracks' availability, s. Default 0.125
            (one frame of the paper's 8 Hz detector).
        max_missed_frames: an image track keeps its id through this many missed frames;
            after more it restarts under a new id. Default 2.
        table: the measured, binned probability of track; when set it replaces the
            logistic curve and its adjustments. Default None.
        source: where the parameters come from (provenance, free text).
    """

    px50_px: float = _PX50_DEFAULT
    scale_px: float = _SCALE_DEFAULT
    p_max: float = _P_MAX_DEFAULT
    below_horizon: DetectabilityAdjustment = DetectabilityAdjustment(3.0, 0.85)
    weather: tuple[tuple[str, DetectabilityAdjustment], ...] = DEFAULT_WEATHER
    sigma_angle_px: float = 1.0
    sigma_log_range: float = 0.1
    false_alarms_per_frame: float = 0.01
    false_alarm_range_m: tuple[float, float] = (30.0, 800.0)
    false_alarm_size_px: tuple[float, float] = (2.0, 8.0)
    latency_s: float = 0.125
    max_missed_frames: int = 2
    table: TrackProbabilityTable | None = None
    source: str = "paper default: 95 % probability of track at 7 px (DESIGN.md section 6)"
    _weather_map: Mapping[str, DetectabilityAdjustment] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        _positive("px50_px", self.px50_px, allow_zero=True)
        _positive("scale_px", self.scale_px)
        if not 0.0 < self.p_max <= 1.0:
            raise SurrogateCalibrationError(f"p_max: {self.p_max!r}; allowed: (0, 1]")
        _positive("sigma_angle_px", self.sigma_angle_px, allow_zero=True)
        _positive("sigma_log_range", self.sigma_log_range, allow_zero=True)
        _positive("false_alarms_per_frame", self.false_alarms_per_frame, allow_zero=True)
        _positive("latency_s", self.latency_s, allow_zero=True)
        for key in ("false_alarm_range_m", "false_alarm_size_px"):
            lo, hi = getattr(self, key)
            if not (0.0 < lo <= hi and math.isfinite(hi)):
                raise SurrogateCalibrationError(
                    f"{key}: {(lo, hi)!r}; allowed: (low, high) with 0 < low <= high"
                )
        if self.max_missed_frames < 0:
            raise SurrogateCalibrationError(
                f"max_missed_frames: {self.max_missed_frames!r}; allowed: an int >= 0"
            )
        names = [n for n, _ in self.weather]
        if not names or len(set(names)) != len(names):
            raise SurrogateCalibrationError(
                f"weather: {names!r}; allowed: a non-empty list of distinct preset names"
            )
        object.__setattr__(self, "_weather_map", dict(self.weather))

    @property
    def weather_names(self) -> tuple[str, ...]:
        """The weather presets the model knows."""
        return tuple(n for n, _ in self.weather)

    def weather_adjustment(self, weather: str) -> DetectabilityAdjustment:
        """Return the adjustment of a weather preset (unknown names raise, naming the allowed)."""
        try:
            return self._weather_map[weather]
        except KeyError:
            raise SurrogateCalibrationError(
                f"weather: {weather!r}; allowed: {', '.join(self.weather_names)}"
            ) from None

    def probability_of_track(
        self, size_px: float | np.ndarray, above_horizon: bool = True, weather: str = "clear_noon"
    ) -> float | np.ndarray:
        """Probability that a target of ``size_px`` pixels is tracked in one frame."""
        w = self.weather_adjustment(weather)
        if self.table is not None:
            return self.table.probability(size_px, above_horizon, weather)
        offset = self.px50_px + w.px50_offset_px
        plateau = self.p_max * w.p_max_factor
        if not above_horizon:
            offset += self.below_horizon.px50_offset_px
            plateau *= self.below_horizon.p_max_factor
        z = (np.asarray(size_px, dtype=float) - offset) / self.scale_px
        p = min(1.0, plateau) / (1.0 + np.exp(-np.clip(z, -60.0, 60.0)))
        return float(p) if np.ndim(p) == 0 else p

    def draw_false_alarms(
        self, cam: CameraModel, rng: np.random.Generator, time_s: float,
        new_id: Callable[[int], int],
    ) -> list[ImageTrack]:
        """One camera frame's false image tracks, numbered by ``new_id(camera_id)``.

        A Poisson count, each uniform in the image, log-uniform in range, uniform in size.
        """
        if self.false_alarms_per_frame <= 0.0:
            return []
        n = int(rng.poisson(self.false_alarms_per_frame))
        out = []
        lo_r, hi_r = self.false_alarm_range_m
        lo_s, hi_s = self.false_alarm_size_px
        for _ in range(n):
            size = float(rng.uniform(lo_s, hi_s))
            out.append(
                ImageTrack(
                    camera_id=cam.camera_id,
                    time_s=time_s,
                    track_id=new_id(cam.camera_id),
                    center_px=np.array(
                        [rng.uniform(0.0, cam.width_px), rng.uniform(0.0, cam.height_px)]
                    ),
                    box_wh_px=np.array([size, size]) / math.sqrt(2.0),
                    confidence=float(rng.uniform(0.5, 1.0)),
                    range_m=float(math.exp(rng.uniform(math.log(lo_r), math.log(hi_r)))),
                )
            )
        return out

    def fusion_noise(self, base: FusionNoise | None = None) -> FusionNoise:
        """Return the fusion's noise matched to this sensor model (angle and range noise)."""
        base = base if base is not None else FusionNoise()
        return replace(
            base,
            sigma_angle_px=max(self.sigma_angle_px, 1e-3),
            sigma_log_range=max(self.sigma_log_range, 1e-3),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (the ``model`` object of the calibration file)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            if not f.init:
                continue
            value = getattr(self, f.name)
            if f.name == "below_horizon":
                value = _adj_to_dict(value)
            elif f.name == "weather":
                value = {n: _adj_to_dict(a) for n, a in value}
            elif f.name == "table":
                value = None if value is None else value.to_dict()
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "model") -> SurrogateSensorModel:
        """Parameters from a mapping; absent keys keep their defaults, unknown keys raise."""
        allowed = [f.name for f in fields(cls) if f.init]
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key not in allowed:
                raise SurrogateCalibrationError(
                    f"{source}.{key}: unknown key; allowed: {', '.join(allowed)}"
                )
            try:
                if key == "below_horizon":
                    value = _adj_from_dict(value, f"{source}.{key}")
                elif key == "weather":
                    if not isinstance(value, Mapping):
                        raise TypeError("an object {preset: adjustment}")
                    value = tuple(
                        (str(n), _adj_from_dict(a, f"{source}.weather.{n}"))
                        for n, a in value.items()
                    )
                elif key in ("false_alarm_range_m", "false_alarm_size_px"):
                    lo, hi = value
                    value = (float(lo), float(hi))
                elif key == "max_missed_frames":
                    if isinstance(value, bool) or int(value) != value:
                        raise TypeError("an integer")
                    value = int(value)
                elif key == "source":
                    value = str(value)
                elif key == "table":
                    value = (None if value is None
                             else TrackProbabilityTable.from_dict(value, f"{source}.table"))
                else:
                    if isinstance(value, bool):
                        raise TypeError("a number")
                    value = float(value)
            except (TypeError, ValueError) as exc:
                if isinstance(exc, SurrogateCalibrationError):
                    raise
                raise SurrogateCalibrationError(
                    f"{source}.{key}: {value!r} is invalid; allowed: {exc}"
                ) from None
            kwargs[key] = value
        return cls(**kwargs)


def _positive(key: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise SurrogateCalibrationError(f"{key}: {value!r}; allowed: a finite number {bound}")


def _adj_to_dict(adj: DetectabilityAdjustment) -> dict[str, float]:
    return {"px50_offset_px": adj.px50_offset_px, "p_max_factor": adj.p_max_factor}


def _adj_from_dict(data: Any, where: str) -> DetectabilityAdjustment:  # noqa: ANN401
    if not isinstance(data, Mapping):
        raise SurrogateCalibrationError(
            f"{where}: {data!r}; allowed: an object with px50_offset_px, p_max_factor"
        )
    allowed = ("px50_offset_px", "p_max_factor")
    for key in data:
        if key not in allowed:
            raise SurrogateCalibrationError(
                f"{where}.{key}: unknown key; allowed: {', '.join(allowed)}"
            )
    return DetectabilityAdjustment(
        px50_offset_px=float(data.get("px50_offset_px", 0.0)),
        p_max_factor=float(data.get("p_max_factor", 1.0)),
    )


def load_surrogate_model(path: Path | str | None = None) -> SurrogateSensorModel:
    """Load the calibrated model from ``path`` (default :data:`CALIBRATION_PATH`) or defaults.

    A missing file gives the paper's defaults; a malformed one raises
    :class:`SurrogateCalibrationError` naming the file and the key.
    """
    p = Path(path) if path is not None else CALIBRATION_PATH
    if not p.exists():
        return SurrogateSensorModel()
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SurrogateCalibrationError(f"{p}: not readable JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise SurrogateCalibrationError(f"{p}: top level must be an object")
    if doc.get("format") != CALIBRATION_FORMAT:
        raise SurrogateCalibrationError(
            f"{p}: format: {doc.get('format')!r}; allowed: {CALIBRATION_FORMAT!r}"
        )
    if doc.get("version") != CALIBRATION_VERSION:
        raise SurrogateCalibrationError(
            f"{p}: version: {doc.get('version')!r}; allowed: {CALIBRATION_VERSION}"
        )
    extra = set(doc) - {"format", "version", "model", "fit"}
    if extra:
        raise SurrogateCalibrationError(
            f"{p}: {sorted(extra)[0]}: unknown key; allowed: format, version, model, fit"
        )
    model = doc.get("model")
    if not isinstance(model, dict):
        raise SurrogateCalibrationError(f"{p}: model: missing or not an object")
    return SurrogateSensorModel.from_dict(model, source=f"{p}: model")


def write_surrogate_calibration(
    model: SurrogateSensorModel,
    path: Path | str | None = None,
    fit: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``model`` as a calibration file (default :data:`CALIBRATION_PATH`).

    Args:
        model: the fitted sensor model.
        path: destination; default the file the surrogate mode reads.
        fit: optional JSON-ready description of the fit (data set, seeds, sample counts,
            residuals); stored under ``fit`` and not read back.

    Returns:
        The path written.
    """
    p = Path(path) if path is not None else CALIBRATION_PATH
    doc: dict[str, Any] = {
        "format": CALIBRATION_FORMAT,
        "version": CALIBRATION_VERSION,
        "model": model.to_dict(),
    }
    if fit is not None:
        doc["fit"] = dict(fit)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
    return p


@dataclass(frozen=True)
class IntruderTruth:
    """An intruder's truth as the surrogate needs it.

    Attributes:
        state: the intruder's truth state (p_ned, v_ned used), NED at the site origin.
        frontal_diagonal_m: the frontal diagonal l of its silhouette, m.
    """

    state: AircraftState
    frontal_diagonal_m: float


@dataclass(frozen=True)
class TargetView:
    """Where one intruder falls in one camera (truth, before any noise).

    Attributes:
        camera_id: the camera.
        center_px: (2,) true u, v of the intruder's centre, px.
        range_m: distance camera -> intruder, m.
        size_px: f l / range, px.
        above_horizon: True if the intruder is at or above the ownship's horizon.
    """

    camera_id: int
    center_px: np.ndarray
    range_m: float
    size_px: float
    above_horizon: bool


class SurrogatePerception:
    """Image tracks drawn from a :class:`SurrogateSensorModel`, per camera frame.

    Use :meth:`capture` at each camera frame (its image tracks at once, no latency), or
    :meth:`update` at any rate (e.g. the 24 Hz fusion): it captures when a frame is due at
    ``frame_rate_hz`` and returns the image tracks whose latency has elapsed.

    Args:
        cameras: the rig's CameraModels.
        model: the sensor model; default :func:`load_surrogate_model` (the calibration file
            if present, else the paper's defaults).
        weather: the weather preset (a name of ``model.weather``).
        active_camera_ids: the cameras that run the detector; default all of ``cameras``.
        frame_rate_hz: detector frame rate per camera for :meth:`update`, Hz. Default 8.
    """

    def __init__(
        self,
        cameras: Sequence[CameraModel],
        model: SurrogateSensorModel | None = None,
        weather: str = "clear_noon",
        active_camera_ids: Sequence[int] | None = None,
        frame_rate_hz: float = 8.0,
    ) -> None:
        self.model = model if model is not None else load_surrogate_model()
        self.model.weather_adjustment(weather)  # validates the name
        self.weather = weather
        by_id = {c.camera_id: c for c in cameras}
        ids = list(by_id) if active_camera_ids is None else list(active_camera_ids)
        for cid in ids:
            if cid not in by_id:
                raise SurrogateCalibrationError(
                    f"active_camera_ids: {cid!r}; allowed: {sorted(by_id)}"
                )
        if not frame_rate_hz > 0.0:
            raise SurrogateCalibrationError(f"frame_rate_hz: {frame_rate_hz!r}; allowed: > 0")
        self.cameras = tuple(by_id[c] for c in ids)
        self.frame_period_s = 1.0 / frame_rate_hz
        self._next_id = {c.camera_id: 1 for c in self.cameras}
        # (camera_id, intruder index) -> [image track id, frames missed since last hit]
        self._links: dict[tuple[int, int], list[int]] = {}
        self._pending: deque[tuple[float, list[ImageTrack]]] = deque()
        self._next_frame_s: float | None = None

    def reset(self) -> None:
        """Forget image-track ids, pending image tracks and the frame schedule."""
        self._next_id = {c.camera_id: 1 for c in self.cameras}
        self._links.clear()
        self._pending.clear()
        self._next_frame_s = None

    def views(
        self, ownship: AircraftState, intruders: Sequence[IntruderTruth]
    ) -> list[tuple[int, TargetView]]:
        """Return every (intruder index, view) of an intruder inside an active camera's image."""
        return [
            (
                k,
                TargetView(
                    camera_id=cam.camera_id,
                    center_px=np.array([u, v]),
                    range_m=rng,
                    size_px=size,
                    above_horizon=above,
                ),
            )
            for k, cam, u, v, rng, size, above in self._views(ownship, intruders)
        ]

    def _camera_geometry(self) -> list[tuple[CameraModel, np.ndarray, np.ndarray | None]]:
        """(camera, R_body_cam.T, t_body_cam_m or None if zero) of the active cameras, cached."""
        cached = self.__dict__.get("_geometry")
        if cached is None or cached[0] is not self.cameras:
            geo = [
                (cam, cam.R_body_cam.T, cam.t_body_cam_m if np.any(cam.t_body_cam_m) else None)
                for cam in self.cameras
            ]
            cached = (self.cameras, geo)
            self.__dict__["_geometry"] = cached
        return cached[1]

    def _views(
        self, ownship: AircraftState, intruders: Sequence[IntruderTruth]
    ) -> list[tuple[int, CameraModel, float, float, float, float, bool]]:
        """:meth:`views` as floats: (k, camera, u px, v px, range m, size px, above horizon).

        The same numpy products as ever (the results are bit-identical to the earlier
        code); the per-frame savings are the cached camera transposes, floats instead of
        small arrays, and the norm as sqrt(p . p) (what ``np.linalg.norm`` computes).
        """
        R_body_ned = rotation_ned_body(ownship.euler_rad).T
        p_own = ownship.p_ned
        geometry = self._camera_geometry()
        out = []
        for k, intr in enumerate(intruders):
            p_rel_ned = np.asarray(intr.state.p_ned, dtype=float) - p_own
            p_rel_body = R_body_ned @ p_rel_ned
            above = bool(p_rel_ned[2] <= 0.0)
            for cam, R_cam_body, t in geometry:
                # x - 0.0 == x exactly, so a camera at the body origin skips the subtraction.
                p_cam = R_cam_body @ (p_rel_body if t is None else p_rel_body - t)
                x, y, z = p_cam.tolist()
                if z <= 0.0:
                    continue
                u = cam.fx_px * x / z + cam.cx_px
                v = cam.fy_px * y / z + cam.cy_px
                if not (0.0 <= u < cam.width_px and 0.0 <= v < cam.height_px):
                    continue
                rng = math.sqrt(float(p_cam.dot(p_cam)))
                out.append((k, cam, u, v, rng, cam.fx_px * intr.frontal_diagonal_m / rng, above))
        return out

    def capture(
        self,
        ownship: AircraftState,
        intruders: Sequence[IntruderTruth],
        rng: np.random.Generator,
        time_s: float,
    ) -> list[ImageTrack]:
        """Draw the image tracks of one frame of every active camera captured at ``time_s``.

        Args:
            ownship: the ownship's truth (p_ned, euler_rad used).
            intruders: the intruders' truth.
            rng: the random generator (detection draws, noise, false alarms).
            time_s: capture time, s (the image tracks' time_s).
        """
        m = self.model
        # The same draws in the same order as ever; the arithmetic on floats gives the same
        # bits as the earlier 2-vector numpy expressions (one rounding per operation).
        seen: dict[int, list[tuple[int, float, float, float, float, bool]]] = {
            c.camera_id: [] for c in self.cameras
        }
        for k, cam, u, v, r, size, above in self._views(ownship, intruders):
            seen[cam.camera_id].append((k, u, v, r, size, above))
        out: list[ImageTrack] = []
        sigma_px = m.sigma_angle_px
        for cam in self.cameras:
            cid = cam.camera_id
            hit: set[int] = set()
            for k, u, v, r, size, above in seen[cid]:
                p = m.probability_of_track(size, above, self.weather)
                if rng.random() >= p:
                    continue
                n_u, n_v = rng.standard_normal(2).tolist()
                cu, cv = u + sigma_px * n_u, v + sigma_px * n_v
                if not (0.0 <= cu < cam.width_px and 0.0 <= cv < cam.height_px):
                    continue
                hit.add(k)
                side = size / math.sqrt(2.0)
                out.append(
                    ImageTrack(
                        camera_id=cid,
                        time_s=time_s,
                        track_id=self._image_track_id(cid, k),
                        center_px=np.array([cu, cv]),
                        box_wh_px=np.array([side, side]),
                        confidence=float(p),
                        range_m=r * math.exp(m.sigma_log_range * rng.standard_normal()),
                    )
                )
            if self._links:
                for key, link in self._links.items():
                    if key[0] == cid and key[1] not in hit:
                        link[1] += 1
            out.extend(m.draw_false_alarms(cam, rng, time_s, self._new_id))
        return out

    def _image_track_id(self, camera_id: int, intruder: int) -> int:
        link = self._links.get((camera_id, intruder))
        if link is None or link[1] > self.model.max_missed_frames:
            link = [self._new_id(camera_id), 0]
            self._links[(camera_id, intruder)] = link
        link[1] = 0
        return link[0]

    def _new_id(self, camera_id: int) -> int:
        i = self._next_id[camera_id]
        self._next_id[camera_id] = i + 1
        return i

    def update(
        self,
        ownship: AircraftState,
        intruders: Sequence[IntruderTruth],
        rng: np.random.Generator,
        time_s: float,
    ) -> list[ImageTrack]:
        """Capture if a frame is due at ``time_s``; return the image tracks now available.

        The first call captures a frame; later frames follow every ``frame_period_s``.
        Image tracks become available ``model.latency_s`` after their capture; they are
        returned once, ordered by capture time.
        """
        if self._next_frame_s is None:
            self._next_frame_s = time_s
        if time_s >= self._next_frame_s - 1e-9:
            tracks = self.capture(ownship, intruders, rng, time_s)
            self._pending.append((time_s + self.model.latency_s, tracks))
            while self._next_frame_s <= time_s + 1e-9:
                self._next_frame_s += self.frame_period_s
        return self.poll(time_s)

    def poll(self, time_s: float) -> list[ImageTrack]:
        """Return the queued image tracks whose release time has come (each once)."""
        out: list[ImageTrack] = []
        while self._pending and self._pending[0][0] <= time_s + 1e-9:
            out.extend(self._pending.popleft()[1])
        return out
