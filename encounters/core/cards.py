"""Encounter cards: TOML files parsed with tomllib into frozen dataclasses.

Configuration merges three layers: the defaults of the dataclasses below, then the card's
TOML, then ``--set key=value`` overrides (values parsed as TOML literals). Every key is
checked: unknown keys, wrong types, NaN and infinities, out-of-range values and rates that do
not divide the 600 Hz tick raise :class:`~encounters.core.errors.CardError` naming the file, the key
and what is allowed.

What a card must be (each refused with one line otherwise):

- a regular file of at most 1 MiB of UTF-8 TOML (a leading byte-order mark is accepted) that
  names its ``id``; every other key has a default;
- ``id``: a name, not a path: :data:`CARD_ID_RULE` (it names output folders and log files);
- ``seed``: 0 .. 2**63 - 1 (:data:`SEED_MAX`, what the results store holds);
- rates: divisors of 600 Hz; ``physics_hz`` at least 60 Hz (the airframes' slowest step) and
  no other rate above it (nothing is sampled faster than the physics produces states);
- ``perception.max_range_m`` and ``thresholds.encounter_window_m``: leave them out for the
  intruder's reliable detection range d_max = 163.2 l; a given value must be above 0;
- a "below the horizon" intruder must start at least :data:`MIN_ALTITUDE_M` above the site;
- ``[randomise]``: every distribution needs finite ``low`` and ``high`` that lie inside the
  allowed range of the key it draws (a normal is clipped to them; its ``mean`` must lie
  between them; a uniform takes no ``mean`` or ``std``), and the cross-key rules above must
  hold over the whole ``[low, high]`` box, so that every drawn card is a valid card. Each drawn
  card is checked again (:func:`check_drawn`);
- ``--set key=value``: one line, one value (no tables), each key at most once.

Several intruders: ``intruder`` is one table ``[intruder]`` or an array of tables
``[[intruder]]`` (1 .. :data:`MAX_INTRUDERS`), each a whole intruder with its own platform,
geometry, miss distance and time to CPA. Keys address the k-th intruder (from 0) as
``intruder[k].KEY`` in ``[randomise]`` (``"intruder[1].miss_distance_m" = {...}``) and in
``--set intruder[1].speed_mps=12``; a plain ``intruder.KEY`` is the first intruder (so every
single-intruder card and override reads as before). An index past the card's intruders is
refused naming the allowed ones; every intruder's platform rules (speed range, below-horizon
height) are checked like the first one's.

Units are SI; angles in cards are degrees (``*_deg``) and become radians inside the loop.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from aircraft.manoeuvres import LIMITS as MANOEUVRE_LIMITS
from encounters.core.errors import CardError
from encounters.core.well_clear import StandardsCard

TICK_HZ = 600
SEED_MAX = 2**63 - 1
"""Largest card seed and run index: the results store keeps them as signed 64-bit integers."""
MIN_PHYSICS_HZ = 60
"""Slowest physics rate the airframes fly (their 60 Hz guidance step), Hz."""
MIN_ALTITUDE_M = 5.0
"""Lowest starting height above the site origin of either aircraft, m."""
MAX_INTRUDERS = 8
"""Most intruders one card may fly (the safety filter keeps rows for ``max_intruders`` of them)."""
C172_MIN_ALTITUDE_M = 30.0
"""Lowest height above the site the c172's autopilot holds (aircraft.c172.C172.ALTITUDE_MIN_M)."""
CARD_FILE_MAX_BYTES = 1 << 20
CARD_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
CARD_ID_RULE = ("1-64 characters: ASCII letters, digits, '.', '_' or '-', starting with a "
                "letter or digit")

GEOMETRIES = ("head-on", "overtake", "crossing")
HORIZONS = ("above", "below")
PERCEPTION_MODES = ("truth", "surrogate", "rendered")
SETPOINT_BASES = ("odometry", "command", "lead")
CBF_VARIANTS = ("paper", "backup")  # visafe.control.CBF_VARIANTS
MIN_HORIZON_S = 30.0  # visafe.control.cbf.MIN_HORIZON_S
INTRUDER_PLATFORMS = ("multirotor", "vtol", "c172")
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


_INDEXED = re.compile(r"([a-z_]+)\[(0|[1-9][0-9]{0,2})\]")

_D_MAX_HINT = "leave the key out for the intruder's reliable detection range d_max = 163.2 l"


def _f(default: float, lo: float | None = None, hi: float | None = None, *,
       lo_open: bool = False, doc: str = "", hint: str = "") -> Any:
    """A float field with an allowed range [lo, hi] (lo exclusive when lo_open).

    ``hint`` is added to the message when a value is out of range.
    """
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "doc": doc,
                                            "hint": hint})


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


MANOEUVRE_KINDS = ("turn", "climb", "speed", "waypoints", "blunder")
TURN_DIRECTIONS = ("shortest", "left", "right")
MANOEUVRE_TRIGGERS = ("at_s", "at_range_m", "at_tcpa_s")


@dataclass(frozen=True)
class ManoeuvreCard:
    """One segment of an intruder's manoeuvre schedule (``[[intruder.manoeuvre]]``).

    Exactly one trigger: ``at_s`` (simulation time, s), ``at_range_m`` (horizontal range to
    the ownship at or below, m) or ``at_tcpa_s`` (closing, time to the closest approach of the
    current velocities at or below, s). What it does (``kind``), with the keys it needs:

    - ``turn``: to ``heading_deg`` (course, from North towards East) at ``rate_deg_s``, the
      shorter way or ``direction`` = "left" / "right";
    - ``climb``: to ``altitude_m`` (height above the site) at ``climb_rate_mps`` (descends too);
    - ``speed``: to ``speed_mps`` (ground speed) at ``accel_mps2``;
    - ``waypoints``: to each ``waypoints_ne_m`` = [[north, east], ...] (site frame, m) in turn,
      at ``rate_deg_s``;
    - ``blunder``: onto the collision course with the ownship at ``rate_deg_s``, then hold it
      (with ``at_tcpa_s = 10``: "turns into the ownship 10 s before the closest approach").

    Rates left out: 3 deg/s (a standard-rate turn), 1 m/s climb, 0.5 m/s^2. Every value must lie
    inside the platform's limits (:data:`aircraft.manoeuvres.LIMITS`); the card is refused
    naming the key and the allowed range otherwise. Schedules are not randomised.
    """

    kind: str = _choice("turn", MANOEUVRE_KINDS)
    at_s: float | None = _f(None, 0.0, 3600.0)  # type: ignore[arg-type]
    at_range_m: float | None = _f(None, 0.0, 100000.0, lo_open=True)  # type: ignore[arg-type]
    at_tcpa_s: float | None = _f(None, 0.0, 3600.0, lo_open=True)  # type: ignore[arg-type]
    heading_deg: float | None = _f(None, -360.0, 360.0)  # type: ignore[arg-type]
    direction: str = _choice("shortest", TURN_DIRECTIONS)
    rate_deg_s: float = _f(3.0, 0.0, 90.0, lo_open=True)
    altitude_m: float | None = _f(None, 0.0, 10000.0)  # type: ignore[arg-type]
    climb_rate_mps: float = _f(1.0, 0.0, 20.0, lo_open=True)
    speed_mps: float | None = _f(None, 0.0, 60.0, lo_open=True)  # type: ignore[arg-type]
    accel_mps2: float = _f(0.5, 0.0, 10.0, lo_open=True)
    # (k, 2) waypoints North, East in the site's frame, m
    waypoints_ne_m: tuple[tuple[float, float], ...] = field(default=(), metadata={"waypoints": True})


@dataclass(frozen=True)
class IntruderCard:
    """The intruder: placed by the nominal plan's closest approach, then its schedule.

    The intruder is placed so that, if both aircraft flew their nominal constant velocities,
    the horizontal closest approach would happen ``time_to_cpa_s`` after the start at a
    horizontal miss distance ``miss_distance_m`` on the ``miss_side`` of the ownship's
    corridor. Above/below the horizon is an altitude offset of ``vertical_offset_m``. Without a
    ``manoeuvre`` schedule it flies that straight line; with one (an array of
    :class:`ManoeuvreCard`) it flies each segment when it fires.
    """

    platform: str = _choice("multirotor", INTRUDER_PLATFORMS)
    # each platform flies a part of this: multirotor (0, 18], vtol [18, 30], c172 [45, 60]
    speed_mps: float = _f(10.0, 0.0, 60.0, lo_open=True)
    geometry: str = _choice("head-on", GEOMETRIES)
    crossing_angle_deg: float = _f(90.0, 10.0, 170.0, doc="intruder course minus ownship course")
    horizon: str = _choice("above", HORIZONS)
    vertical_offset_m: float = _f(10.0, 0.0, 200.0)
    miss_distance_m: float = _f(20.0, 0.0, 1000.0)
    miss_side: str = _choice("left", SIDES, doc="side of the corridor the intruder passes")
    time_to_cpa_s: float = _f(30.0, 1.0, 600.0, lo_open=True)
    # the manoeuvre schedule, in card order (empty: a straight line)
    manoeuvre: tuple[ManoeuvreCard, ...] = field(default=(), metadata={"schedule": True})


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
    # the default 0 stands for d_max = 163.2 l; a value written in a card must be a range
    max_range_m: float = _f(0.0, 0.0, 20000.0, lo_open=True, hint=_D_MAX_HINT,
                            doc="truth mode's range, m")
    camera_pitch_deg: float = _f(25.0, -90.0, 90.0, doc="rig tilt up from the body x axis")
    # surrogate / rendered: 0 (default) = the fusion deletes a track by its usual rules; > 0
    # keeps a confirmed track that has left every camera's view on a constant-velocity
    # prediction for up to this long after its last measurement (visafe/fusion/coasting.py)
    coast_out_of_view_s: float = _f(0.0, 0.0, 60.0, doc="out-of-view coast of a confirmed track, s")
    # rendered mode: false (default) renders and detects only the cameras that may see an
    # intruder, drawing the others' false alarms from the calibrated surrogate (see
    # encounters.core.perception.rendered); true renders every active camera at every frame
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
    # "paper": the paper's barrier (default); "backup": the input-aware backup-manoeuvre barrier
    # (uses d_thr_m and lam only; see visafe/control/BARRIERS.md)
    variant: str = _choice("paper", CBF_VARIANTS, doc="the safety filter's barrier")
    # "backup" only (0 = none): a margin on top of d_thr_m (the predicted closest approach is
    # kept at d_thr_m + margin_m) and a horizon of the closest-approach search, s (>= 30)
    margin_m: float = _f(0.0, 0.0, 1000.0, doc="backup barrier's margin on d_thr, m")
    horizon_s: float = _f(0.0, 0.0, 3600.0, doc="backup barrier's horizon, s (0 = none)")


@dataclass(frozen=True)
class ThresholdsCard:
    """Metric volumes and run length.

    The NMAC cylinder (horizontal radius, vertical half-height, m); the encounter window
    radius for HROC (m; 0 = the intruder's reliable detection range d_max = 163.2 l); the
    simulated time after the nominal CPA (s).
    """

    nmac_horizontal_m: float = _f(30.0, 0.0, 1000.0, lo_open=True)
    nmac_vertical_m: float = _f(30.0, 0.0, 1000.0, lo_open=True)
    # the default 0 stands for d_max = 163.2 l; a value written in a card must be a radius
    encounter_window_m: float = _f(0.0, 0.0, 5000.0, lo_open=True, hint=_D_MAX_HINT,
                                   doc="HROC window radius, m")
    run_after_cpa_s: float = _f(10.0, 0.0, 600.0, doc="simulated time after the nominal CPA")


@dataclass(frozen=True)
class Distribution:
    """One randomised card value.

    Uniform on [low, high], or normal(mean, std) clipped to [low, high] (clipping keeps every
    drawn run inside the card's stated envelope). A card must give finite ``low`` and ``high``
    inside the allowed range of the key drawn (the defaults here only mark them as unset); a
    normal also needs ``mean`` (inside [low, high]) and ``std``, a uniform takes neither.
    Units are those of the key drawn.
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
    # the standards' terms (encounters.flighttest.standards_criteria): P(LoWC), 1; late or
    # missed alerts, count; least time from the alert to the CPA, s
    p_lowc_max: float | None = _f(None, 0.0, 1.0)  # type: ignore[arg-type]
    max_late_alerts: int | None = field(default=None, metadata={"lo": 0})
    min_alert_margin_s: float | None = _f(None)  # type: ignore[arg-type]
    policy: str = _choice("visafe", ("nominal", "visafe"))
    # the intruder (index from 0) the separation criteria judge; unset: the worst intruder of
    # each run (the result's top-level values)
    intruder: int | None = field(default=None, metadata={"lo": 0, "hi": MAX_INTRUDERS - 1})


@dataclass(frozen=True)
class StackCard:
    """The onboard stack under test: one part per role, or a companion process.

    Each part is named as :mod:`visafe.stack.registry` allows: a built-in name, an installed
    entry point's name, ``module:attr``, or (detector) a path to an ``.onnx`` model; the
    defaults are the shipped ViSafe stack. The detector runs in ``rendered`` perception only
    (the other modes have no camera frames); the tracker replaces the multi-view fusion in
    ``surrogate`` and ``rendered`` perception (``truth`` hands exact estimates straight to the
    avoidance); the avoidance certifies the route follower's nominal input when the policy is
    ``visafe``. ``companion``: a command line that starts the stack as a separate program over
    ZeroMQ (encounters/core/companion.py; the messages: visafe/stack/COMPANION.md); it then
    replaces the tracker and the avoidance (and in rendered perception the detector), so the
    three parts must stay at their defaults.
    """

    detector: str = "airtrack"
    tracker: str = "multiview"
    avoidance: str = "cbf-qp"
    companion: str = ""
    # the longest wait for one companion answer before the run ends as a STACK_FAULT, s
    companion_timeout_s: float = _f(10.0, 0.0, 600.0, lo_open=True)


@dataclass(frozen=True)
class Card:
    """A whole encounter card. ``source`` is the file it came from (for error messages)."""

    id: str = field(default="custom", metadata={"pattern": CARD_ID_PATTERN, "rule": CARD_ID_RULE})
    title: str = ""
    description: str = ""
    seed: int = field(default=0, metadata={"lo": 0, "hi": SEED_MAX})
    runs: int = field(default=1, metadata={"lo": 1, "hi": 1_000_000})
    site: SiteCard = field(default_factory=SiteCard)
    ownship: OwnshipCard = field(default_factory=OwnshipCard)
    intruder: IntruderCard = field(default_factory=IntruderCard)
    # the second and further intruders of an ``[[intruder]]`` array (empty for one intruder)
    more_intruders: tuple[IntruderCard, ...] = field(default=(), metadata={"internal": True})
    environment: EnvironmentCard = field(default_factory=EnvironmentCard)
    rates: RatesCard = field(default_factory=RatesCard)
    perception: PerceptionCard = field(default_factory=PerceptionCard)
    controller: ControllerCard = field(default_factory=ControllerCard)
    cbf: CBFCard = field(default_factory=CBFCard)
    stack: StackCard = field(default_factory=StackCard)
    thresholds: ThresholdsCard = field(default_factory=ThresholdsCard)
    standards: StandardsCard = field(default_factory=StandardsCard)
    randomise: tuple[tuple[str, Distribution], ...] = ()
    expect: ExpectCard = field(default_factory=ExpectCard)
    source: str = field(default="<defaults>", metadata={"internal": True})

    def period_ticks(self, rate_hz: int) -> int:
        """Ticks of the 600 Hz clock per period of a rate that divides it."""
        return TICK_HZ // rate_hz

    @property
    def intruders(self) -> tuple[IntruderCard, ...]:
        """Every intruder, the first (``intruder``) first."""
        return (self.intruder, *self.more_intruders)


# ---------------------------------------------------------------------------------------------
# Parsing and validation


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true/false"}.get(
        tp, str(tp)
    )


def _range_text(meta: Mapping[str, Any]) -> str:
    """The allowed range of a number field as text, e.g. ``(0, 30]``."""
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return "any finite number"
    def text(bound: float | int) -> str:
        return str(bound) if isinstance(bound, int) else f"{bound:g}"

    lo_txt = "-inf" if lo is None else text(lo)
    hi_txt = "inf" if hi is None else text(hi)
    return f"{'(' if meta.get('lo_open', False) else '['}{lo_txt}, {hi_txt}{')' if hi is None else ']'}"


def _check_number(value: Any, meta: Mapping[str, Any], source: str, key: str,
                  integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CardError(source, key, f"expected {'an integer' if integer else 'a number'}, "
                                     f"got {type(value).__name__} {value!r}")
    if integer and not isinstance(value, int):
        raise CardError(source, key, f"expected an integer, got {value!r}")
    allowed = _range_text(meta)
    if isinstance(value, float) and math.isnan(value):
        raise CardError(source, key, f"NaN is not allowed; allowed {allowed}")
    if isinstance(value, float) and math.isinf(value):
        raise CardError(source, key, f"infinite values are not allowed; allowed {allowed}")
    lo, hi = meta.get("lo"), meta.get("hi")
    lo_open = meta.get("lo_open", False)
    lo_bad = lo is not None and (value <= lo if lo_open else value < lo)
    if lo_bad or (hi is not None and value > hi):
        shown = repr(value) if len(repr(value)) <= 40 else f"{repr(value)[:20]}... ({len(str(value))} digits)"
        hint = f"; {meta['hint']}" if meta.get("hint") else ""
        raise CardError(source, key, f"{shown} is out of range; allowed {allowed}{hint}")
    if integer:
        return int(value)
    try:
        return float(value)
    except OverflowError:
        raise CardError(source, key, f"{len(str(value))}-digit integer is too large; "
                                     f"allowed {allowed}") from None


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
    if meta.get("schedule"):
        if isinstance(value, Mapping):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
            raise CardError(source, key, "expected an array of tables [[intruder.manoeuvre]]")
        return tuple(_build(ManoeuvreCard, v, source, f"{key}[{i}]") for i, v in enumerate(value))
    if meta.get("waypoints"):
        if not isinstance(value, list) or not value:
            raise CardError(source, key, "expected a non-empty array of [north, east] pairs, m")
        points = []
        for i, point in enumerate(value):
            if not isinstance(point, list) or len(point) != 2:
                raise CardError(source, f"{key}[{i}]", f"expected [north, east], m; got {point!r}")
            points.append(tuple(_check_number(x, {"lo": -1e6, "hi": 1e6}, source,
                                              f"{key}[{i}]", False) for x in point))
        return tuple(points)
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
        pattern = meta.get("pattern")
        if pattern is not None and not pattern.fullmatch(value):
            raise CardError(source, key, f"{value!r} is not allowed; allowed: {meta['rule']}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise CardError(source, key, f"expected true or false, got {value!r}")
        return value
    if tp in (int, float):
        number = _check_number(value, meta, source, key, tp is int)
        if meta.get("rate") and TICK_HZ % number:
            raise CardError(source, key, f"{number} Hz does not divide the {TICK_HZ} Hz tick; "
                                         f"allowed: {', '.join(map(str, _divisors()))}")
        return number
    raise CardError(source, key, f"unsupported value {value!r}")  # pragma: no cover


def _divisors(at_least: int = 1, at_most: int = TICK_HZ) -> list[int]:
    return [d for d in range(at_least, at_most + 1) if TICK_HZ % d == 0]


NOT_RANDOMISABLE = {
    "rates.perception_latency_s": "it must be a whole number of ticks, which a draw is not",
}


@functools.cache
def _float_fields() -> dict[str, Mapping[str, Any]]:
    """Every ``section.key`` number of a card that ``[randomise]`` may draw, with its metadata."""
    paths = {}
    for section in dataclasses.fields(Card):
        tp = typing.get_type_hints(Card)[section.name]
        if dataclasses.is_dataclass(tp) and section.name != "expect":
            for f in dataclasses.fields(tp):
                if typing.get_type_hints(tp)[f.name] is float:
                    paths[f"{section.name}.{f.name}"] = f.metadata
    return paths


def _convert_randomise(value: Any, source: str) -> tuple[tuple[str, Distribution], ...]:
    if not isinstance(value, Mapping):
        raise CardError(source, "randomise", "expected a table of field = { distribution, ... }")
    allowed = {p: m for p, m in _float_fields().items() if p not in NOT_RANDOMISABLE}
    out = []
    given: dict[str, str] = {}
    for written in sorted(value):
        key = f"randomise.{written}"
        try:
            section, index, name = split_path(written)
        except ValueError:
            section, index, name = written, None, ""
        path = f"{section}.{name}" if not index else f"{intruder_key(index)}.{name}"
        plain = f"{section}.{name}"
        if plain in NOT_RANDOMISABLE:
            raise CardError(source, key, f"cannot be randomised: {NOT_RANDOMISABLE[plain]}")
        if plain not in allowed or (index is not None and section != "intruder"):
            raise CardError(source, key, "not a randomisable number; allowed: "
                                         + ", ".join(sorted(allowed))
                                         + " (intruder[k].KEY for the k-th intruder, from 0)")
        if path in given:
            raise CardError(source, key, f"the same key as randomise.{given[path]}; draw it once")
        given[path] = written
        raw = value[written]
        dist = _build(Distribution, raw, source, key)
        meta = allowed[plain]
        span = _range_text(meta)
        for end in ("low", "high"):
            if end not in raw:
                raise CardError(source, f"{key}.{end}",
                                f"missing; a {dist.distribution} distribution needs finite low and "
                                f"high inside {path}'s allowed range {span}")
            try:
                _check_number(getattr(dist, end), meta, source, path, False)
            except CardError:
                raise CardError(source, f"{key}.{end}",
                                f"{getattr(dist, end)!r} would draw {path} outside its allowed "
                                f"range; [low, high] must lie inside {span}") from None
        if dist.low > dist.high:
            raise CardError(source, key, f"low {dist.low} is above high {dist.high}")
        if dist.distribution == "uniform":
            extra = sorted(set(raw) & {"mean", "std"})
            if extra:
                raise CardError(source, f"{key}.{extra[0]}",
                                "a uniform distribution takes only low and high")
        else:
            for name in ("mean", "std"):
                if name not in raw:
                    raise CardError(source, f"{key}.{name}", "missing; a normal distribution "
                                    "needs mean and std (and is clipped to [low, high])")
            if not dist.low <= dist.mean <= dist.high:
                raise CardError(source, f"{key}.mean", f"{dist.mean!r} is outside [low, high] = "
                                f"[{dist.low:g}, {dist.high:g}]")
        out.append((path, dist))
    return tuple(sorted(out, key=lambda item: item[0]))


def _span(card: Card, path: str) -> tuple[float, float, str]:
    """(least, greatest, key) of a number over every run of the card: its [low, high] if drawn."""
    for drawn, dist in card.randomise:
        if drawn == path:
            return dist.low, dist.high, f"randomise.{path}"
    value = value_at(card, path)
    return value, value, path


def _said(span: tuple[float, float, str]) -> str:
    lo, hi, key = span
    return f"{key} {lo:g}" if lo == hi and not key.startswith("randomise.") else \
        f"{key} [{lo:g}, {hi:g}]"


def _value_said(span: tuple[float, float, str]) -> str:
    """The value, or [low, high] of a drawn one."""
    return f"{span[0]:g}" if span[0] == span[1] else f"[{span[0]:g}, {span[1]:g}]"


def _check_consistency(card: Card) -> Card:
    """The rules between keys, over the whole ``[low, high]`` box of the randomised ones."""
    src = card.source
    n_intruders = len(card.intruders)
    for path, _ in card.randomise:
        index = split_path(path)[1]
        if index is not None and index >= n_intruders:
            raise CardError(src, f"randomise.{path}",
                            f"the card has {n_intruders} intruder{'s' if n_intruders > 1 else ''}; "
                            f"allowed intruder[0] .. intruder[{n_intruders - 1}]")
    for key in ("margin_m", "horizon_s"):
        span = _span(card, f"cbf.{key}")
        if card.cbf.variant != "backup" and (span[0] != 0.0 or span[1] != 0.0):
            raise CardError(src, span[2], f"{_value_said(span)} is used by the backup barrier only; "
                            f"allowed: 0 with cbf.variant = {card.cbf.variant!r}, or set "
                            "cbf.variant = \"backup\"")
    horizon = _span(card, "cbf.horizon_s")
    if horizon[0] < MIN_HORIZON_S and horizon[1] > 0.0:
        raise CardError(src, horizon[2], f"{_value_said(horizon)} s is shorter than the backups' longest "
                        f"turn; allowed: 0 (no horizon) or {MIN_HORIZON_S:g} .. 3600 s")
    latency_ticks = card.rates.perception_latency_s * TICK_HZ
    if abs(latency_ticks - round(latency_ticks)) > 1e-9:
        raise CardError(src, "rates.perception_latency_s",
                        f"{card.rates.perception_latency_s} s is not a whole number of 1/{TICK_HZ} s ticks")
    physics = card.rates.physics_hz
    if physics < MIN_PHYSICS_HZ:
        raise CardError(src, "rates.physics_hz",
                        f"{physics} Hz is below the airframes' slowest step of {MIN_PHYSICS_HZ} Hz; "
                        f"allowed: {', '.join(map(str, _divisors(MIN_PHYSICS_HZ)))}")
    for name in ("control_hz", "fusion_hz", "perception_hz"):
        rate = getattr(card.rates, name)
        if rate > physics:
            raise CardError(src, f"rates.{name}",
                            f"{rate} Hz is above rates.physics_hz {physics} Hz (nothing runs faster "
                            f"than the physics); allowed: {', '.join(map(str, _divisors(1, physics)))}")
    v_min = _span(card, "controller.v_min_mps")
    v_max = _span(card, "controller.v_max_mps")
    if v_min[1] >= v_max[0]:
        key = v_min[2] if v_min[2].startswith("randomise.") or not v_max[2].startswith("randomise.") \
            else v_max[2]
        raise CardError(src, key, f"controller.v_min_mps must be below controller.v_max_mps: "
                                  f"{_said(v_min)}, {_said(v_max)}")
    speed = _span(card, "ownship.speed_mps")
    if speed[1] > v_max[0]:
        key = speed[2] if speed[2].startswith("randomise.") or not v_max[2].startswith("randomise.") \
            else v_max[2]
        raise CardError(src, key, f"ownship.speed_mps exceeds controller.v_max_mps: "
                                  f"{_said(speed)}, {_said(v_max)}")
    for index, intruder in enumerate(card.intruders):
        _check_intruder(card, index, intruder)
    if card.expect.intruder is not None and card.expect.intruder >= n_intruders:
        raise CardError(src, "expect.intruder",
                        f"{card.expect.intruder} names no intruder; the card has {n_intruders}: "
                        f"allowed 0 .. {n_intruders - 1}")
    for cam in card.perception.cameras:
        if not 0 <= cam <= 5:
            raise CardError(src, "perception.cameras", f"camera {cam} does not exist; allowed 0-5")
    _check_stack(card)
    return card


def _check_stack(card: Card) -> None:
    """Every ``[stack]`` part resolves (imports) and applies to the card's perception mode."""
    from visafe.stack import DEFAULT, StackError, resolve

    src, stack, mode = card.source, card.stack, card.perception.mode
    for role in ("detector", "tracker", "avoidance"):
        spec = getattr(stack, role)
        try:
            resolve(role, spec)
        except StackError as exc:
            raise CardError(src, f"stack.{role}", str(exc)) from None
    if stack.detector.lower().endswith(".onnx") and not Path(stack.detector).is_file():
        raise CardError(src, "stack.detector", f"ONNX model {stack.detector!r} not found; allowed: "
                                               "a path to an existing .onnx file")
    if stack.detector != DEFAULT["detector"] and mode != "rendered":
        raise CardError(src, "stack.detector",
                        f"{stack.detector!r} with perception.mode {mode!r}: only rendered perception "
                        f"has camera frames; allowed: {DEFAULT['detector']!r} or perception.mode "
                        "rendered")
    if stack.tracker != DEFAULT["tracker"] and mode == "truth":
        raise CardError(src, "stack.tracker",
                        f"{stack.tracker!r} with perception.mode 'truth': truth perception has no "
                        f"tracker; allowed: {DEFAULT['tracker']!r} or perception.mode surrogate or "
                        "rendered")
    if stack.companion.strip():
        changed = [r for r in ("detector", "tracker", "avoidance")
                   if getattr(stack, r) != DEFAULT[r]]
        if changed:
            raise CardError(src, f"stack.{changed[0]}",
                            "the companion process replaces the stack's parts; "
                            f"allowed with stack.companion: {DEFAULT[changed[0]]!r}")


def _check_intruder(card: Card, index: int, intruder: IntruderCard) -> None:
    """The rules between the keys of intruder ``index`` and the rest of the card."""
    src = card.source
    prefix = intruder_key(index)
    lo, hi, key = _span(card, f"{prefix}.speed_mps")
    drawn = f"draws [{lo:g}, {hi:g}]; " if key.startswith("randomise.") else ""
    if intruder.platform == "multirotor" and hi > 18.0:
        raise CardError(src, key, f"{drawn}the multirotor flies at most 18 m/s; allowed (0, 18]")
    if intruder.platform == "vtol" and not (18.0 <= lo and hi <= 30.0):
        raise CardError(src, key, f"{drawn}the VTOL cruises at 18-30 m/s; allowed [18, 30]")
    if intruder.platform == "c172" and not (45.0 <= lo and hi <= 60.0):
        raise CardError(src, key, f"{drawn}the c172 (crewed light aircraft) is flown at 45-60 m/s; "
                                  "allowed [45, 60]")
    if intruder.platform == "c172":
        altitude = _span(card, "ownship.altitude_m")
        offset = _span(card, f"{prefix}.vertical_offset_m")
        sign = 1.0 if intruder.horizon == "above" else -1.0
        lowest = min(altitude[0] + sign * offset[0], altitude[0] + sign * offset[1])
        if lowest < C172_MIN_ALTITUDE_M:
            raise CardError(src, offset[2] if offset[2].startswith("randomise.") else altitude[2],
                            f"the c172 would fly {lowest:g} m above the site ({_said(altitude)}, "
                            f"{intruder.horizon} by {_said(offset)}); allowed: at least "
                            f"{C172_MIN_ALTITUDE_M:g} m (its autopilot's lowest altitude)")
    if intruder.horizon == "below":
        altitude = _span(card, "ownship.altitude_m")
        offset = _span(card, f"{prefix}.vertical_offset_m")
        if altitude[0] - offset[1] < MIN_ALTITUDE_M:
            key = altitude[2] if altitude[2].startswith("randomise.") and \
                not offset[2].startswith("randomise.") else offset[2]
            raise CardError(src, key, f"an intruder below the horizon would start "
                                      f"{altitude[0] - offset[1]:g} m above the site "
                                      f"({_said(altitude)} minus {_said(offset)}); allowed: at "
                                      f"least {MIN_ALTITUDE_M:g} m")
    _check_schedule(card, index, intruder)


def _check_schedule(card: Card, index: int, intruder: IntruderCard) -> None:
    """Check each manoeuvre of intruder ``index``.

    One trigger, the keys its kind needs, and values inside the platform's limits
    (:data:`aircraft.manoeuvres.LIMITS`).
    """
    src = card.source
    limits = MANOEUVRE_LIMITS[intruder.platform]
    platform = intruder.platform
    speed_hi = _span(card, f"{intruder_key(index)}.speed_mps")[1]
    for seg in intruder.manoeuvre:
        if seg.kind == "speed" and seg.speed_mps is not None:
            speed_hi = max(speed_hi, seg.speed_mps)
    start_alt = card.ownship.altitude_m + (intruder.vertical_offset_m if intruder.horizon == "above"
                                           else -intruder.vertical_offset_m)
    for k, seg in enumerate(intruder.manoeuvre):
        key = f"{intruder_key(index)}.manoeuvre[{k}]"
        triggers = [t for t in MANOEUVRE_TRIGGERS if getattr(seg, t) is not None]
        if len(triggers) != 1:
            raise CardError(src, key, f"needs exactly one trigger, got {len(triggers)}"
                                      f"{': ' + ', '.join(triggers) if triggers else ''}; "
                                      f"allowed: {', '.join(MANOEUVRE_TRIGGERS)}")
        needs = {"turn": "heading_deg", "climb": "altitude_m", "speed": "speed_mps",
                 "waypoints": "waypoints_ne_m"}.get(seg.kind)
        if needs is not None and getattr(seg, needs) in (None, ()):
            raise CardError(src, f"{key}.{needs}", f"missing; a {seg.kind} manoeuvre needs it")
        if seg.kind in ("turn", "waypoints", "blunder"):
            top = math.degrees(limits.turn_rate_at(speed_hi))
            if seg.rate_deg_s > top + 1e-9:
                raise CardError(src, f"{key}.rate_deg_s",
                                f"{seg.rate_deg_s:g} deg/s is more than the {platform} turns at "
                                f"{speed_hi:g} m/s; allowed (0, {top:.3g}] ({limits.basis})")
        if seg.kind == "climb":
            up = seg.altitude_m >= start_alt
            top = limits.climb_rate_max_mps if up else limits.descent_rate_max_mps
            if seg.climb_rate_mps > top:
                raise CardError(src, f"{key}.climb_rate_mps",
                                f"{seg.climb_rate_mps:g} m/s is more than the {platform} "
                                f"{'climbs' if up else 'descends'}; allowed (0, {top:g}] "
                                f"({limits.basis})")
            if seg.altitude_m < limits.altitude_min_m:
                raise CardError(src, f"{key}.altitude_m",
                                f"{seg.altitude_m:g} m is below the {platform}'s lowest altitude; "
                                f"allowed at least {limits.altitude_min_m:g} m above the site")
        if seg.kind == "speed":
            if not limits.speed_min_mps <= seg.speed_mps <= limits.speed_max_mps:
                raise CardError(src, f"{key}.speed_mps",
                                f"{seg.speed_mps:g} m/s is outside the {platform}'s speeds; allowed "
                                f"[{limits.speed_min_mps:g}, {limits.speed_max_mps:g}]")
            if seg.accel_mps2 > limits.accel_max_mps2:
                raise CardError(src, f"{key}.accel_mps2",
                                f"{seg.accel_mps2:g} m/s^2 is more than the {platform} "
                                f"accelerates; allowed (0, {limits.accel_max_mps2:g}] "
                                f"({limits.basis})")


def card_from_mapping(data: Mapping[str, Any], source: str) -> Card:
    """Build and validate a card from a parsed TOML mapping (a card file must name its ``id``).

    ``intruder`` is one table (``[intruder]``) or an array of 1 .. :data:`MAX_INTRUDERS`
    tables (``[[intruder]]``); an array of one is the same card as the single table.
    """
    intruders: tuple[IntruderCard, ...] = ()
    if isinstance(data, Mapping) and isinstance(data.get("intruder"), list):
        tables = data["intruder"]
        if not 1 <= len(tables) <= MAX_INTRUDERS:
            raise CardError(source, "intruder", f"{len(tables)} intruder tables; allowed 1 .. "
                                                f"{MAX_INTRUDERS}")
        intruders = tuple(_build(IntruderCard, t, source, f"intruder[{k}]")
                          for k, t in enumerate(tables))
        data = {k: v for k, v in data.items() if k != "intruder"}
    card = _build(Card, data, source, "")
    if intruders:
        card = dataclasses.replace(card, intruder=intruders[0], more_intruders=intruders[1:])
    card = _check_consistency(dataclasses.replace(card, source=source))
    if "id" not in data:
        raise CardError(source, "id", f"missing; a card must name its id ({CARD_ID_RULE}); "
                                      "every other key has a default")
    return card


def check_drawn(card: Card, drawn: Card) -> Card:
    """Validate a randomised card like a written one; returns ``drawn``.

    ``card`` is the card before the draw (its ``[randomise]`` names the drawn keys). Cards
    loaded from files cannot fail here (their ``[low, high]`` boxes were checked when loaded);
    cards built in code can.
    """
    fields = _float_fields()
    for path, _ in card.randomise:
        section, _, name = split_path(path)
        value = value_at(drawn, path)
        try:
            _check_number(value, fields[f"{section}.{name}"], card.source, path, False)
        except CardError as exc:
            raise CardError(card.source, f"randomise.{path}", f"drew {value!r}: {exc.problem}") from None
    return _check_consistency(drawn)


def parse_override(text: str, source: str = "--set") -> tuple[list[str], Any]:
    """Parse ``key.path=value``; the value is a TOML literal (a bare word is taken as a string).

    One override is one line and one value: control characters (a newline, which TOML would
    read as a second statement) and tables (which would replace a whole section) are refused.
    """
    if any(not ch.isprintable() for ch in text):
        raise CardError(source, repr(text), "must be one line: newlines and other control "
                                            "characters are not allowed")
    if "=" not in text:
        raise CardError(source, text, "expected key=value, e.g. intruder.speed_mps=12.5")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise CardError(source, text, "expected a dotted key such as cbf.d_thr_m")
    try:
        doc = tomllib.loads(f"v = {raw.strip()}")
        if set(doc) != {"v"}:
            raise tomllib.TOMLDecodeError("more than one value")
        value = doc["v"]
    except tomllib.TOMLDecodeError:
        if raw.strip() and all(ch.isalnum() or ch in "-_" for ch in raw.strip()):
            value = raw.strip()
        else:
            raise CardError(source, key, f"{raw!r} is not a TOML value") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise CardError(source, key, f"not a usable TOML value: {exc}") from None
    except RecursionError:
        raise CardError(source, key, "the value is nested too deeply") from None
    if isinstance(value, dict):
        raise CardError(source, key, "a value must be a number, string, boolean or array, not a "
                                     "table; set a section's keys one by one, e.g. "
                                     "--set cbf.d_thr_m=40")
    return key.split("."), value


def merge_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``--set`` overrides onto a parsed card mapping (deep copy; the input is untouched).

    Each key may be set once: a second ``--set`` of the same key (or of a key inside it) is an
    error, not a silent replacement.
    """
    import copy

    merged = copy.deepcopy(data)
    seen: dict[str, str] = {}
    for text in overrides:
        path, value = parse_override(text)
        dotted = ".".join(path)
        for other, other_text in seen.items():
            if other == dotted or other.startswith(dotted + ".") or dotted.startswith(other + "."):
                raise CardError(f"--set {text}", dotted,
                                f"also set by --set {other_text}; set each key once")
        seen[dotted] = text
        node = merged
        for part in path[:-1]:
            nxt = _override_table(node, part, text, dotted)
            if not isinstance(nxt, dict):
                raise CardError("--set", ".".join(path), f"{part} is not a table")
            node = nxt
        node[path[-1]] = value
    return merged


def _override_table(node: dict[str, Any], part: str, text: str, dotted: str) -> Any:
    """The table an override's key ``part`` names inside ``node`` (made if missing).

    ``intruder[k]`` is the k-th intruder (from 0) of an ``[[intruder]]`` array, or with k = 0
    the single ``[intruder]`` table; a plain ``intruder`` is the first intruder. Likewise
    ``manoeuvre[k]`` is the k-th segment of an intruder's schedule.
    """
    match = _INDEXED.fullmatch(part)
    name, index = (match.group(1), int(match.group(2))) if match else (part, None)
    if index is None and "[" in part:
        raise CardError(f"--set {text}", dotted, f"{part!r} is not a key; address the k-th "
                                                 "intruder (from 0) as intruder[k].KEY")
    if index is not None and name not in ("intruder", "manoeuvre"):
        raise CardError(f"--set {text}", dotted, f"{name} is not an array; only intruder[k] "
                                                 "and manoeuvre[k] take an index")
    what = {"intruder": "intruders", "manoeuvre": "manoeuvre segments"}.get(name, "")
    if name == "manoeuvre" and name not in node:
        raise CardError(f"--set {text}", dotted, "the intruder has no manoeuvre schedule; "
                                                 "write its [[intruder.manoeuvre]] in the card")
    nxt = node.setdefault(name, {})
    if isinstance(nxt, list) and what:
        k = index or 0
        if k >= len(nxt):
            raise CardError(f"--set {text}", dotted,
                            f"the card has {len(nxt)} {what}; allowed {name}[0] .. "
                            f"{name}[{len(nxt) - 1}]")
        return nxt[k]
    if index:
        raise CardError(f"--set {text}", dotted, f"the card has 1 {what[:-1]}; allowed "
                                                 f"{name}[0] or {name}")
    return nxt


def perception_override(overrides: list[str], mode: str | None) -> list[str]:
    """``overrides`` plus ``perception.mode=MODE`` for a ``--perception MODE`` flag (if given).

    Refused when a ``--set perception.mode=...`` is given too (one key, one setting).
    """
    if not mode:
        return list(overrides)
    for text in overrides:
        if parse_override(text)[0] in (["perception", "mode"], ["perception"]):
            raise CardError(f"--perception {mode}", "perception.mode",
                            f"also set by --set {text}; give one of them")
    return [*overrides, f"perception.mode={mode}"]


def builtin_cards_dir() -> Path:
    """Directory of the built-in cards shipped inside the package."""
    return Path(str(resources.files("encounters.core") / "builtin_cards"))


def builtin_card_ids() -> list[str]:
    """Ids of the built-in cards, sorted."""
    return sorted(p.stem for p in builtin_cards_dir().glob("*.toml"))


def resolve_card_path(card_or_id: str) -> Path:
    """A path to a TOML file, or a built-in id (case-insensitive, e.g. ``e1`` -> E1).

    A name ending in ``.toml``, or naming something that exists, is a file: it must be a
    regular file (a directory, a device, a FIFO or a dangling link is refused, each by name).
    """
    path = Path(card_or_id)
    try:
        is_file_like = path.suffix == ".toml" or path.exists() or path.is_symlink()
        if is_file_like:
            if path.is_dir():
                raise CardError(str(path), "", "is a directory, not a card file")
            if not path.exists():
                raise CardError(str(path), "", "no such card file")
            if not path.is_file():
                raise CardError(str(path), "", "not a regular file; a card is a TOML file")
            return path
    except CardError:
        raise
    except (OSError, ValueError) as exc:
        raise CardError(card_or_id, "", f"cannot be used as a card file: "
                                        f"{getattr(exc, 'strerror', None) or exc}") from None
    by_lower = {i.lower(): i for i in builtin_card_ids()}
    for candidate in (card_or_id.lower(), f"{card_or_id.lower()}-above"):
        if candidate in by_lower:  # "E1" is E1 above the horizon
            return builtin_cards_dir() / f"{by_lower[candidate]}.toml"
    raise CardError(card_or_id, "", "unknown card id or file; built-in cards: "
                                    + ", ".join(builtin_card_ids()))


def _read_card_text(path: Path, source: str) -> str:
    """The card file's text: UTF-8 (a leading byte-order mark is dropped), at most 1 MiB."""
    try:
        with path.open("rb") as fh:
            raw = fh.read(CARD_FILE_MAX_BYTES + 1)
    except OSError as exc:
        raise CardError(source, "", f"cannot read: {exc.strerror or exc}") from None
    if len(raw) > CARD_FILE_MAX_BYTES:
        raise CardError(source, "", f"larger than {CARD_FILE_MAX_BYTES >> 20} MiB; a card is a "
                                    "short TOML file")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CardError(source, "", f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def load_card(card_or_id: str | Path, overrides: list[str] | None = None) -> Card:
    """Load a card file or built-in id, apply ``--set`` overrides, validate."""
    path = resolve_card_path(str(card_or_id))
    source = str(path) if not path.is_relative_to(builtin_cards_dir()) else f"<builtin {path.stem}>"
    text = _read_card_text(path, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CardError(source, "", f"not valid TOML: {exc}") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise CardError(source, "", f"not a usable card: {exc}") from None
    except RecursionError:
        raise CardError(source, "", "not a card: nested too deeply") from None
    try:
        data = merge_overrides(data, overrides or [])
    except RecursionError:
        raise CardError(source, "", "not a card: nested too deeply") from None
    try:
        return card_from_mapping(data, source)
    except CardError as exc:
        for text in overrides or []:
            key = ".".join(parse_override(text)[0])
            if key == exc.key or key.startswith(f"{exc.key}.") or exc.key.startswith(f"{key}."):
                # the override is at fault, not the file
                raise CardError(f"--set {text} (on {source})", exc.key, exc.problem) from None
        raise


def with_value(card: Card, path: str, value: float) -> Card:
    """A copy of the card with one dotted ``section.field`` number replaced."""
    section, index, name = split_path(path)
    if index:
        more = list(card.more_intruders)
        more[index - 1] = dataclasses.replace(more[index - 1], **{name: value})
        return dataclasses.replace(card, more_intruders=tuple(more))
    updated = dataclasses.replace(getattr(card, section), **{name: value})
    return dataclasses.replace(card, **{section: updated})


def split_path(path: str) -> tuple[str, int | None, str]:
    """``section.name`` -> (section, None, name); ``intruder[k].name`` -> ("intruder", k, name).

    Raises ValueError when ``path`` is neither form.
    """
    head, dot, name = path.partition(".")
    if not dot or not name or "." in name:
        raise ValueError(path)
    match = _INDEXED.fullmatch(head)
    if match:
        return match.group(1), int(match.group(2)), name
    if "[" in head:
        raise ValueError(path)
    return head, None, name


def intruder_key(index: int) -> str:
    """The key of intruder ``index`` (from 0): ``intruder`` for the first, else ``intruder[k]``."""
    return "intruder" if index == 0 else f"intruder[{index}]"


def value_at(card: Card, path: str) -> Any:
    """The value of a ``section.name`` or ``intruder[k].name`` key of ``card``."""
    section, index, name = split_path(path)
    if index is not None:
        return getattr(card.intruders[index], name)
    return getattr(getattr(card, section), name)
