"""Parametric encounter models: a documented distribution over encounters, drawn as cards.

A model file (TOML, package data in ``encounters/campaign/encounter_models/`` or a user's
path) has three parts (and an optional fourth):

- ``[model]``: ``name`` (a card-id prefix), ``description``, ``sources`` (a list of strings:
  where the numbers come from) and ``nmac`` (a sentence saying which NMAC volume the cards use);
- ``[card]``: fixed card values under every drawn card (any card table or key except ``id``
  and ``randomise``), e.g. the site, the perception mode and the thresholds;
- ``[[variable]]``: the random variables, drawn independently in file order (a variable may
  depend on one categorical variable drawn before it through ``given``). Each has ``name``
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

What cards cannot carry is not modelled: vertical rates and turns (cards fly constant
velocities at constant heights), so a model's vertical miss distance is its height offset.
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
DERIVED = ("approach_angle_deg", "vertical_miss_m")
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

    @property
    def categorical(self) -> bool:
        """True for a categorical variable (its value is a string)."""
        return self.marginals[0][1].kind == "categorical"

    def marginal(self, draw: Mapping[str, float | str], proposal: bool = False) -> Marginal:
        """The distribution (or the proposal's concentrated part) given the values drawn before it."""
        table = dict(self.proposals if proposal else self.marginals)
        return table[str(draw[self.given])] if self.given else table[""]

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

        Kept inside its support; as cards carry it: 49.495 m/s, not 49.49453701229383.
        """
        out = dict(draw)
        for v in self.variables:
            if v.categorical or v.name in dict(self.fixed):
                continue
            m = v.marginal(out)
            out[v.name] = min(max(round(float(out[v.name]), DRAW_DECIMALS), m.low), m.high)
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
        return data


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
    return {name: value}


def _keys_written(name: str) -> tuple[str, ...]:
    if name == "approach_angle_deg":
        return ("intruder.geometry", "intruder.crossing_angle_deg")
    if name == "vertical_miss_m":
        return ("intruder.horizon", "intruder.vertical_offset_m")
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
    if name in DERIVED and kind == "categorical":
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
    return Variable(name, given, marginals, proposals, reason, mix)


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
    return model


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
            marginals = [v.marginal(fixed)] if not v.given or v.given in fixed else \
                [m for _, m in v.marginals]
            if not typed or all(m.log_pdf(value) == -math.inf for m in marginals):
                raise CardError(f"--set {text}", key, "outside the model's support of this variable")
            fixed[key] = value if v.categorical else float(value)
        else:
            card_sets.append(text)
    card = merge_overrides(dict(m.card), card_sets) if card_sets else m.card
    m = dataclasses.replace(m, card=card, fixed=tuple(fixed.items()))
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
    """A card mapping (scalars, then one level of tables) as TOML text that reads back equal."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    tables = {k: v for k, v in data.items() if isinstance(v, Mapping)}
    for key, value in data.items():
        if key not in tables:
            lines.append(f"{key} = {_toml_value(value)}")
    for name, table in tables.items():
        lines.append("")
        lines.append(f"[{name}]")
        for key, value in table.items():
            if isinstance(value, Mapping):
                raise ValueError(f"{name}.{key}: nested tables are not written")
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
