"""Parametric encounter models: a documented distribution over encounters, drawn as cards.

A model file (TOML, package data in ``encounters/campaign/encounter_models/`` or a user's
path) has three parts (and an optional fourth):

- ``[model]``: ``name`` (a card-id prefix), ``description``, ``sources`` (a list of strings:
  where the numbers come from) and ``nmac`` (a sentence saying which NMAC volume the cards use);
- ``[card]``: fixed card values under every drawn card (any card table or key except ``id``
  and ``randomise``), e.g. the site, the perception mode and the thresholds;
- ``[[variable]]``: the random variables, drawn independently in file order (a variable may
  depend on one categorical variable drawn before it through ``given``; the vertical rate's
  support also depends on the CPA height and time drawn before it, see below). Each has ``name``
  (a card key such as ``intruder.speed_mps`` or one of :data:`DERIVED`), ``reason`` (why
  these numbers) and a distribution: ``kind = "uniform"`` (``low``, ``high``), ``"normal"``
  (``mean``, ``std``, ``low``, ``high``: a normal *truncated* to [low, high], so that its
  density is exact) or ``"categorical"`` (``values``, ``weights``; weights are normalised).
  With ``given = "other.variable"`` the parameters are in ``[variable.by.<category>]``.
  An optional ``proposal`` table (a uniform or normal distribution, its support inside the
  model's, plus ``mix``) is the importance-sampling proposal of that variable
  (:mod:`encounters.campaign.importance`): a *defensive mixture* (Hesterberg 1995),
  q = mix q_c + (1 - mix) p of the concentrated distribution q_c and the model's p, so that
  the weight p / q never exceeds 1 / (1 - mix) (``mix`` in [0, 1), default 0.5), also where
  q_c is zero (outside a narrower support); a proposal without the model's part would give
  huge weights wherever its tails are lighter.
- ``[proposal]`` (optional): ``mix = a`` in (0, 1) makes the proposal a *joint* defensive
  mixture, q = a prod_i q_i + (1 - a) p: with probability a every variable is drawn from its
  own proposal q_i (the product of the variables' mixtures above), else the whole encounter
  from the model. Then no weight exceeds 1 / (1 - a), however many variables are
  concentrated (a product of per-variable mixtures bounds it only by the product of theirs).
- ``[proposals.<name>]`` (optional, any number): named proposals, one per event of interest
  (``visafe-sim sample MODEL --proposal <name>``): ``reason``, ``mix`` (the joint a above,
  default 1) and ``[proposals.<name>.variables.<variable>]`` tables (as a variable's
  ``proposal``, with its own ``mix``). A named proposal replaces the per-variable ``proposal``
  tables: the variables it does not name are drawn from the model under it.

Derived variables (:data:`DERIVED`) write several card keys:

- ``approach_angle_deg`` in [0, 180]: the intruder's course minus the ownship's, folded onto
  [0, 180] by the mirror symmetry of the encounter (a crossing from the right is the mirror
  image of one from the left with the miss side swapped; cards carry crossings from the left
  only). Below 10 deg the card is an ``overtake`` (same course), above 170 deg a ``head-on``
  (opposite course), else a ``crossing`` at that angle (the card's crossing range is 10-170).
- ``vertical_miss_m``: intruder height minus ownship height at CPA, m (positive = above the
  horizon): ``intruder.horizon`` and ``intruder.vertical_offset_m``.
- ``vertical_rate_mps``: the intruder's vertical rate, m/s, *climb positive* (up; NED's
  down-velocity is its negative), held through its CPA point: the intruder starts at the CPA
  height minus rate x (T - L), T the time to CPA and L its platform's climb lag
  (:data:`CLIMB_LAG_S`; ``intruder.horizon`` and ``intruder.vertical_offset_m`` of the card are
  then the *start* offset) and a ``climb`` segment at ``at_s = 0`` moves its altitude command
  at |rate| to the height it reaches at the run's end (CPA height + rate x
  ``thresholds.run_after_cpa_s``): the airframe trails the command by L, so the flown path is
  one straight line through the CPA point (after L s level at the start). A rate of 0 writes
  no segment. Needs ``ownship.altitude_m``, ``vertical_miss_m`` and
  ``intruder.time_to_cpa_s`` drawn before it, and ``floor_m`` (and optionally ``ceiling_m``):
  heights above the site the whole path stays within. **The rule** (exact, so weights stay
  exact): the rate's distribution (and each proposal part) is its marginal *truncated* to the
  rates that keep the path in [floor, ceiling] given the drawn CPA height H = own altitude +
  vertical miss, T' = T - L and time after CPA t_a: max((H - ceiling) / T', -(H - floor) /
  t_a) <= rate <= min((H - floor) / T', (ceiling - H) / t_a). A truncated normal or uniform is
  again one (on the narrower support), so its density, normalised by the CDF, enters target
  and proposal alike. The file is refused if any draw could leave an empty truncation (every H
  must lie strictly inside (floor, ceiling)), if the rates exceed a drawn platform's climb or
  descent limit (:data:`aircraft.manoeuvres.LIMITS`) or if the floor is below its lowest
  altitude, or a time to CPA is not longer than the lag.
- ``manoeuvre`` (categorical: ``none``, ``turn``, ``blunder``) with ``manoeuvre_start_s``
  (s before the nominal CPA the segment fires, a time trigger ``at_s = T - start``, so both
  policies meet the same intruder), ``manoeuvre_heading_change_deg`` (turn: the new course
  minus the nominal one, positive = to the right) and ``manoeuvre_turn_rate_deg_s`` (turn and
  blunder): written as one ``[[intruder.manoeuvre]]`` segment. The parameters are drawn for
  every category and used only by the ones that need them (``none`` uses none, ``blunder`` no
  heading change): an unused parameter's factor is the same in target and proposal, so it
  leaves the weights unchanged, and a search may move it to no effect (its failure-vs-target
  distance then stays near 0). The start must lie inside every time to CPA and the turn rate
  inside every drawn platform's limit at its top speed, else the file is refused.

Time of day is carried by the weather presets (``clear_morning``, ``clear_noon``, ``low_sun``,
``dusk`` differ in sun elevation), so it is part of the weather variable.

Units are the cards' (SI; angles in degrees). The density of a draw
(:meth:`EncounterModel.log_density`) is the product of the variables' densities (continuous
ones per unit of their value, categorical ones as probabilities).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from encounters.core.cards import CARD_ID_PATTERN, Card, card_from_mapping, merge_overrides, parse_override
from encounters.core.errors import CardError

KINDS = ("uniform", "normal", "categorical")
MANOEUVRES = ("none", "turn", "blunder")
"""Categories of the ``manoeuvre`` variable."""
MANOEUVRE_PARAMETERS = ("manoeuvre_start_s", "manoeuvre_heading_change_deg",
                        "manoeuvre_turn_rate_deg_s")
DERIVED = ("approach_angle_deg", "vertical_miss_m", "vertical_rate_mps", "manoeuvre",
           *MANOEUVRE_PARAMETERS)
RATE_NEEDS = ("ownship.altitude_m", "vertical_miss_m", "intruder.time_to_cpa_s")
"""The variables the vertical rate's truncation depends on (drawn before it)."""
CLIMB_LAG_S = {"multirotor": 1.0, "vtol": 2.5, "c172": 4.0}
"""How long each intruder platform's height trails a ramped altitude command, s: the medians
of ``python3 -m benchmarks.study_vertical_lag`` truth flights (multirotor 1.00 s, VTOL 2.50 s
over 20 draws each, c172 4.00 s over 10), measured without a lead. A drawn vertical rate's
path starts rate x lag nearer its CPA height, so that the flown path meets the CPA point."""
OVERTAKE_BELOW_DEG = 10.0
"""Approach angles below this are overtakes (the card's crossing range starts here), deg."""
HEAD_ON_ABOVE_DEG = 170.0
"""Approach angles above this are head-on encounters (the card's crossing range ends here), deg."""
MODEL_FILE_MAX_BYTES = 1 << 20
DRAW_DECIMALS = 3
"""Decimals of a drawn continuous value in the cards of ``visafe-sim sample`` (mm, mm/s, 0.001 deg)."""


@dataclass(frozen=True)
class Marginal:
    """One distribution of one variable (units of the variable).

    kind: one of :data:`KINDS`; low, high: support (continuous); mean, std: of the normal
    before truncation; values, weights: categories and their probabilities (sum 1).
    """

    kind: str
    low: float = -math.inf
    high: float = math.inf
    mean: float = 0.0
    std: float = 0.0
    values: tuple[str, ...] = ()
    weights: tuple[float, ...] = ()

    def _normal_mass(self) -> float:
        """Probability mass of the untruncated normal inside [low, high]."""
        a = (self.low - self.mean) / (self.std * math.sqrt(2.0))
        b = (self.high - self.mean) / (self.std * math.sqrt(2.0))
        return 0.5 * (math.erf(b) - math.erf(a))

    def log_pdf(self, x: float | str) -> float:
        """Log density at ``x`` (log probability for a category); -inf outside the support."""
        if self.kind == "categorical":
            if x not in self.values:
                return -math.inf
            w = self.weights[self.values.index(str(x))]
            return math.log(w) if w > 0 else -math.inf
        x = float(x)
        if not self.low <= x <= self.high:
            return -math.inf
        if self.kind == "uniform":
            return -math.log(self.high - self.low)
        z = (x - self.mean) / self.std
        return -0.5 * z * z - math.log(self.std * math.sqrt(2.0 * math.pi) * self._normal_mass())

    def truncated(self, low: float, high: float) -> Marginal:
        """The continuous distribution conditioned on [low, high] (the same kind, narrower support).

        A uniform or a normal truncated to [max(self.low, low), min(self.high, high)]: its
        density is renormalised by its own mass there, exactly.
        """
        lo, hi = max(self.low, low), min(self.high, high)
        if not lo < hi:
            raise ValueError(f"empty truncation [{lo:g}, {hi:g}]")
        return dataclasses.replace(self, low=lo, high=hi)

    def draw(self, rng: np.random.Generator) -> float | str:
        """One draw (a truncated normal by inverting its CDF, so one uniform per draw)."""
        if self.kind == "categorical":
            return self.values[int(rng.choice(len(self.values), p=np.asarray(self.weights)))]
        u = float(rng.uniform())
        if self.kind == "uniform":
            return self.low + (self.high - self.low) * u
        from scipy.special import ndtr, ndtri

        lo = float(ndtr((self.low - self.mean) / self.std))
        hi = float(ndtr((self.high - self.mean) / self.std))
        x = self.mean + self.std * float(ndtri(lo + (hi - lo) * u))
        return float(min(max(x, self.low), self.high))


@dataclass(frozen=True)
class Variable:
    """One random variable of a model.

    name: a card key (``section.key``) or one of :data:`DERIVED`; given: the categorical
    variable it depends on ("" for none); marginals: category -> distribution ("" -> the
    distribution when ``given`` is empty); proposals: the same for the concentrated part of
    the importance-sampling proposal (equal to ``marginals`` when the file gives none); mix:
    its weight in the proposal mixture (0 without a proposal); reason: why these numbers.
    """

    name: str
    given: str
    marginals: tuple[tuple[str, Marginal], ...]
    proposals: tuple[tuple[str, Marginal], ...]
    reason: str = ""
    mix: float = 0.0  # weight of the concentrated part in the proposal mixture, [0, 1)
    # vertical_rate_mps only: the path's floor and ceiling above the site, m, and the time
    # the run goes on after the nominal CPA, s (the card's thresholds.run_after_cpa_s)
    floor_m: float = -math.inf
    ceiling_m: float = math.inf
    after_cpa_s: float = 0.0
    # vertical_rate_mps only: (platform, climb lag s) pairs and the platform when not drawn
    lags_s: tuple[tuple[str, float], ...] = ()
    platform: str = ""

    def lead_s(self, draw: Mapping[str, float | str]) -> float:
        """The climb lag L of the draw's intruder platform, s (0 for a platform without one)."""
        return dict(self.lags_s).get(str(draw.get("intruder.platform", self.platform)), 0.0)

    @property
    def categorical(self) -> bool:
        """True for a categorical variable (its value is a string)."""
        return self.marginals[0][1].kind == "categorical"

    def bounds(self, draw: Mapping[str, float | str]) -> tuple[float, float]:
        """(low, high) of the values the draw's earlier values allow; (-inf, inf) but for the rate.

        For ``vertical_rate_mps`` (m/s, climb positive) the rates whose straight path through
        the CPA point stays within [floor_m, ceiling_m] from the start (T - L before CPA at the
        rate, after L level) to the run's end (``after_cpa_s`` after it): see the module
        docstring.
        """
        if self.name != "vertical_rate_mps":
            return -math.inf, math.inf
        h_cpa, t_path = self.path_times(draw)
        return self.rate_bounds(h_cpa, h_cpa, t_path)

    def path_times(self, draw: Mapping[str, float | str]) -> tuple[float, float]:
        """(CPA height above the site H, m; climbing time before CPA T - L, s) of a draw."""
        h_cpa = float(draw["ownship.altitude_m"]) + float(draw["vertical_miss_m"])
        return h_cpa, float(draw["intruder.time_to_cpa_s"]) - self.lead_s(draw)

    def rate_bounds(self, h_lo: float, h_hi: float, t_path: float) -> tuple[float, float]:
        """The rates (m/s, climb positive) that keep every path in [floor_m, ceiling_m].

        For CPA heights in [h_lo, h_hi] and a climbing time t_path before CPA (one draw:
        h_lo = h_hi; over a model's support: its tightest corner, see check_path_rules).
        """
        lo = (h_hi - self.ceiling_m) / t_path
        hi = (h_lo - self.floor_m) / t_path
        if self.after_cpa_s > 0.0:
            lo = max(lo, -(h_lo - self.floor_m) / self.after_cpa_s)
            hi = min(hi, (self.ceiling_m - h_hi) / self.after_cpa_s)
        return lo, hi

    def marginal(self, draw: Mapping[str, float | str], proposal: bool = False) -> Marginal:
        """The distribution (or the proposal's concentrated part) given the values drawn before it.

        Truncated to :meth:`bounds` (the vertical rate's path rule).
        """
        table = dict(self.proposals if proposal else self.marginals)
        m = table[str(draw[self.given])] if self.given else table[""]
        if self.name == "vertical_rate_mps":
            m = m.truncated(*self.bounds(draw))
        return m

    def draw_value(self, draw: Mapping[str, float | str], rng: np.random.Generator,
                   proposal: bool = False) -> float | str:
        """One value given the values drawn before it, from the model or the proposal mixture."""
        if not proposal or self.mix == 0.0:
            return self.marginal(draw, proposal).draw(rng)
        concentrated = float(rng.uniform()) < self.mix
        return self.marginal(draw, concentrated).draw(rng)

    def log_pdf(self, draw: Mapping[str, float | str], proposal: bool = False) -> float:
        """Log density of this variable's value in ``draw`` under the model or the proposal."""
        x = draw[self.name]
        lp = self.marginal(draw).log_pdf(x)
        if not proposal or self.mix == 0.0:
            return lp
        lq = self.marginal(draw, True).log_pdf(x)
        return float(np.logaddexp(math.log(self.mix) + lq, math.log1p(-self.mix) + lp))


@dataclass(frozen=True)
class NamedProposal:
    """A named importance-sampling proposal of a model (file ``[proposals.<name>]``).

    mix: weight a of the joint concentrated part (see :class:`EncounterModel`); reason: why
    these numbers; variables: (variable name, concentrated distributions per category, the
    variable's own mix) for each variable it concentrates; the others are drawn from the model.
    """

    mix: float
    reason: str
    variables: tuple[tuple[str, tuple[tuple[str, Marginal], ...], float], ...]


@dataclass(frozen=True)
class EncounterModel:
    """A parametric encounter model (see the module docstring).

    name: card-id prefix; description, sources, nmac: documentation; card: the fixed card
    mapping under every draw; variables: in drawing order; source: the file it came from;
    fixed: variable name -> value for variables held fixed by ``--set`` (conditioning);
    proposal_mix: weight a of the concentrated part of a joint defensive proposal
    q = a prod_i q_i + (1 - a) p (file ``[proposal] mix``; 1.0 = the product of the
    variables' own mixtures q_i alone).
    """

    name: str
    description: str
    sources: tuple[str, ...]
    nmac: str
    card: Mapping[str, Any]
    variables: tuple[Variable, ...]
    source: str
    fixed: tuple[tuple[str, float | str], ...] = ()
    proposal_mix: float = 1.0  # in (0, 1]
    named_proposals: tuple[tuple[str, NamedProposal], ...] = ()

    @property
    def continuous(self) -> tuple[Variable, ...]:
        """The continuous variables (those a search moves), in drawing order."""
        return tuple(v for v in self.variables if not v.categorical)

    def variable(self, name: str) -> Variable:
        """The variable called ``name``."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def with_proposal(self, name: str) -> EncounterModel:
        """The model with its proposal replaced by the named one ("default": unchanged)."""
        if name == "default":
            return self
        table = dict(self.named_proposals)
        if name not in table:
            raise CardError(self.source, "proposals", f"no proposal {name!r}; allowed: "
                                                      + ", ".join(["default", *table]))
        prop = table[name]
        changes = {n: (q, mix) for n, q, mix in prop.variables}
        variables = tuple(
            dataclasses.replace(v, proposals=changes[v.name][0], mix=changes[v.name][1])
            if v.name in changes else dataclasses.replace(v, proposals=v.marginals, mix=0.0)
            for v in self.variables)
        return dataclasses.replace(self, variables=variables, proposal_mix=prop.mix)

    def draw(self, rng: np.random.Generator, proposal: bool = False) -> dict[str, float | str]:
        """One draw of every variable (from the proposal when ``proposal``), fixed ones included."""
        fixed = dict(self.fixed)
        if proposal and self.proposal_mix < 1.0:
            proposal = float(rng.uniform()) < self.proposal_mix
        out: dict[str, float | str] = {}
        for v in self.variables:
            out[v.name] = fixed[v.name] if v.name in fixed else v.draw_value(out, rng, proposal)
        return out

    def rounded(self, draw: Mapping[str, float | str]) -> dict[str, float | str]:
        """The draw with every continuous value rounded to :data:`DRAW_DECIMALS` decimals.

        Kept inside its support; as cards carry it: 49.495 m/s, not 49.49453701229383. The
        vertical rate is rounded towards 0 (its truncation, from the rounded values before it,
        always holds 0, so it stays inside without touching a bound).
        """
        out = dict(draw)
        for v in self.variables:
            if v.categorical or v.name in dict(self.fixed):
                continue
            m = v.marginal(out)
            x = float(out[v.name])
            if v.name == "vertical_rate_mps":
                scale = 10.0 ** DRAW_DECIMALS
                r = math.trunc(x * scale) / scale
                out[v.name] = r if m.low <= r <= m.high else min(max(x, m.low), m.high)
                continue
            out[v.name] = min(max(round(x, DRAW_DECIMALS), m.low), m.high)
        return out

    def log_density(self, draw: Mapping[str, float | str], proposal: bool = False) -> float:
        """Log density of a draw under the model (or its proposal); fixed variables excluded.

        Holding a variable fixed conditions on it: its factor is the same under model and
        proposal, so it is left out of both.
        """
        fixed = dict(self.fixed)
        free = [v for v in self.variables if v.name not in fixed]
        lq = float(sum(v.log_pdf(draw, proposal) for v in free))
        if not proposal or self.proposal_mix >= 1.0:
            return lq
        lp = float(sum(v.log_pdf(draw) for v in free))
        return float(np.logaddexp(math.log(self.proposal_mix) + lq, math.log1p(-self.proposal_mix) + lp))

    def card_mapping(self, draw: Mapping[str, float | str], card_id: str, seed: int) -> dict[str, Any]:
        """The card (as a TOML mapping) of one draw: the fixed ``[card]`` part plus the draw."""
        data: dict[str, Any] = {"id": card_id, "seed": int(seed), "runs": 1,
                                **json.loads(json.dumps(self.card))}
        for name, value in draw.items():
            for key, card_value in card_values(name, value).items():
                section, field_name = key.split(".")
                data.setdefault(section, {})[field_name] = card_value
        schedule = []
        if "vertical_rate_mps" in draw:
            climb = self._vertical_path(draw, data)
            if climb:
                schedule.append(climb)
        turn = _manoeuvre_segment(draw, data)
        if turn:
            schedule.append(turn)
        if schedule:
            data.setdefault("intruder", {})["manoeuvre"] = schedule
        return data

    def _vertical_path(self, draw: Mapping[str, float | str], data: dict[str, Any]) -> dict[str, Any]:
        """Write the start offset of the vertical rate's path into ``data``; its climb segment.

        Start height = CPA height - rate x (T - L), its offset from the ownship to 1e-6 m, kept at or
        above the floor (a rounding below it is taken up so that the card's own check of the
        start never fails);
        the climb goes on to the height at the run's end. {} for a rate of 0.
        """
        v = self.variable("vertical_rate_mps")
        rate = float(draw["vertical_rate_mps"])
        own = float(draw["ownship.altitude_m"])
        h_cpa, t_path = v.path_times(draw)
        start = min(max(h_cpa - rate * t_path, v.floor_m), v.ceiling_m)
        offset = round(start - own, 6)
        while own + offset < v.floor_m:  # the card's start height: own + offset, as a float
            offset = math.nextafter(offset, math.inf)
        intruder = data.setdefault("intruder", {})
        intruder["horizon"] = "above" if offset >= 0.0 else "below"
        intruder["vertical_offset_m"] = abs(offset)
        if rate == 0.0:
            return {}
        end = min(max(h_cpa + rate * v.after_cpa_s, v.floor_m), v.ceiling_m)
        return {"kind": "climb", "at_s": 0.0, "altitude_m": end, "climb_rate_mps": abs(rate)}


def card_values(name: str, value: float | str) -> dict[str, Any]:
    """Card keys written by one variable's value (see :data:`DERIVED`)."""
    if name == "approach_angle_deg":
        angle = float(value)
        if angle < OVERTAKE_BELOW_DEG:
            return {"intruder.geometry": "overtake"}
        if angle > HEAD_ON_ABOVE_DEG:
            return {"intruder.geometry": "head-on"}
        return {"intruder.geometry": "crossing", "intruder.crossing_angle_deg": angle}
    if name == "vertical_miss_m":
        dz = float(value)
        return {"intruder.horizon": "above" if dz >= 0.0 else "below",
                "intruder.vertical_offset_m": abs(dz)}
    if name == "vertical_rate_mps" or name == "manoeuvre" or name in MANOEUVRE_PARAMETERS:
        return {}  # written with the others by EncounterModel.card_mapping
    return {name: value}


def _manoeuvre_segment(draw: Mapping[str, float | str], data: Mapping[str, Any]) -> dict[str, Any]:
    """The ``[[intruder.manoeuvre]]`` segment of a drawn ``manoeuvre`` ({} for none or no such variable).

    Fired by time, ``manoeuvre_start_s`` before the nominal CPA; a turn's new course is the
    intruder's nominal course (from the card's geometry) plus the heading change (deg, right
    positive), wrapped onto (-180, 180].
    """
    kind = str(draw.get("manoeuvre", "none"))
    if kind == "none":
        return {}
    intruder = data.get("intruder", {})
    at_s = max(float(intruder.get("time_to_cpa_s", 30.0)) - float(draw["manoeuvre_start_s"]), 0.0)
    segment: dict[str, Any] = {"kind": kind, "at_s": round(at_s, DRAW_DECIMALS),
                               "rate_deg_s": float(draw["manoeuvre_turn_rate_deg_s"])}
    if kind == "turn":
        own_course = float(data.get("ownship", {}).get("course_deg", 0.0))
        geometry = intruder.get("geometry", "head-on")
        relative = {"head-on": 180.0, "overtake": 0.0}.get(
            geometry, float(intruder.get("crossing_angle_deg", 90.0)))
        course = own_course + relative + float(draw["manoeuvre_heading_change_deg"])
        segment["heading_deg"] = round(180.0 - (180.0 - course) % 360.0, DRAW_DECIMALS)
    return segment


def _keys_written(name: str) -> tuple[str, ...]:
    if name == "approach_angle_deg":
        return ("intruder.geometry", "intruder.crossing_angle_deg")
    if name == "vertical_miss_m":
        return ("intruder.horizon", "intruder.vertical_offset_m")
    if name == "vertical_rate_mps":
        return ("intruder.manoeuvre[climb]",)
    if name == "manoeuvre" or name in MANOEUVRE_PARAMETERS:
        return (f"intruder.manoeuvre[{name}]",)
    return (name,)


# ---------------------------------------------------------------------------------------------
# Reading model files


def models_dir() -> Path:
    """Directory of the models shipped inside the package."""
    return Path(str(resources.files("encounters.campaign") / "encounter_models"))


def builtin_model_ids() -> list[str]:
    """Names of the shipped models (file stems), sorted."""
    return sorted(p.stem for p in models_dir().glob("*.toml"))


def resolve_model_path(model: str | Path) -> Path:
    """A model file path, or the name of a shipped model (e.g. ``suas``)."""
    path = Path(model)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise CardError(str(path), "", "no such model file (a model is a TOML file)")
        return path
    shipped = models_dir() / f"{model}.toml"
    if shipped.is_file():
        return shipped
    raise CardError(str(model), "", "unknown model name or file; shipped models: "
                                    + ", ".join(builtin_model_ids()))


def _number(src: str, key: str, raw: Mapping[str, Any], name: str) -> float:
    if name not in raw:
        raise CardError(src, f"{key}.{name}", "missing")
    value = raw[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CardError(src, f"{key}.{name}", f"expected a finite number, got {value!r}")
    return float(value)


_KEYS = {"uniform": {"low", "high"}, "normal": {"mean", "std", "low", "high"},
         "categorical": {"values", "weights"}}


def _marginal(src: str, key: str, raw: Any, kind: str) -> Marginal:
    if not isinstance(raw, Mapping):
        raise CardError(src, key, f"expected a table of {', '.join(sorted(_KEYS[kind]))}")
    kind = raw.get("kind", kind)
    if kind not in KINDS:
        raise CardError(src, f"{key}.kind", f"{kind!r} is not allowed; allowed: {', '.join(KINDS)}")
    extra = sorted(set(raw) - _KEYS[kind] - {"kind"})
    if extra:
        raise CardError(src, f"{key}.{extra[0]}", f"unknown key for a {kind} distribution; "
                                                  f"allowed: kind, {', '.join(sorted(_KEYS[kind]))}")
    if kind == "categorical":
        values, weights = raw.get("values"), raw.get("weights")
        if not isinstance(values, list) or not values or not all(isinstance(v, str) for v in values) \
                or len(set(values)) != len(values):
            raise CardError(src, f"{key}.values", "expected a non-empty array of distinct strings")
        if not isinstance(weights, list) or len(weights) != len(values) or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and w >= 0
                for w in weights) or sum(weights) <= 0:
            raise CardError(src, f"{key}.weights", f"expected {len(values)} finite weights >= 0 "
                                                   "with a positive sum (one per value)")
        total = float(sum(weights))
        return Marginal("categorical", values=tuple(values),
                        weights=tuple(float(w) / total for w in weights))
    low, high = _number(src, key, raw, "low"), _number(src, key, raw, "high")
    if not low < high:
        raise CardError(src, f"{key}.high", f"{high:g} must be above low {low:g}")
    if kind == "uniform":
        return Marginal("uniform", low=low, high=high)
    mean, std = _number(src, key, raw, "mean"), _number(src, key, raw, "std")
    if std <= 0:
        raise CardError(src, f"{key}.std", f"{std:g} must be above 0")
    m = Marginal("normal", low=low, high=high, mean=mean, std=std)
    if m._normal_mass() < 1e-9:
        raise CardError(src, f"{key}.mean", f"the normal({mean:g}, {std:g}) puts no mass in "
                                            f"[{low:g}, {high:g}]")
    return m


def _proposal(src: str, where_key: str, prop: Any, marginals: tuple[tuple[str, Marginal], ...],
              given: str, kind: str) -> tuple[tuple[tuple[str, Marginal], ...], float]:
    """(concentrated distributions per category, mix) of one variable's proposal table."""
    mix = prop.get("mix", 0.5) if isinstance(prop, Mapping) else 0.5
    if isinstance(mix, bool) or not isinstance(mix, (int, float)) or not 0.0 < mix < 1.0:
        raise CardError(src, f"{where_key}.mix", f"{mix!r}: allowed (0, 1), the weight of "
                                                 "the concentrated part (the rest is the model)")
    mix = float(mix)
    if isinstance(prop, Mapping):
        prop = {k: v for k, v in prop.items() if k != "mix"}
    if given:
        if not isinstance(prop, Mapping) or sorted(prop) != sorted(dict(marginals)):
            raise CardError(src, where_key, f"expected one table per value of {given}")
        proposals = tuple((c, _marginal(src, f"{where_key}.{c}", prop[c], kind))
                          for c, _ in marginals)
    else:
        proposals = (("", _marginal(src, where_key, prop, kind)),)
    for (c, m), (_, q) in zip(marginals, proposals, strict=True):
        where = where_key + (f".{c}" if c else "")
        if m.kind == "categorical":
            if q.values != m.values or any(pq == 0 < pm for pm, pq in zip(m.weights, q.weights,
                                                                           strict=True)):
                raise CardError(src, where, "the proposal must have the same values and a "
                                            "positive weight wherever the model has one")
        elif not m.low <= q.low < q.high <= m.high:
            raise CardError(src, where, f"the proposal's support [{q.low:g}, {q.high:g}] must "
                                        f"lie inside the model's [{m.low:g}, {m.high:g}] (no "
                                        "draw the model cannot make)")
    return proposals, mix


def _variable(src: str, index: int, raw: Any, seen: dict[str, Variable]) -> Variable:
    key = f"variable[{index}]"
    if not isinstance(raw, Mapping):
        raise CardError(src, key, "expected a table")
    allowed = {"name", "kind", "given", "by", "reason", "proposal"} | set().union(*_KEYS.values())
    if isinstance(raw.get("name"), str) and raw["name"] == "vertical_rate_mps":
        allowed |= {"floor_m", "ceiling_m"}
    extra = sorted(set(raw) - allowed)
    if extra:
        raise CardError(src, f"{key}.{extra[0]}", "unknown key; allowed: " + ", ".join(sorted(allowed)))
    name = raw.get("name")
    if not isinstance(name, str) or (name not in DERIVED and name.count(".") != 1):
        raise CardError(src, f"{key}.name", f"expected a card key 'section.key' or one of "
                                            f"{', '.join(DERIVED)}, got {name!r}")
    if name in seen:
        raise CardError(src, f"{key}.name", f"{name!r} is drawn twice")
    kind = raw.get("kind", "")
    if kind not in KINDS:
        raise CardError(src, f"{key}.kind", f"{kind!r} is not allowed; allowed: {', '.join(KINDS)}")
    if name == "manoeuvre":
        values = raw.get("values")
        if kind != "categorical":
            raise CardError(src, f"{key}.kind", "manoeuvre is a category; allowed: categorical")
        if isinstance(values, list) and not set(values) <= set(MANOEUVRES):
            raise CardError(src, f"{key}.values", f"{sorted(set(values) - set(MANOEUVRES))[0]!r} "
                                                  f"is not a manoeuvre; allowed: {', '.join(MANOEUVRES)}")
    elif name in DERIVED and kind == "categorical":
        raise CardError(src, f"{key}.kind", f"{name} is a number; allowed: uniform, normal")
    given = raw.get("given", "")
    body = {k: v for k, v in raw.items() if k in _KEYS[kind]}
    if given:
        if given not in seen or not seen[given].categorical:
            raise CardError(src, f"{key}.given", f"{given!r} is not a categorical variable drawn "
                                                 "before this one")
        by = raw.get("by")
        cats = dict(seen[given].marginals)[""].values
        if not isinstance(by, Mapping) or sorted(by) != sorted(cats):
            raise CardError(src, f"{key}.by", f"expected one table per value of {given}: "
                                              + ", ".join(cats))
        marginals = tuple((c, _marginal(src, f"{key}.by.{c}", {"kind": kind, **by[c]}, kind))
                          for c in cats)
    else:
        if "by" in raw:
            raise CardError(src, f"{key}.by", "needs given = a categorical variable drawn before")
        marginals = (("", _marginal(src, key, {"kind": kind, **body}, kind)),)
    proposals, mix = marginals, 0.0
    if "proposal" in raw:
        proposals, mix = _proposal(src, f"{key}.proposal", raw["proposal"], marginals, given, kind)
    reason = raw.get("reason", "")
    if not isinstance(reason, str) or not reason.strip():
        raise CardError(src, f"{key}.reason", "missing; say where the numbers come from")
    if name != "vertical_rate_mps":
        return Variable(name, given, marginals, proposals, reason, mix)
    missing = [n for n in RATE_NEEDS if n not in seen]
    if missing:
        raise CardError(src, f"{key}.name", "the vertical rate's path is drawn from "
                                            f"{', '.join(RATE_NEEDS)}: draw {missing[0]} before it")
    if "floor_m" not in raw:
        raise CardError(src, f"{key}.floor_m", "missing; the lowest height above the site the "
                                               "intruder's path may reach, m")
    floor = _number(src, key, raw, "floor_m")
    ceiling = _number(src, key, raw, "ceiling_m") if "ceiling_m" in raw else math.inf
    if not floor < ceiling:
        raise CardError(src, f"{key}.ceiling_m", f"{ceiling:g} must be above floor_m {floor:g}")
    return Variable(name, given, marginals, proposals, reason, mix, floor, ceiling)


def _support(v: Variable, draw: Mapping[str, float | str] | None = None) -> tuple[float, float]:
    """(lowest low, highest high) of a continuous variable over its categories (fixed: the value)."""
    if draw is not None and v.name in draw:
        x = float(draw[v.name])
        return x, x
    parts = [m for _, m in v.marginals]
    return min(m.low for m in parts), max(m.high for m in parts)


def _platforms(model: EncounterModel) -> tuple[str, ...]:
    """The intruder platforms the model can draw (the variable's values or the card's one)."""
    fixed = dict(model.fixed)
    if "intruder.platform" in fixed:
        return (str(fixed["intruder.platform"]),)
    for v in model.variables:
        if v.name == "intruder.platform":
            m = v.marginals[0][1]
            return tuple(c for c, w in zip(m.values, m.weights, strict=True) if w > 0)
    return (str(model.card.get("intruder", {}).get("platform", "multirotor")),)


def check_path_rules(model: EncounterModel) -> EncounterModel:
    """Check the vertical rate's and the manoeuvre's rules over the model's whole support.

    Returns the model with the rate's ``after_cpa_s`` taken from its card. Refused with one
    :class:`CardError` naming the file and key: a rate beyond a drawn platform's climb or
    descent limit, a floor below its lowest altitude, a CPA height not strictly inside
    (floor, ceiling) (the truncation could leave nothing), a truncation whose always-allowed
    part has no mass, a start offset beyond the card's 200 m, a manoeuvre start outside the
    times to CPA or a turn rate beyond a platform's limit.
    """
    from aircraft.manoeuvres import LIMITS

    src = model.source
    names = {v.name: v for v in model.variables}
    fixed = dict(model.fixed)
    platforms = [p for p in _platforms(model) if p in LIMITS]
    index = {v.name: i for i, v in enumerate(model.variables)}
    if "vertical_rate_mps" in names:
        v = names["vertical_rate_mps"]
        key = f"variable[{index[v.name]}]"
        after = float(model.card.get("thresholds", {}).get("run_after_cpa_s", 10.0))
        default_platform = str(model.card.get("intruder", {}).get("platform", "multirotor"))
        v = dataclasses.replace(v, after_cpa_s=after, lags_s=tuple(CLIMB_LAG_S.items()),
                                platform=default_platform)
        own_lo, own_hi = _support(names["ownship.altitude_m"], fixed)
        dz_lo, dz_hi = _support(names["vertical_miss_m"], fixed)
        t_lo, t_hi = _support(names["intruder.time_to_cpa_s"], fixed)
        leads = [CLIMB_LAG_S.get(p, 0.0) for p in _platforms(model)]
        if t_lo <= max(leads):
            raise CardError(src, key, f"times to CPA from {t_lo:g} s: the path needs more than "
                                      f"the platform's climb lag {max(leads):g} s")
        t_lo, t_hi = t_lo - max(leads), t_hi - min(leads)  # T - L over the support
        h_lo, h_hi = own_lo + dz_lo, own_hi + dz_hi
        for p in platforms:
            lim = LIMITS[p]
            if v.floor_m < lim.altitude_min_m:
                raise CardError(src, f"{key}.floor_m", f"{v.floor_m:g} m is below the {p}'s lowest "
                                                       f"altitude; allowed at least {lim.altitude_min_m:g} m")
            for c, m in (*v.marginals, *v.proposals):
                if c and c != p and v.given == "intruder.platform":
                    continue
                where = f"{key}.by.{c}" if c else key
                if m.high > lim.climb_rate_max_mps:
                    raise CardError(src, f"{where}.high", f"{m.high:g} m/s climbs faster than the {p} "
                                                          f"can; allowed at most {lim.climb_rate_max_mps:g} "
                                                          f"m/s ({lim.basis})")
                if -m.low > lim.descent_rate_max_mps:
                    raise CardError(src, f"{where}.low", f"{m.low:g} m/s descends faster than the "
                                                         f"{p} can; allowed at least "
                                                         f"{-lim.descent_rate_max_mps:g} m/s ({lim.basis})")
        if not v.floor_m < h_lo or not h_hi < v.ceiling_m:
            raise CardError(src, f"{key}.floor_m", f"CPA heights {h_lo:g}-{h_hi:g} m (ownship altitude "
                                                   "plus vertical miss) must lie strictly between "
                                                   f"floor_m {v.floor_m:g} and ceiling_m {v.ceiling_m:g}, "
                                                   "else the truncation of the rate can leave nothing")
        # every draw's bounds contain [lo_all, hi_all]: the tightest corner of the support
        lo_all, hi_all = v.rate_bounds(h_lo, h_hi, t_hi)
        named = [(f"proposals.{pname}.variables.vertical_rate_mps", c, q)
                 for pname, prop in model.named_proposals
                 for vname, parts, _ in prop.variables if vname == v.name for c, q in parts]
        for where, c, m in [(key, c, m) for c, m in (*v.marginals, *v.proposals)] + named:
            where = f"{where}.by.{c}" if c and where == key else (f"{where}.{c}" if c else where)
            lo, hi = max(m.low, lo_all), min(m.high, hi_all)
            if not lo < hi or (m.kind == "normal"
                               and dataclasses.replace(m, low=lo, high=hi)._normal_mass() < 1e-9):
                raise CardError(src, where, f"the truncation can leave nothing: some draws allow only "
                                            f"rates in [{lo_all:.3g}, {hi_all:.3g}] m/s, where this "
                                            f"distribution on [{m.low:g}, {m.high:g}] has no mass")
        if "vertical_rate_mps" in fixed and not lo_all <= float(fixed["vertical_rate_mps"]) <= hi_all:
            raise CardError(src, "vertical_rate_mps", f"held at {fixed['vertical_rate_mps']:g} m/s: some "
                                                      f"draws allow only [{lo_all:.3g}, {hi_all:.3g}] m/s")
        top = max(abs(dz_lo) + max(0.0, max(m.high for _, m in v.marginals)) * t_hi,
                  abs(dz_hi) + max(0.0, -min(m.low for _, m in v.marginals)) * t_hi)
        top = min(top, max(v.ceiling_m - own_lo, own_hi - v.floor_m))
        if top > 200.0:
            raise CardError(src, f"{key}.ceiling_m", f"start offsets up to {top:g} m from the ownship; "
                                                     "the card allows at most 200 m: lower ceiling_m or "
                                                     "the rates")
        variables = tuple(v if w.name == v.name else w for w in model.variables)
        model = dataclasses.replace(model, variables=variables)
    if "manoeuvre" in names:
        for needed in MANOEUVRE_PARAMETERS:
            if needed not in names or index[needed] < index["manoeuvre"]:
                raise CardError(src, f"variable[{index['manoeuvre']}]", f"a manoeuvre needs "
                                                                       f"{', '.join(MANOEUVRE_PARAMETERS)} "
                                                                       "drawn after it")
        s_lo, s_hi = _support(names["manoeuvre_start_s"], fixed)
        t_lo = _support(names["intruder.time_to_cpa_s"], fixed)[0] if "intruder.time_to_cpa_s" in names \
            else float(model.card.get("intruder", {}).get("time_to_cpa_s", 30.0))
        if not 0.0 <= s_lo or s_hi > t_lo:
            raise CardError(src, f"variable[{index['manoeuvre_start_s']}]",
                            f"starts {s_lo:g}-{s_hi:g} s before CPA; allowed within [0, {t_lo:g}] s "
                            "(the least time to CPA)")
        r_lo, r_hi = _support(names["manoeuvre_turn_rate_deg_s"], fixed)
        for p in platforms:
            top = math.degrees(LIMITS[p].turn_rate_at(LIMITS[p].speed_max_mps))
            if r_hi > top or r_lo <= 0.0:
                raise CardError(src, f"variable[{index['manoeuvre_turn_rate_deg_s']}]",
                                f"turn rates {r_lo:g}-{r_hi:g} deg/s; the {p} turns at most "
                                f"{top:.3g} deg/s at its top speed: allowed (0, {top:.3g}]")
    elif any(n in names for n in MANOEUVRE_PARAMETERS):
        raise CardError(src, "variable", "manoeuvre parameters without a manoeuvre variable")
    return model


def _named_proposals(src: str, raw: Any, seen: Mapping[str, Variable]
                     ) -> tuple[tuple[str, NamedProposal], ...]:
    """The ``[proposals.<name>]`` tables: mix (joint, (0, 1]), reason, variables.<variable>."""
    if not isinstance(raw, Mapping):
        raise CardError(src, "proposals", "expected tables [proposals.<name>]")
    out = []
    for pname, table in raw.items():
        key = f"proposals.{pname}"
        if pname == "default" or not CARD_ID_PATTERN.fullmatch(pname):
            raise CardError(src, key, "expected a name of letters, digits, '.', '_' or '-' other "
                                      "than 'default' (the per-variable proposal tables)")
        if not isinstance(table, Mapping):
            raise CardError(src, key, "expected a table of mix, reason and variables")
        extra = sorted(set(table) - {"mix", "reason", "variables"})
        if extra:
            raise CardError(src, f"{key}.{extra[0]}", "unknown key; allowed: mix, reason, variables")
        reason = table.get("reason", "")
        if not isinstance(reason, str) or not reason.strip():
            raise CardError(src, f"{key}.reason", "missing; say why this proposal concentrates where it does")
        mix = table.get("mix", 1.0)
        if isinstance(mix, bool) or not isinstance(mix, (int, float)) or not 0.0 < mix <= 1.0:
            raise CardError(src, f"{key}.mix", f"{mix!r}: allowed (0, 1], the weight of the "
                                               "concentrated part (the rest is the model)")
        variables = table.get("variables")
        if not isinstance(variables, Mapping) or not variables:
            raise CardError(src, f"{key}.variables", "expected one table per concentrated variable")
        parts = []
        for vname, prop in variables.items():
            if vname not in seen:
                raise CardError(src, f"{key}.variables.{vname}", "not a variable of this model; "
                                                                 "allowed: " + ", ".join(seen))
            v = seen[vname]
            q, vmix = _proposal(src, f"{key}.variables.{vname}", prop, v.marginals, v.given,
                                v.marginals[0][1].kind)
            parts.append((vname, q, vmix))
        out.append((pname, NamedProposal(float(mix), reason, tuple(parts))))
    return tuple(out)


def model_from_mapping(data: Mapping[str, Any], source: str) -> EncounterModel:
    """Build and check a model from a parsed TOML mapping (every draw must be a valid card).

    Refused with :class:`CardError` (file, key, what is allowed) on a malformed file; the
    check of the cards draws a few encounters (fixed seed) and loads them with the project's
    card loader.
    """
    unknown = sorted(set(data) - {"model", "card", "variable", "proposal", "proposals"})
    if unknown:
        raise CardError(source, unknown[0], "unknown key; allowed: model, card, variable, "
                                            "proposal, proposals")
    joint = data.get("proposal", {"mix": 1.0})
    if not isinstance(joint, Mapping) or sorted(joint) != ["mix"]:
        raise CardError(source, "proposal", "expected a table with only mix (the weight of the "
                                            "concentrated part of the joint proposal)")
    joint_mix = joint["mix"]
    if isinstance(joint_mix, bool) or not isinstance(joint_mix, (int, float)) or \
            not 0.0 < joint_mix <= 1.0 or ("proposal" in data and joint_mix == 1.0):
        raise CardError(source, "proposal.mix", f"{joint_mix!r}: allowed (0, 1), the weight of the "
                                                "concentrated part (the rest is the model)")
    head = data.get("model")
    if not isinstance(head, Mapping):
        raise CardError(source, "model", "missing; a model needs [model] name, description, "
                                         "sources, nmac")
    extra = sorted(set(head) - {"name", "description", "sources", "nmac"})
    if extra:
        raise CardError(source, f"model.{extra[0]}", "unknown key; allowed: name, description, "
                                                    "sources, nmac")
    name = head.get("name")
    if not isinstance(name, str) or not CARD_ID_PATTERN.fullmatch(name) or len(name) > 50:
        raise CardError(source, "model.name", "expected a name of 1-50 letters, digits, '.', '_' "
                                              "or '-' (it prefixes the card ids)")
    sources = head.get("sources")
    if not isinstance(sources, list) or not sources or not all(isinstance(s, str) for s in sources):
        raise CardError(source, "model.sources", "expected a non-empty array of strings naming "
                                                 "where the numbers come from")
    for text_key in ("description", "nmac"):
        if not isinstance(head.get(text_key), str):
            raise CardError(source, f"model.{text_key}", "expected a string")
    card = data.get("card", {})
    if not isinstance(card, Mapping) or {"id", "randomise", "runs", "seed"} & set(card):
        raise CardError(source, "card", "expected a table of fixed card values without id, seed, "
                                        "runs or randomise")
    raws = data.get("variable")
    if not isinstance(raws, list) or not raws:
        raise CardError(source, "variable", "expected at least one [[variable]]")
    seen: dict[str, Variable] = {}
    written: dict[str, str] = {}
    for i, raw in enumerate(raws):
        v = _variable(source, i, raw, seen)
        for key in _keys_written(v.name):
            if key in written:
                raise CardError(source, f"variable[{i}].name", f"writes {key}, which "
                                                               f"{written[key]} writes too")
            written[key] = v.name
        seen[v.name] = v
    model = EncounterModel(name, head["description"], tuple(sources), head["nmac"], card,
                           tuple(seen.values()), source, proposal_mix=float(joint_mix),
                           named_proposals=_named_proposals(source, data.get("proposals", {}), seen))
    return check_path_rules(model)


def _support_text(pairs: Sequence[tuple[str, Marginal]]) -> str:
    """The supports of (category, marginal) pairs, for an error line: ``[3, 18] (multirotor)``."""
    if any(m.kind == "categorical" for _, m in pairs):
        seen = dict.fromkeys(c for _, m in pairs for c in m.values)
        return ", ".join(repr(c) for c in seen)
    return ", ".join(f"[{m.low:g}, {m.high:g}]" + (f" ({c})" if c else "") for c, m in pairs)


def load_model(model: str | Path, overrides: Sequence[str] = ()) -> EncounterModel:
    """Load a model file or shipped model name; ``--set`` overrides apply to every drawn card.

    An override of a key that a variable draws holds that variable at the value (the model is
    then conditioned on it; its density factor is left out of target and proposal alike). A key
    written by a derived variable cannot be overridden (hold the derived variable instead:
    ``--set approach_angle_deg=180``).
    """
    path = resolve_model_path(model)
    source = str(path) if not path.is_relative_to(models_dir()) else f"<model {path.stem}>"
    try:
        raw = path.read_bytes()
        if len(raw) > MODEL_FILE_MAX_BYTES:
            raise CardError(source, "", "larger than 1 MiB; a model is a short TOML file")
        data = tomllib.loads(raw.decode("utf-8-sig"))
    except OSError as exc:
        raise CardError(source, "", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise CardError(source, "", f"not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise CardError(source, "", f"not valid TOML: {exc}") from None
    m = model_from_mapping(data, source)
    fixed: dict[str, float | str] = {}
    card_sets: list[str] = []
    derived_keys = {k: v.name for v in m.variables if v.name in DERIVED for k in _keys_written(v.name)}
    names = {v.name: v for v in m.variables}
    for text in overrides:
        path_parts, value = parse_override(text)
        key = ".".join(path_parts)
        if key in derived_keys:
            raise CardError(f"--set {text}", key, f"drawn by the model's {derived_keys[key]}; "
                                                  f"hold that instead (--set {derived_keys[key]}=...)")
        if key in names:
            v = names[key]
            typed = isinstance(value, str) if v.categorical else \
                isinstance(value, (int, float)) and not isinstance(value, bool)
            pairs = [("", v.marginal(fixed))] if (not v.given or v.given in fixed) and \
                v.name != "vertical_rate_mps" else list(v.marginals)
            marginals = [m for _, m in pairs]
            if not typed or all(m.log_pdf(value) == -math.inf for m in marginals):
                raise CardError(f"--set {text}", key, "outside the model's support of this "
                                "variable; allowed: " + _support_text(pairs))
            fixed[key] = value if v.categorical else float(value)
        else:
            card_sets.append(text)
    card = merge_overrides(dict(m.card), card_sets) if card_sets else m.card
    m = check_path_rules(dataclasses.replace(m, card=card, fixed=tuple(fixed.items())))
    check_model_cards(m)
    return m


def check_model_cards(model: EncounterModel, draws: int = 16, seed: int = 0) -> None:
    """Draw ``draws`` encounters (model and proposal) and load each with the card loader.

    A platform the card loader does not know yet is allowed (see :func:`validate_card`); any
    other refusal is the model file's fault and is raised naming it.
    """
    for name, _ in model.named_proposals:
        check_model_cards(dataclasses.replace(model.with_proposal(name), named_proposals=()),
                          draws=8, seed=seed)
    rng = np.random.default_rng(seed)
    for i in range(draws):
        draw = model.draw(rng, proposal=bool(i % 2))
        data = model.card_mapping(draw, f"{model.name}-check", 0)
        try:
            validate_card(data, model.source)
        except CardError as exc:
            raise CardError(model.source, exc.key, f"a drawn card is not valid: {exc.problem}") from None


def validate_card(data: Mapping[str, Any], source: str) -> Card | None:
    """Load a drawn card with the project's own card loader; None if its platform is unknown.

    An intruder platform this build's card loader does not list (e.g. a crewed airframe that
    is being added) cannot be checked yet: the card is written and flown once the platform is
    registered. Every other refusal raises :class:`CardError`.
    """
    from encounters.core.cards import INTRUDER_PLATFORMS

    platform = data.get("intruder", {}).get("platform")
    if isinstance(platform, str) and platform not in INTRUDER_PLATFORMS:
        return None
    return card_from_mapping(data, source)


# ---------------------------------------------------------------------------------------------
# Writing cards


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"not a finite number: {value!r}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ValueError(f"cannot write {value!r} as TOML")


def card_toml(data: Mapping[str, Any], header: str = "") -> str:
    """A card mapping (scalars, then one level of tables) as TOML text that reads back equal.

    A table's array of tables (an intruder's ``manoeuvre`` schedule) follows the table as
    ``[[table.key]]`` blocks.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    tables = {k: v for k, v in data.items() if isinstance(v, Mapping)}
    for key, value in data.items():
        if key not in tables:
            lines.append(f"{key} = {_toml_value(value)}")
    for name, table in tables.items():
        lines.append("")
        lines.append(f"[{name}]")
        arrays = {k: v for k, v in table.items() if isinstance(v, (list, tuple)) and v
                  and all(isinstance(x, Mapping) for x in v)}
        for key, value in table.items():
            if isinstance(value, Mapping):
                raise ValueError(f"{name}.{key}: nested tables are not written")
            if key not in arrays:
                lines.append(f"{key} = {_toml_value(value)}")
        for key, items in arrays.items():
            for item in items:
                lines.append("")
                lines.append(f"[[{name}.{key}]]")
                for k, value in item.items():
                    lines.append(f"{k} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
