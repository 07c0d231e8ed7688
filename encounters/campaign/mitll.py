"""MIT Lincoln Laboratory's uncorrelated Bayesian-network encounter models: reader and sampler.

A parameter file (e.g. ``uncor_1200only_fwse_v1p2.txt``, public, BSD-2; the project does not
ship them: pass the path of a copy) describes how one aircraft flies as two discrete Bayesian
networks over binned variables:

- the *initial* network over G (geographic domain), A (airspace class), L (altitude layer),
  v (airspeed, kt), v-dot (kt/s), h-dot (vertical rate, ft/min) and psi-dot (turn rate,
  deg/s): a DAG (``G_initial``, row = parent, column = child), the bins of each variable
  (``r_initial``) and the counts ``N_initial``: for each variable in order, an r_i x q_i
  matrix stored column by column (q_i = product of the parents' bin counts), whose column j is
  the parents' configuration j, numbered with the first parent (lowest variable index) varying
  fastest;
- the *transition* network (``*_transition``) over the same variables at t and the dynamic
  ones (v-dot, h-dot, psi-dot) at t + 1 s; counts are given for the t + 1 variables only;
- ``boundaries``: bin edges per initial variable (``*`` = discrete: the bin is the value) and
  ``resample_rates``: per variable, the probability per 1 s step that a continuous value is
  redrawn inside its (unchanged) bin.

Sampling (:class:`BayesNet`): each variable in topological order from its counts given its
parents' bins. Where a parent configuration was never observed (a column of zeros) it is
drawn uniformly (a Dirichlet prior of one count per bin there, none elsewhere). A bin becomes
a value uniformly inside it (:meth:`BayesNet.value`), except the bin that straddles zero,
which is 0 exactly. Tracks (:meth:`BayesNet.track`) step the transition network once per
second, redraw a value when its bin changes (and with the resample rate otherwise) and
integrate airspeed, height and heading.

Pairing (:func:`load_paired_model`): the drawn aircraft becomes the intruder of a card,
the rest of the encounter (ownship, horizontal miss distance, approach angle, time to CPA,
weather) is drawn from a pairing encounter model (default ``crewed_fixed_wing``). The
intruder's initial airspeed is the card's intruder speed and its altitude is the ownship's
plus the pairing's vertical miss: draws whose airspeed lies outside the card platform's
envelope or whose altitude the pairing model's ownship cannot meet (its altitude range) are
rejected, i.e. the model is conditioned on encounters the cards can fly; the acceptance rate
is reported. The cards' intruder flies a constant velocity, so the track's accelerations,
vertical rates and turns are written beside the cards (``tracks.csv``), not flown; the pairing
model's own vertical rate and manoeuvre variables (if any) are left out, the network being the
intruder's motion.

Weighted (``visafe-sim sample FILE --proposal [NAME]``): the MIT LL model stays the target;
the pairing's variables are drawn from the pairing model's proposal (its default or named
one), the intruder from the network as before. Each accepted draw's raw weight is the
pairing's p / q of the values it drew; because acceptance depends on the drawn vertical miss,
the target is p(x | accepted) and the proposal q(x | accepted), whose ratio is
(p / q) P_q(accepted) / P_p(accepted). The mean raw weight of the accepted draws estimates
P_p / P_q, so the weights are self-normalised: w_i = raw w_i / mean(raw w) (their mean is 1).
The estimates are then ratio estimators; their intervals treat the weights as fixed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from encounters.campaign.encounter_model import (
    DRAW_DECIMALS,
    MANOEUVRE_PARAMETERS,
    EncounterModel,
    load_model,
)
from encounters.core.cards import SEED_MAX
from encounters.core.errors import CardError

KT_TO_MPS = 0.514444
FT_TO_M = 0.3048
FIRST_LINE = "# labels_initial"
SECTIONS = ("labels_initial", "G_initial", "r_initial", "N_initial", "labels_transition",
            "G_transition", "r_transition", "N_transition", "boundaries", "resample_rates")
PLATFORM_SPEEDS_MPS = {"c172": (45.0, 60.0), "multirotor": (0.0, 18.0), "vtol": (18.0, 30.0)}
"""Airspeed envelopes of the card platforms an MIT LL intruder can become, m/s."""
MAX_TRIES = 10_000


@dataclass(frozen=True)
class Network:
    """One discrete Bayesian network of a parameter file.

    labels: variable names (n,); dag: (n, n) bool, dag[i, j] = i is a parent of j; bins: (n,)
    bins per variable; counts: per variable, an (r_i, q_i) array of counts (None where the file
    gives none: the t variables of the transition network); order: a topological order.
    """

    labels: tuple[str, ...]
    dag: np.ndarray
    bins: np.ndarray
    counts: tuple[np.ndarray | None, ...]
    order: tuple[int, ...]

    def parents(self, i: int) -> np.ndarray:
        """Parent indices of variable i, increasing."""
        return np.flatnonzero(self.dag[:, i])

    def column(self, i: int, x: np.ndarray) -> np.ndarray:
        """Parent-configuration column of variable i for bin vectors x (m, n), 0-based."""
        pa = self.parents(i)
        if pa.size == 0:
            return np.zeros(x.shape[0], dtype=int)
        strides = np.concatenate(([1], np.cumprod(self.bins[pa][:-1])))
        return (x[:, pa] * strides).sum(axis=1).astype(int)

    def probabilities(self, i: int) -> np.ndarray:
        """(r_i, q_i) conditional probabilities of variable i (columns sum to 1).

        Counts as given; a column without any count is uniform.
        """
        n = self.counts[i]
        assert n is not None
        total = n.sum(axis=0, keepdims=True)
        uniform = np.full_like(n, 1.0 / n.shape[0], dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            p = np.where(total > 0, n / np.where(total > 0, total, 1.0), uniform)
        return p

    def draw(self, i: int, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Bins of variable i for each row of x (m, n) given its parents' bins there."""
        cdf = np.cumsum(self.probabilities(i), axis=0)[:, self.column(i, x)]  # (r_i, m)
        u = rng.uniform(size=x.shape[0])
        return np.minimum((u[None, :] > cdf).sum(axis=0), self.bins[i] - 1)


def _topological(dag: np.ndarray) -> tuple[int, ...]:
    n = dag.shape[0]
    order: list[int] = []
    done = np.zeros(n, dtype=bool)
    while len(order) < n:
        ready = [j for j in range(n) if not done[j] and all(done[np.flatnonzero(dag[:, j])])]
        if not ready:
            raise ValueError("the network has a cycle")
        for j in ready:
            order.append(j)
            done[j] = True
    return tuple(order)


@dataclass(frozen=True)
class BayesNet:
    """An MIT LL uncorrelated encounter model read from its parameter file.

    initial, transition: the two networks; boundaries: per initial variable, its bin edges
    (an empty array for a discrete variable); resample_rates: (n,) per-step probabilities;
    temporal: (t index, t+1 index) pairs of the transition network; source: the file.
    """

    initial: Network
    transition: Network
    boundaries: tuple[np.ndarray, ...]
    resample_rates: np.ndarray
    temporal: tuple[tuple[int, int], ...]
    source: str

    def index(self, label: str) -> int:
        r"""Index of an initial variable by its label (``L``, ``v``, ``\dot h``, ...)."""
        return self.initial.labels.index(label)

    def sample_initial(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, vars) 0-based bins of the initial network."""
        x = np.zeros((n, len(self.initial.labels)), dtype=int)
        for i in self.initial.order:
            x[:, i] = self.initial.draw(i, x, rng)
        return x

    def value(self, i: int, b: int, rng: np.random.Generator) -> float:
        """A value of initial variable i in (0-based) bin b: uniform in it, 0 in the zero bin.

        Discrete variables (no edges) return the bin number, 1-based as in the file.
        """
        edges = self.boundaries[i]
        if edges.size == 0:
            return float(b + 1)
        lo, hi = float(edges[b]), float(edges[b + 1])
        if lo < 0.0 < hi:
            return 0.0
        return lo + (hi - lo) * float(rng.uniform())

    def track(self, bins: np.ndarray, seconds: int, rng: np.random.Generator,
              start: Mapping[int, float] | None = None) -> dict[str, np.ndarray]:
        """A 1 Hz track from initial bins (vars,): the dynamic network stepped ``seconds`` times.

        ``start``: initial variable index -> its value already drawn inside its bin (kept).

        Returns arrays of shape (seconds + 1,): t_s, airspeed_kt, vdot_kt_s, hdot_ft_min,
        psidot_deg_s, altitude_ft (AGL) and heading_deg (from the initial heading 0).
        """
        ini = self.initial
        n0 = len(ini.labels)
        names = {"v": self.index("v"), "L": self.index("L")}
        dyn = [i for i in range(n0) if any(t == i for t, _ in self.temporal)]
        x = np.zeros((1, len(self.transition.labels)), dtype=int)
        x[0, :n0] = bins
        values = {i: self.value(i, int(bins[i]), rng) for i in range(n0)}
        values.update(start or {})
        out = {k: np.zeros(seconds + 1) for k in ("t_s", "airspeed_kt", "vdot_kt_s", "hdot_ft_min",
                                                  "psidot_deg_s", "altitude_ft", "heading_deg")}
        vdot, hdot, psidot = (self.index(k) for k in ("\\dot v", "\\dot h", "\\dot \\psi"))
        v, h, psi = values[names["v"]], values[names["L"]], 0.0
        for step in range(seconds + 1):
            out["t_s"][step] = step
            out["airspeed_kt"][step] = v
            out["vdot_kt_s"][step] = values[vdot]
            out["hdot_ft_min"][step] = values[hdot]
            out["psidot_deg_s"][step] = values[psidot]
            out["altitude_ft"][step] = h
            out["heading_deg"][step] = psi
            if step == seconds:
                break
            v = max(0.0, v + values[vdot])
            h = h + values[hdot] / 60.0
            psi = (psi + values[psidot]) % 360.0
            old = x.copy()
            for i in self.transition.order:
                if self.transition.counts[i] is not None:
                    x[0, i] = self.transition.draw(i, x, rng)[0]
            for t_idx, t1_idx in self.temporal:
                x[0, t_idx] = x[0, t1_idx]
            for i in dyn:
                if x[0, i] != old[0, i] or rng.uniform() < self.resample_rates[i]:
                    values[i] = self.value(i, int(x[0, i]), rng)
        return out


def is_mitll_file(path: str | Path) -> bool:
    """True when ``path`` is a file whose first line is an MIT LL parameter file's."""
    p = Path(path)
    try:
        if not p.is_file():
            return False
        with p.open("r", encoding="utf-8", errors="replace") as fh:
            return fh.readline().strip() == FIRST_LINE
    except OSError:
        return False


def _numbers(src: str, section: str, line: str) -> np.ndarray:
    try:
        return np.array([float(t) for t in line.split()], dtype=float)
    except ValueError:
        raise CardError(src, section, "expected numbers separated by spaces") from None


def _network(src: str, sec: Mapping[str, list[str]], kind: str, first_counted: int) -> Network:
    labels = tuple(t.strip().strip('"') for t in sec[f"labels_{kind}"][0].split(","))
    labels = tuple(t for t in labels if t)
    n = len(labels)
    rows = sec[f"G_{kind}"]
    if len(rows) != n:
        raise CardError(src, f"G_{kind}", f"expected {n} rows (one per variable), got {len(rows)}")
    dag = np.array([_numbers(src, f"G_{kind}", r) for r in rows])
    if dag.shape != (n, n) or not np.isin(dag, (0, 1)).all():
        raise CardError(src, f"G_{kind}", f"expected an {n} x {n} matrix of 0 and 1")
    dag = dag.astype(bool)
    bins = _numbers(src, f"r_{kind}", sec[f"r_{kind}"][0])
    if bins.shape != (n,) or np.any(bins < 1) or np.any(bins != np.round(bins)):
        raise CardError(src, f"r_{kind}", f"expected {n} positive integers")
    bins = bins.astype(int)
    flat = _numbers(src, f"N_{kind}", " ".join(sec[f"N_{kind}"]))
    if np.any(flat < 0) or not np.all(np.isfinite(flat)):
        raise CardError(src, f"N_{kind}", "counts must be finite and >= 0")
    try:
        order = _topological(dag)
    except ValueError:
        raise CardError(src, f"G_{kind}", "the graph has a cycle") from None
    counts: list[np.ndarray | None] = []
    at = 0
    for i in range(n):
        if i < first_counted:
            counts.append(None)
            continue
        q = int(np.prod(bins[np.flatnonzero(dag[:, i])]))
        size = int(bins[i]) * q
        if at + size > flat.size:
            raise CardError(src, f"N_{kind}", f"too few counts: {flat.size} given, variable "
                                              f"{labels[i]} needs up to {at + size}")
        counts.append(flat[at:at + size].reshape((q, int(bins[i]))).T.copy())  # column-major
        at += size
    if at != flat.size:
        raise CardError(src, f"N_{kind}", f"{flat.size} counts given, the network needs {at}")
    return Network(labels, dag, bins, tuple(counts), order)


def read_bayes_net(path: str | Path) -> BayesNet:
    """Read an MIT LL parameter file; malformed files raise :class:`CardError` (file, section)."""
    src = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="strict")
    except OSError as exc:
        raise CardError(src, "", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CardError(src, "", "not a text file") from None
    sec: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        if line.startswith("# "):
            current = line[2:].strip()
            if current in sec:
                raise CardError(src, current, "section given twice")
            sec[current] = []
        elif current is not None and line.strip():
            sec[current].append(line)
    missing = [s for s in SECTIONS if not sec.get(s)]
    if missing:
        raise CardError(src, missing[0], "missing section; an MIT LL parameter file has: "
                                         + ", ".join(SECTIONS))
    initial = _network(src, sec, "initial", 0)
    n0 = len(initial.labels)
    transition = _network(src, sec, "transition", n0)
    if tuple(lb.replace("(t)", "") for lb in transition.labels[:n0]) != initial.labels:
        raise CardError(src, "labels_transition", "its first variables must be the initial ones")
    if not np.array_equal(transition.bins[:n0], initial.bins):
        raise CardError(src, "r_transition", "the first variables' bins must equal r_initial")
    temporal = []
    for i, lb in enumerate(transition.labels):
        if lb.endswith("(t)"):
            target = lb[:-3] + "(t+1)"
            if target not in transition.labels:
                raise CardError(src, "labels_transition", f"{lb} has no {target}")
            temporal.append((i, transition.labels.index(target)))
    bounds = sec["boundaries"]
    if len(bounds) != n0:
        raise CardError(src, "boundaries", f"expected {n0} lines (one per initial variable)")
    boundaries = []
    for i, line in enumerate(bounds):
        if line.strip() == "*":
            boundaries.append(np.zeros(0))
            continue
        edges = _numbers(src, "boundaries", line)
        if edges.size != initial.bins[i] + 1 or np.any(np.diff(edges) <= 0):
            raise CardError(src, "boundaries", f"{initial.labels[i]}: expected "
                                               f"{initial.bins[i] + 1} increasing edges")
        boundaries.append(edges)
    rates = _numbers(src, "resample_rates", sec["resample_rates"][0])
    if rates.shape != (n0,) or np.any((rates < 0) | (rates > 1)):
        raise CardError(src, "resample_rates", f"expected {n0} probabilities")
    for needed in ("L", "v", "\\dot v", "\\dot h", "\\dot \\psi"):
        if needed not in initial.labels:
            raise CardError(src, "labels_initial", f"no variable {needed!r}")
    return BayesNet(initial, transition, tuple(boundaries), rates, tuple(temporal), src)


def marginal(net: Network, i: int) -> np.ndarray:
    """Exact marginal (r_i,) of initial-network variable i, summing over its ancestors.

    By enumeration of the ancestors' joint (fine for the models' few low-level variables).
    """
    anc: set[int] = set()
    todo = [i]
    while todo:
        for p in net.parents(todo.pop()):
            if int(p) not in anc:
                anc.add(int(p))
                todo.append(int(p))
    members = sorted(anc | {i})
    joint = np.ones([int(net.bins[m]) for m in members])
    grids = np.indices(joint.shape).reshape(len(members), -1).T  # (configs, len(members))
    x = np.zeros((grids.shape[0], len(net.labels)), dtype=int)
    x[:, members] = grids
    prob = np.ones(grids.shape[0])
    for m in members:
        prob *= net.probabilities(m)[x[:, m], net.column(m, x)]
    out = np.zeros(int(net.bins[i]))
    np.add.at(out, x[:, i], prob)
    return out


# ---------------------------------------------------------------------------------------------
# Pairing with the ownship


@dataclass(frozen=True)
class PairedSample:
    """One paired encounter: like :class:`encounters.campaign.importance.Sample` plus its track.

    track: the intruder's 1 Hz track (see :meth:`BayesNet.track`); tries: draws of the
    network until this one was accepted. log_target - log_proposal is the log of the
    (self-normalised) weight; both 0 for a draw from the model itself.
    """

    index: int
    card_id: str
    draw: Mapping[str, float | str]
    log_target: float
    log_proposal: float
    seed: int
    track: Mapping[str, np.ndarray]
    tries: int

    @property
    def weight(self) -> float:
        """Importance weight (1: drawn from the (conditioned) model itself)."""
        return math.exp(self.log_target - self.log_proposal)


@dataclass(frozen=True)
class PairedModel:
    """An MIT LL intruder paired with the ownship of an encounter model (see the module docstring).

    net: the network; pairing: the encounter model drawing everything but the intruder's
    speed and altitude; platform: the card platform of the intruder; speeds_mps: its envelope;
    altitude_m: the ownship altitudes the pairing allows (low, high).
    """

    net: BayesNet
    pairing: EncounterModel
    platform: str
    speeds_mps: tuple[float, float]
    altitude_m: tuple[float, float]

    @property
    def name(self) -> str:
        """Card-id prefix: ``mitll-<file stem>`` (shortened)."""
        return ("mitll-" + Path(self.net.source).stem)[:50]

    @property
    def source(self) -> str:
        """The parameter file."""
        return self.net.source

    @property
    def description(self) -> str:
        """One line."""
        return (f"MIT LL uncorrelated model {Path(self.net.source).name} paired with "
                f"{self.pairing.name}: intruder platform {self.platform}")

    @property
    def sources(self) -> tuple[str, ...]:
        """Where the numbers come from."""
        return (f"MIT Lincoln Laboratory, em-model-manned-bayes: {Path(self.net.source).name}",
                *self.pairing.sources)

    @property
    def nmac(self) -> str:
        """The pairing model's NMAC volume."""
        return self.pairing.nmac

    @property
    def fixed(self) -> tuple[tuple[str, float | str], ...]:
        """The pairing model's fixed variables."""
        return self.pairing.fixed

    @property
    def variables(self) -> tuple[Any, ...]:
        """The pairing's variables plus the network's drawn values (names for samples.csv)."""
        extra = tuple(_Named(n) for n in ("mitll.G", "mitll.A", "mitll.altitude_ft",
                                            "mitll.airspeed_kt", "mitll.hdot_ft_min",
                                            "mitll.tries"))
        return (*self.pairing.variables, *extra)

    def card_mapping(self, draw: Mapping[str, float | str], card_id: str, seed: int) -> dict[str, Any]:
        """The card of one paired draw."""
        return self.pairing.card_mapping({k: v for k, v in draw.items() if not k.startswith("mitll.")},
                                         card_id, seed)

    def draw_one(self, index: int, seed: int, proposal: bool = False) -> PairedSample:
        """Draw ``index`` (``SeedSequence(seed, spawn_key=(index,))``), rejecting what cards cannot fly.

        With ``proposal`` the pairing is drawn from its proposal and the sample carries the raw
        weight p / q of the pairing's values (normalised by :meth:`draw_samples`).
        """
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(index,))))
        iv, il = self.net.index("v"), self.net.index("L")
        for tries in range(1, MAX_TRIES + 1):
            draw = self.pairing.rounded(self.pairing.draw(rng, proposal=proposal))
            log_w = self.pairing.log_density(draw) - self.pairing.log_density(draw, True) \
                if proposal else 0.0
            bins = self.net.sample_initial(1, rng)[0]
            speed_kt = self.net.value(iv, int(bins[iv]), rng)
            alt_ft = self.net.value(il, int(bins[il]), rng)
            speed, alt_int_m = round(speed_kt * KT_TO_MPS, DRAW_DECIMALS), alt_ft * FT_TO_M
            alt_own_m = round(alt_int_m - float(draw["vertical_miss_m"]), DRAW_DECIMALS)
            lo, hi = self.speeds_mps
            if not (lo <= speed <= hi and self.altitude_m[0] <= alt_own_m <= self.altitude_m[1]):
                continue
            draw = {**draw, "intruder.platform": self.platform, "intruder.speed_mps": speed,
                    "ownship.altitude_m": alt_own_m}
            seconds = int(math.ceil(float(draw["intruder.time_to_cpa_s"]) +
                                    float(self.pairing.card.get("thresholds", {}).get(
                                        "run_after_cpa_s", 10.0))))
            track = self.net.track(bins, seconds, rng, start={iv: speed_kt, il: alt_ft})
            card_seed = int(rng.integers(0, SEED_MAX))
            g = int(bins[self.net.index("G")]) + 1 if "G" in self.net.initial.labels else 0
            a = int(bins[self.net.index("A")]) + 1 if "A" in self.net.initial.labels else 0
            draw.update({"mitll.G": g, "mitll.A": a, "mitll.altitude_ft": alt_int_m / FT_TO_M,
                         "mitll.airspeed_kt": speed / KT_TO_MPS,
                         "mitll.hdot_ft_min": float(track["hdot_ft_min"][0]), "mitll.tries": tries})
            return PairedSample(index, f"{self.name}-{index:05d}", draw, log_w, 0.0, card_seed,
                                track, tries)
        raise CardError(self.source, "", f"no draw of {MAX_TRIES} fits the cards (platform "
                                         f"{self.platform} {lo:g}-{hi:g} m/s, ownship "
                                         f"{self.altitude_m[0]:g}-{self.altitude_m[1]:g} m)")

    def draw_samples(self, n: int, seed: int, proposal: bool = False) -> list[PairedSample]:
        """Draws 0 .. n-1 (weighted and self-normalised with ``proposal``: see the module docstring).

        A weighted draw's log_target is its raw log weight, its log_proposal the log of the mean
        raw weight of the n draws, so that ``weight`` is the normalised one.
        """
        samples = [self.draw_one(i, seed, proposal) for i in range(n)]
        if not proposal or not samples:
            return samples
        raw = np.array([s.log_target for s in samples])
        log_mean = float(np.logaddexp.reduce(raw) - math.log(raw.size))
        return [dataclasses.replace(s, log_proposal=log_mean) for s in samples]


@dataclass(frozen=True)
class _Named:
    name: str


def tracks_csv(samples: Sequence[PairedSample]) -> str:
    """The intruders' 1 Hz tracks of paired samples as CSV (card_id first)."""
    cols = ("t_s", "airspeed_kt", "vdot_kt_s", "hdot_ft_min", "psidot_deg_s", "altitude_ft",
            "heading_deg")
    lines = ["card_id," + ",".join(cols)]
    for s in samples:
        for k in range(len(s.track["t_s"])):
            lines.append(s.card_id + "," + ",".join(repr(float(s.track[c][k])) for c in cols))
    return "\n".join(lines) + "\n"


def load_paired_model(path: str | Path, pairing: str, platform: str,
                      overrides: Sequence[str] = ()) -> PairedModel:
    """An MIT LL file paired with the encounter model ``pairing``; the cards' intruder is ``platform``."""
    if platform not in PLATFORM_SPEEDS_MPS:
        raise CardError(f"--mitll-platform {platform}", "intruder.platform",
                        "allowed: " + ", ".join(PLATFORM_SPEEDS_MPS))
    net = read_bayes_net(path)
    model = load_model(pairing, overrides)
    alt = model.variable("ownship.altitude_m").marginal({})
    if "vertical_miss_m" not in {v.name for v in model.variables}:
        raise CardError(model.source, "variable", "a pairing model needs vertical_miss_m")
    # the network describes the intruder's own motion (its vertical rates and turns are in
    # tracks.csv): the pairing's vertical rate and manoeuvre are left out
    own_motion = ("vertical_rate_mps", "manoeuvre", *MANOEUVRE_PARAMETERS)
    model = dataclasses.replace(model, fixed=tuple((k, v) for k, v in model.fixed
                                                   if k not in ("intruder.speed_mps",
                                                                "ownship.altitude_m")),
                                variables=tuple(v for v in model.variables if v.name not in own_motion))
    return PairedModel(net, model, platform, PLATFORM_SPEEDS_MPS[platform], (alt.low, alt.high))
