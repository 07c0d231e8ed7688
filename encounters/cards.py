"""Encounter cards: TOML files parsed with tomllib into frozen dataclasses.

Configuration merges three layers: the defaults of the dataclasses below, then the card's
TOML, then ``--set key=value`` overrides (values parsed as TOML literals). Every key is
checked: unknown keys, wrong types, NaN, out-of-range values and rates that do not divide the
600 Hz tick raise :class:`~encounters.errors.CardError` naming the file, the key and what is
allowed.

Units are SI; angles in cards are degrees (``*_deg``) and become radians inside the loop.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from encounters.errors import CardError

TICK_HZ = 600

GEOMETRIES = ("head-on", "overtake", "crossing")
HORIZONS = ("above", "below")
PERCEPTION_MODES = ("truth", "surrogate", "rendered")
SETPOINT_BASES = ("odometry", "command", "lead")
INTRUDER_PLATFORMS = ("multirotor", "vtol")
OWNSHIP_PLATFORMS = ("x6",)
DISTRIBUTIONS = ("uniform", "normal")
SIDES = ("left", "right")
WEATHERS = (
    "clear_noon",
    "clear_morning",
    "low_sun",
    "dusk",
    "overcast",
    "scattered_clouds",
    "broken_clouds",
    "haze",
    "light_fog",
    "low_contrast_rain",
)


def _f(default: float, lo: float | None = None, hi: float | None = None, *,
       lo_open: bool = False, doc: str = "") -> Any:
    """A float field with an allowed range [lo, hi] (lo exclusive when lo_open)."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "doc": doc})


def _choice(default: str, choices: tuple[str, ...], doc: str = "") -> Any:
    return field(default=default, metadata={"choices": choices, "doc": doc})


def _rate(default: int, doc: str = "") -> Any:
    return field(default=default, metadata={"rate": True, "lo": 1, "hi": TICK_HZ, "doc": doc})


@dataclass(frozen=True)
class SiteCard:
    """Origin of the local NED frame (geodetic, deg; altitude of the origin, m)."""

    name: str = "Nardo Airfield"
    lat_deg: float = _f(40.583400556, -90.0, 90.0)
    lon_deg: float = _f(-79.899774722, -180.0, 180.0)
    alt_m: float = _f(300.0, -500.0, 9000.0)


@dataclass(frozen=True)
class OwnshipCard:
    """The ownship and its route: a straight corridor from the site origin."""

    platform: str = _choice("x6", OWNSHIP_PLATFORMS)
    speed_mps: float = _f(10.0, 0.0, 10.15, lo_open=True, doc="route ground speed")
    altitude_m: float = _f(30.0, 5.0, 500.0, doc="route height above the site origin")
    course_deg: float = _f(0.0, -360.0, 360.0, doc="route course from North towards East")


@dataclass(frozen=True)
class IntruderCard:
    """The intruder: constant velocity, placed by the nominal plan's closest approach.

    The intruder is placed so that, if both aircraft flew their nominal constant velocities,
    the horizontal closest approach would happen ``time_to_cpa_s`` after the start at a
    horizontal miss distance ``miss_distance_m`` on the ``miss_side`` of the ownship's
    corridor. Above/below the horizon is an altitude offset of ``vertical_offset_m``.
    """

    platform: str = _choice("multirotor", INTRUDER_PLATFORMS)
    speed_mps: float = _f(10.0, 0.0, 30.0, lo_open=True)
    geometry: str = _choice("head-on", GEOMETRIES)
    crossing_angle_deg: float = _f(90.0, 10.0, 170.0, doc="intruder course minus ownship course")
    horizon: str = _choice("above", HORIZONS)
    vertical_offset_m: float = _f(10.0, 0.0, 200.0)
    miss_distance_m: float = _f(20.0, 0.0, 1000.0)
    miss_side: str = _choice("left", SIDES, doc="side of the corridor the intruder passes")
    time_to_cpa_s: float = _f(30.0, 1.0, 600.0, lo_open=True)


@dataclass(frozen=True)
class EnvironmentCard:
    """Weather/lighting preset and wind (from-direction, deg; speed and turbulence, m/s)."""

    weather: str = _choice("clear_noon", WEATHERS)
    wind_from_deg: float = _f(0.0, -360.0, 360.0)
    wind_speed_mps: float = _f(0.0, 0.0, 20.0)
    turbulence_mps: float = _f(0.0, 0.0, 5.0)


@dataclass(frozen=True)
class RatesCard:
    """Rates of the multi-rate loop, Hz; each must divide the 600 Hz tick."""

    physics_hz: int = _rate(120)
    control_hz: int = _rate(50)
    fusion_hz: int = _rate(24)
    perception_hz: int = _rate(8)
    perception_latency_s: float = _f(0.0, 0.0, 2.0, doc="must be a whole number of ticks")


@dataclass(frozen=True)
class PerceptionCard:
    """Perception mode and the active cameras of the six-camera rig.

    The rig is tilted up by ``camera_pitch_deg`` because the hexarotor cruises nose-down: at
    10 m/s ArduCopter holds about 29.6 deg of pitch (shared/reference), which would put the
    horizon above a level camera's 24 deg half field of view. 25 deg leaves the optical axis
    about 5 deg below the horizon in cruise and keeps the horizon in view from hover to
    top speed.
    """

    mode: str = _choice("truth", PERCEPTION_MODES)
    cameras: tuple[int, ...] = field(default=(2, 3), metadata={"lo": 0, "hi": 5})
    max_range_m: float = _f(0.0, 0.0, 20000.0, doc="truth mode's range; 0 = d_max = 163.2 l")
    camera_pitch_deg: float = _f(25.0, -90.0, 90.0, doc="rig tilt up from the body x axis")
    # rendered mode: false (default) renders and detects only the cameras that may see an
    # intruder, drawing the others' false alarms from the calibrated surrogate (see
    # encounters.perception.rendered); true renders every active camera at every frame
    render_unseen_cameras: bool = False


@dataclass(frozen=True)
class ControllerCard:
    """Nominal PD controller (visafe.control.NominalController), actuation box and setpoints.

    The box is the ownship's on ArduCopter's defaults (shared/reference/arducopter-sitl-guided):
    +-2.5 m/s^2 along the path (WPNAV_ACCEL), top speed 10.15 m/s (lean limit), course rate
    limited by a lateral acceleration of 2.83 m/s^2 (16.2 deg/s at 10 m/s, as measured).
    """

    kp_v: float = _f(0.8, 0.0, 20.0, doc="speed P gain, 1/s")
    kd_v: float = _f(0.0, 0.0, 20.0, doc="speed D gain")
    kp_chi: float = _f(1.0, 0.0, 20.0, doc="course P gain, 1/s")
    kd_chi: float = _f(0.1, 0.0, 20.0, doc="course D gain")
    lookahead_m: float = _f(100.0, 0.0, 10000.0, lo_open=True, doc="cross-track look-ahead")
    v_dot_max_mps2: float = _f(2.5, 0.0, 20.0, lo_open=True)
    a_lat_max_mps2: float = _f(2.83, 0.0, 20.0, lo_open=True)
    chi_dot_max_deg_s: float = _f(45.0, 0.0, 180.0, lo_open=True)
    v_max_mps: float = _f(10.15, 0.0, 40.0, lo_open=True)
    v_min_mps: float = _f(1.0, 0.0, 40.0)
    setpoint_basis: str = _choice("command", SETPOINT_BASES, doc="see visafe.control.setpoint")


@dataclass(frozen=True)
class CBFCard:
    """CBF parameters (the paper's tuned values) and the safe distance d_thr, m."""

    k: float = _f(0.2, 0.0, 100.0, lo_open=True)
    c: float = _f(0.01, -100.0, 100.0)
    n: float = _f(0.3, 0.0, 5.0, lo_open=True)
    lam: float = _f(0.2, 0.0, 100.0, lo_open=True, doc="lambda")
    d_thr_m: float = _f(30.0, 0.0, 1000.0, lo_open=True)
    slack_weight: float = _f(1.0e6, 0.0, 1.0e12, lo_open=True, doc="linear weight of the CBF slack")


@dataclass(frozen=True)
class ThresholdsCard:
    """Metric volumes and run length.

    The NMAC cylinder (horizontal radius, vertical half-height, m); the encounter window
    radius for HROC (m; 0 = the intruder's reliable detection range d_max = 163.2 l); the
    simulated time after the nominal CPA (s).
    """

    nmac_horizontal_m: float = _f(30.0, 0.0, 1000.0, lo_open=True)
    nmac_vertical_m: float = _f(30.0, 0.0, 1000.0, lo_open=True)
    encounter_window_m: float = _f(0.0, 0.0, 5000.0)
    run_after_cpa_s: float = _f(10.0, 0.0, 600.0, doc="simulated time after the nominal CPA")


@dataclass(frozen=True)
class Distribution:
    """One randomised card value.

    Uniform on [low, high], or normal(mean, std) clipped to [low, high] (clipping keeps every
    drawn run inside the card's stated envelope).
    """

    distribution: str = _choice("uniform", DISTRIBUTIONS)
    low: float = _f(-math.inf)
    high: float = _f(math.inf)
    mean: float = _f(0.0)
    std: float = _f(0.0, 0.0, None)


@dataclass(frozen=True)
class ExpectCard:
    """Pass criteria for ``visafe-sim check`` and rehearsal go/no-go (unset = not checked)."""

    min_separation_m: float | None = _f(None, 0.0, None)  # type: ignore[arg-type]
    p_nmac_max: float | None = _f(None, 0.0, 1.0)  # type: ignore[arg-type]
    max_violations: int | None = field(default=None, metadata={"lo": 0})
    hroc_min_mps: float | None = _f(None)  # type: ignore[arg-type]
    min_vertical_separation_m: float | None = _f(None, 0.0, None)  # type: ignore[arg-type]
    max_wind_mps: float | None = _f(None, 0.0, None)  # type: ignore[arg-type]
    min_reaction_margin_s: float | None = _f(None)  # type: ignore[arg-type]
    policy: str = _choice("visafe", ("nominal", "visafe"))


@dataclass(frozen=True)
class Card:
    """A whole encounter card. ``source`` is the file it came from (for error messages)."""

    id: str = "custom"
    title: str = ""
    description: str = ""
    seed: int = field(default=0, metadata={"lo": 0})
    runs: int = field(default=1, metadata={"lo": 1, "hi": 1_000_000})
    site: SiteCard = field(default_factory=SiteCard)
    ownship: OwnshipCard = field(default_factory=OwnshipCard)
    intruder: IntruderCard = field(default_factory=IntruderCard)
    environment: EnvironmentCard = field(default_factory=EnvironmentCard)
    rates: RatesCard = field(default_factory=RatesCard)
    perception: PerceptionCard = field(default_factory=PerceptionCard)
    controller: ControllerCard = field(default_factory=ControllerCard)
    cbf: CBFCard = field(default_factory=CBFCard)
    thresholds: ThresholdsCard = field(default_factory=ThresholdsCard)
    randomise: tuple[tuple[str, Distribution], ...] = ()
    expect: ExpectCard = field(default_factory=ExpectCard)
    source: str = field(default="<defaults>", metadata={"internal": True})

    def period_ticks(self, rate_hz: int) -> int:
        """Ticks of the 600 Hz clock per period of a rate that divides it."""
        return TICK_HZ // rate_hz


# ---------------------------------------------------------------------------------------------
# Parsing and validation


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true/false"}.get(
        tp, str(tp)
    )


def _check_number(value: Any, meta: Mapping[str, Any], source: str, key: str,
                  integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CardError(source, key, f"expected {'an integer' if integer else 'a number'}, "
                                     f"got {type(value).__name__} {value!r}")
    if integer and not isinstance(value, int):
        raise CardError(source, key, f"expected an integer, got {value!r}")
    if isinstance(value, float) and math.isnan(value):
        raise CardError(source, key, "NaN is not allowed")
    lo, hi = meta.get("lo"), meta.get("hi")
    lo_open = meta.get("lo_open", False)
    lo_bad = lo is not None and (value <= lo if lo_open else value < lo)
    if lo_bad or (hi is not None and value > hi):
        lo_txt = "-inf" if lo is None else f"{lo:g}"
        hi_txt = "inf" if hi is None else f"{hi:g}"
        bracket = "(" if lo_open else "["
        raise CardError(source, key, f"{value!r} is out of range; allowed {bracket}{lo_txt}, {hi_txt}]")
    if not integer and math.isinf(value) and key.split(".")[-1] not in ("low", "high"):
        raise CardError(source, key, "infinite values are not allowed")
    return float(value) if not integer else int(value)


def _field_type(cls: type, f: dataclasses.Field) -> Any:
    return typing.get_type_hints(cls)[f.name]


def _build(cls: type, data: Any, source: str, prefix: str) -> Any:
    """Validate a TOML table against a card dataclass and build it (defaults fill gaps)."""
    if not isinstance(data, Mapping):
        raise CardError(source, prefix or "<root>", f"expected a table, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise CardError(source, key, f"unknown key; allowed in [{prefix or 'card'}]: "
                                     f"{', '.join(fields)}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        f = fields[name]
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(_field_type(cls, f), f.metadata, value, source, key)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # pragma: no cover - a schema bug, not user input
        raise CardError(source, prefix, str(exc)) from exc


def _convert(tp: Any, meta: Mapping[str, Any], value: Any, source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _convert(args[0], meta, value, source, key)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, source, key)
    if key == "randomise":
        return _convert_randomise(value, source)
    if origin is tuple:
        if not isinstance(value, list) or not value:
            raise CardError(source, key, f"expected a non-empty array of integers, got {value!r}")
        items = tuple(_check_number(v, meta, source, f"{key}[{i}]", True) for i, v in enumerate(value))
        if len(set(items)) != len(items):
            raise CardError(source, key, "duplicate entries are not allowed")
        return items
    if tp is str:
        if not isinstance(value, str):
            raise CardError(source, key, f"expected a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise CardError(source, key, f"{value!r} is not allowed; allowed: {', '.join(choices)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise CardError(source, key, f"expected true or false, got {value!r}")
        return value
    if tp in (int, float):
        number = _check_number(value, meta, source, key, tp is int)
        if meta.get("rate") and TICK_HZ % number:
            divisors = [d for d in range(1, TICK_HZ + 1) if TICK_HZ % d == 0]
            raise CardError(source, key, f"{number} Hz does not divide the {TICK_HZ} Hz tick; "
                                         f"allowed: {', '.join(map(str, divisors))}")
        return number
    raise CardError(source, key, f"unsupported value {value!r}")  # pragma: no cover


def _float_field_paths() -> set[str]:
    paths = set()
    for section in dataclasses.fields(Card):
        tp = typing.get_type_hints(Card)[section.name]
        if dataclasses.is_dataclass(tp) and section.name != "expect":
            for f in dataclasses.fields(tp):
                if typing.get_type_hints(tp)[f.name] is float:
                    paths.add(f"{section.name}.{f.name}")
    return paths


def _convert_randomise(value: Any, source: str) -> tuple[tuple[str, Distribution], ...]:
    if not isinstance(value, Mapping):
        raise CardError(source, "randomise", "expected a table of field = { distribution, ... }")
    allowed = _float_field_paths()
    out = []
    for path in sorted(value):
        key = f"randomise.{path}"
        if path not in allowed:
            raise CardError(source, key, "not a randomisable number; allowed: "
                                         + ", ".join(sorted(allowed)))
        dist = _build(Distribution, value[path], source, key)
        if dist.low > dist.high:
            raise CardError(source, key, f"low {dist.low} is above high {dist.high}")
        if dist.distribution == "uniform" and not (math.isfinite(dist.low) and math.isfinite(dist.high)):
            raise CardError(source, key, "a uniform distribution needs finite low and high")
        out.append((path, dist))
    return tuple(out)


def _check_consistency(card: Card) -> Card:
    src = card.source
    latency_ticks = card.rates.perception_latency_s * TICK_HZ
    if abs(latency_ticks - round(latency_ticks)) > 1e-9:
        raise CardError(src, "rates.perception_latency_s",
                        f"{card.rates.perception_latency_s} s is not a whole number of 1/{TICK_HZ} s ticks")
    if card.controller.v_min_mps >= card.controller.v_max_mps:
        raise CardError(src, "controller.v_min_mps", "must be below controller.v_max_mps")
    if card.ownship.speed_mps > card.controller.v_max_mps:
        raise CardError(src, "ownship.speed_mps",
                        f"{card.ownship.speed_mps} exceeds controller.v_max_mps {card.controller.v_max_mps}")
    if card.intruder.platform == "multirotor" and card.intruder.speed_mps > 18.0:
        raise CardError(src, "intruder.speed_mps", "the multirotor flies at most 18 m/s; allowed (0, 18]")
    if card.intruder.platform == "vtol" and not 18.0 <= card.intruder.speed_mps <= 30.0:
        raise CardError(src, "intruder.speed_mps", "the VTOL cruises at 18-30 m/s; allowed [18, 30]")
    for cam in card.perception.cameras:
        if not 0 <= cam <= 5:
            raise CardError(src, "perception.cameras", f"camera {cam} does not exist; allowed 0-5")
    return card


def card_from_mapping(data: Mapping[str, Any], source: str) -> Card:
    """Build and validate a card from a parsed TOML mapping."""
    card = _build(Card, data, source, "")
    return _check_consistency(dataclasses.replace(card, source=source))


def parse_override(text: str, source: str = "--set") -> tuple[list[str], Any]:
    """Parse ``key.path=value``; the value is a TOML literal (a bare word is taken as a string)."""
    if "=" not in text:
        raise CardError(source, text, "expected key=value, e.g. intruder.speed_mps=12.5")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise CardError(source, text, "expected a dotted key such as cbf.d_thr_m")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        if raw.strip() and all(ch.isalnum() or ch in "-_" for ch in raw.strip()):
            value = raw.strip()
        else:
            raise CardError(source, key, f"{raw!r} is not a TOML value") from None
    return key.split("."), value


def merge_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``--set`` overrides onto a parsed card mapping (deep copy; the input is untouched)."""
    import copy

    merged = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = merged
        for part in path[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise CardError("--set", ".".join(path), f"{part} is not a table")
            node = nxt
        node[path[-1]] = value
    return merged


def builtin_cards_dir() -> Path:
    """Directory of the built-in cards shipped inside the package."""
    return Path(str(resources.files("encounters") / "cards"))


def builtin_card_ids() -> list[str]:
    """Ids of the built-in cards, sorted."""
    return sorted(p.stem for p in builtin_cards_dir().glob("*.toml"))


def resolve_card_path(card_or_id: str) -> Path:
    """A path to a TOML file, or a built-in id (case-insensitive, e.g. ``e1`` -> E1)."""
    path = Path(card_or_id)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise CardError(str(path), "", "no such card file")
        return path
    by_lower = {i.lower(): i for i in builtin_card_ids()}
    for candidate in (card_or_id.lower(), f"{card_or_id.lower()}-above"):
        if candidate in by_lower:  # "E1" is E1 above the horizon
            return builtin_cards_dir() / f"{by_lower[candidate]}.toml"
    raise CardError(card_or_id, "", "unknown card id or file; built-in cards: "
                                    + ", ".join(builtin_card_ids()))


def load_card(card_or_id: str | Path, overrides: list[str] | None = None) -> Card:
    """Load a card file or built-in id, apply ``--set`` overrides, validate."""
    path = resolve_card_path(str(card_or_id))
    source = str(path) if not path.is_relative_to(builtin_cards_dir()) else f"<builtin {path.stem}>"
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise CardError(source, "", f"not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CardError(source, "", f"cannot read: {exc}") from None
    data = merge_overrides(data, overrides or [])
    try:
        return card_from_mapping(data, source)
    except CardError as exc:
        overridden = {".".join(parse_override(text)[0]): text for text in overrides or []}
        if exc.key in overridden:  # the override is at fault, not the file
            raise CardError(f"--set {overridden[exc.key]} (on {source})", exc.key, exc.problem) from None
        raise


def with_value(card: Card, path: str, value: float) -> Card:
    """A copy of the card with one dotted ``section.field`` number replaced."""
    section, name = path.split(".")
    updated = dataclasses.replace(getattr(card, section), **{name: value})
    return dataclasses.replace(card, **{section: updated})
