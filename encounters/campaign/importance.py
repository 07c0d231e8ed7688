"""Importance-sampled risk under an encounter model: draws, cards, weights and estimates.

``visafe-sim sample MODEL --n N --out DIR`` draws N encounters of a model
(:mod:`encounters.campaign.encounter_model`), from the model itself (plain Monte Carlo) or,
with ``--proposal``, from its proposal (small miss distances, high closure). Each draw is a
card (``DIR/cards/<model>-<index>.toml``, one run, its own seed) and a row of
``DIR/samples.csv`` with the drawn values, the log densities under target and proposal and
the importance weight w = p_target / p_proposal (1 for plain Monte Carlo). With ``--run`` the
cards fly through the batch engine into ``DIR/runs`` (resumable) and the weighted estimates
are printed and written to ``DIR/estimates.json``.

Estimators (n runs i with weights w_i and failure indicators I_i):

- P = (1/n) sum w_i I_i, unbiased under the target because the densities are normalised
  (truncated normals, uniforms and categorical weights, each exact);
- its 95 % interval: with unit weights (plain Monte Carlo) the Clopper-Pearson interval of the
  count, as the campaign tables print; otherwise P +- 1.96 s / sqrt(n) with s the sample
  standard deviation of w_i I_i (normal approximation). With no failure among the runs the
  weighted interval is not defined and is reported as None: nothing is claimed;
- risk ratio R = sum w_i I_visafe,i / sum w_i I_nominal,i over the runs flown with both
  policies (paired by card: the same encounter and seed), interval by the delta method,
  R +- 1.96 sqrt(sum (w_i I_v,i - R w_i I_n,i)^2) / sum w_i I_n,i; None without a nominal
  failure;
- effective sample size ESS = (sum w_i)^2 / sum w_i^2 (n for plain Monte Carlo).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from encounters.campaign.encounter_model import EncounterModel, card_toml, validate_card
from encounters.campaign.tables import clopper_pearson
from encounters.core.cards import SEED_MAX
from encounters.core.errors import VisafeSimError

Z95 = 1.959963984540054
CARDS_DIR = "cards"
RUNS_DIR = "runs"
SAMPLES_FILE = "samples.csv"
SAMPLE_META = "sample.json"
ESTIMATES_FILE = "estimates.json"
TRACKS_FILE = "tracks.csv"


@dataclass(frozen=True)
class Sample:
    """One drawn encounter.

    index: draw number; card_id: its card's id; draw: variable -> value (units of the
    variable); log_target, log_proposal: log densities of the draw; seed: the card's seed.
    """

    index: int
    card_id: str
    draw: Mapping[str, float | str]
    log_target: float
    log_proposal: float
    seed: int

    @property
    def weight(self) -> float:
        """Importance weight p_target / p_proposal (1 when drawn from the target)."""
        return math.exp(self.log_target - self.log_proposal)


def draw_samples(model: EncounterModel, n: int, seed: int, proposal: bool = False,
                 start: int = 0) -> list[Sample]:
    """Draws ``start .. start + n - 1``; draw i uses ``SeedSequence(seed, spawn_key=(i,))``.

    So a draw does not depend on how many are drawn, and a card's seed is drawn with it.
    Continuous values are rounded (:meth:`EncounterModel.rounded`) before their densities are
    taken, so that the card, ``samples.csv`` and the weight describe the same encounter.
    """
    out = []
    for i in range(start, start + n):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(i,))))
        draw = model.rounded(model.draw(rng, proposal=proposal))
        card_seed = int(rng.integers(0, SEED_MAX))
        lp = model.log_density(draw)
        lq = model.log_density(draw, proposal=True) if proposal else lp
        out.append(Sample(i, f"{model.name}-{i:05d}", draw, lp, lq, card_seed))
    return out


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def samples_csv(samples: Sequence[Sample], names: Sequence[str]) -> str:
    """The samples as CSV: index, card_id, seed, every variable, log densities, weight."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index", "card_id", "seed", *names, "log_target", "log_proposal", "weight"])
    for s in samples:
        w.writerow([s.index, s.card_id, s.seed, *(s.draw[n] for n in names),
                    repr(s.log_target), repr(s.log_proposal), repr(s.weight)])
    return buf.getvalue()


def read_samples(out_dir: Path) -> list[Sample]:
    """The samples of ``out_dir/samples.csv`` (values that read as numbers become floats)."""
    def value(text: str) -> float | str:
        try:
            return float(text)
        except ValueError:
            return text

    with (out_dir / SAMPLES_FILE).open(encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    fixed = {"index", "card_id", "seed", "log_target", "log_proposal", "weight"}
    return [Sample(int(r["index"]), r["card_id"], {k: value(v) for k, v in r.items() if k not in fixed},
                   float(r["log_target"]), float(r["log_proposal"]), int(r["seed"])) for r in rows]


def write_samples(model: EncounterModel, samples: Sequence[Sample], out_dir: Path,
                  meta: Mapping[str, Any]) -> tuple[list[Path], int]:
    """Write the cards, ``samples.csv`` and ``sample.json`` into ``out_dir``.

    The cards are written into a hidden folder and renamed into place at the end, so an
    interruption leaves no half set. A directory that already holds samples is reused only
    when it was written by the same command (``meta``), else refused. Returns the card paths
    and how many could not be validated because their platform is not registered yet.
    """
    meta_path = out_dir / SAMPLE_META
    cards_dir = out_dir / CARDS_DIR
    if meta_path.exists():
        stored = json.loads(meta_path.read_text(encoding="utf-8"))
        if stored.get("args") != meta.get("args"):
            raise VisafeSimError(f"--out {out_dir}: holds samples drawn with other arguments "
                                 f"({stored.get('args')}); choose another --out")
        paths = [cards_dir / f"{s.card_id}.toml" for s in samples]
        return paths, int(stored.get("unvalidated", 0))
    if cards_dir.exists():
        raise VisafeSimError(f"--out {out_dir}: already has a {CARDS_DIR}/ folder; choose another --out")
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".{CARDS_DIR}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    unvalidated = 0
    header = (f"Drawn from encounter model {model.name} ({model.source}), draw {{i}}.\n"
              f"Weight p_target/p_proposal = {{w}}.")
    for s in samples:
        data = model.card_mapping(s.draw, s.card_id, s.seed)
        if validate_card(data, model.source) is None:
            unvalidated += 1
        text = card_toml(data, header.format(i=s.index, w=repr(s.weight)))
        (tmp / f"{s.card_id}.toml").write_text(text, encoding="utf-8")
    names = [v.name for v in model.variables]
    _atomic_write(out_dir / SAMPLES_FILE, samples_csv(samples, names))
    if samples and hasattr(samples[0], "track"):
        from encounters.campaign.mitll import tracks_csv

        _atomic_write(out_dir / TRACKS_FILE, tracks_csv(samples))  # type: ignore[arg-type]
    os.replace(tmp, cards_dir)
    _atomic_write(meta_path, json.dumps({**meta, "unvalidated": unvalidated}, indent=2) + "\n")
    return [cards_dir / f"{s.card_id}.toml" for s in samples], unvalidated


# ---------------------------------------------------------------------------------------------
# Estimates


@dataclass(frozen=True)
class WeightedRate:
    """A weighted probability estimate under the target model.

    estimate: P; low, high: its 95 % interval (None when it cannot be given); std_error: s /
    sqrt(n); failures: runs with the event; runs: n; ess: effective sample size; method:
    "clopper-pearson" (unit weights) or "normal" (weighted).
    """

    estimate: float
    low: float | None
    high: float | None
    std_error: float
    failures: int
    runs: int
    ess: float
    method: str

    def text(self) -> str:
        """``0.0123 [0.0100, 0.0150]`` or ``0 [no interval: no failure observed]``."""
        if self.low is None or self.high is None:
            return f"{self.estimate:.4g} [no interval: {self.failures} failures]"
        return f"{self.estimate:.4g} [{self.low:.4g}, {self.high:.4g}]"


def ess(weights: np.ndarray) -> float:
    """Effective sample size (sum w)^2 / sum w^2 of importance weights (shape (n,))."""
    w = np.asarray(weights, dtype=float)
    return float(w.sum() ** 2 / np.sum(w * w)) if w.size and np.any(w > 0) else 0.0


def weighted_rate(weights: np.ndarray, events: np.ndarray) -> WeightedRate:
    """P(event) under the target from weights (n,) and 0/1 events (n,), see the module docstring."""
    w = np.asarray(weights, dtype=float)
    x = np.asarray(events, dtype=bool)
    n = int(w.size)
    k = int(x.sum())
    if n == 0:
        return WeightedRate(math.nan, None, None, math.nan, 0, 0, 0.0, "none")
    terms = w * x
    est = float(terms.mean())
    se = float(terms.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    if np.allclose(w, 1.0):
        ci = clopper_pearson(k, n)
        return WeightedRate(est, ci.low, ci.high, se, k, n, float(n), "clopper-pearson")
    if k == 0 or not math.isfinite(se):
        return WeightedRate(est, None, None, se, k, n, ess(w), "normal")
    return WeightedRate(est, max(0.0, est - Z95 * se), est + Z95 * se, se, k, n, ess(w), "normal")


@dataclass(frozen=True)
class WeightedRatio:
    """Risk ratio R = P_visafe / P_nominal on paired runs; interval by the delta method (or None)."""

    estimate: float | None
    low: float | None
    high: float | None
    pairs: int


def weighted_risk_ratio(weights: np.ndarray, visafe: np.ndarray, nominal: np.ndarray) -> WeightedRatio:
    """Paired weighted risk ratio (arrays of shape (n,): weights, 0/1 ViSafe and nominal events)."""
    w = np.asarray(weights, dtype=float)
    a = w * np.asarray(visafe, dtype=bool)
    b = w * np.asarray(nominal, dtype=bool)
    if b.sum() <= 0:
        return WeightedRatio(None, None, None, int(w.size))
    r = float(a.sum() / b.sum())
    se = float(math.sqrt(np.sum((a - r * b) ** 2)) / b.sum())
    return WeightedRatio(r, max(0.0, r - Z95 * se), r + Z95 * se, int(w.size))


@dataclass(frozen=True)
class Estimates:
    """Weighted estimates of one sample set's runs.

    rates: policy -> {"nmac": WeightedRate, "loss_of_separation": WeightedRate};
    risk_ratio: paired NMAC risk ratio visafe / nominal (None without both policies);
    errors: runs that ended in an error (left out of every estimate, counted here);
    runs: (policy -> runs used); ess: of the weights of the samples drawn.
    """

    rates: Mapping[str, Mapping[str, WeightedRate]]
    risk_ratio: WeightedRatio | None
    errors: int
    ess: float
    samples: int

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form."""
        def rate(r: WeightedRate) -> dict[str, Any]:
            return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in r.__dict__.items()}

        return {"samples": self.samples, "ess": self.ess, "errors": self.errors,
                "rates": {p: {e: rate(r) for e, r in ev.items()} for p, ev in self.rates.items()},
                "risk_ratio": None if self.risk_ratio is None else dict(self.risk_ratio.__dict__)}


EVENTS = ("nmac", "loss_of_separation")


def estimate(samples: Sequence[Sample], records: Iterable[Any]) -> Estimates:
    """Weighted P(NMAC), P(loss of separation) per policy and the paired risk ratio.

    ``records`` are the store's rows (:class:`~encounters.campaign.store.RunRecord`) of the
    samples' cards (scenario = card id). A sample without an ``ok`` run of a policy is left
    out of that policy's estimate (its errors are counted); the risk ratio uses the samples
    flown ok with both policies.
    """
    by_id = {s.card_id: s for s in samples}
    results: dict[str, dict[str, Any]] = {}
    errors = 0
    for rec in records:
        if rec.key.scenario not in by_id:
            continue
        if rec.status != "ok" or rec.result is None:
            errors += 1
            continue
        results.setdefault(rec.key.policy, {})[rec.key.scenario] = rec.result
    rates: dict[str, dict[str, WeightedRate]] = {}
    for policy, res in sorted(results.items()):
        ids = sorted(res)
        w = np.array([by_id[i].weight for i in ids])
        rates[policy] = {e: weighted_rate(w, np.array([bool(getattr(res[i], e)) for i in ids]))
                         for e in EVENTS}
    ratio = None
    if "nominal" in results and "visafe" in results:
        ids = sorted(set(results["nominal"]) & set(results["visafe"]))
        w = np.array([by_id[i].weight for i in ids])
        ratio = weighted_risk_ratio(w, np.array([results["visafe"][i].nmac for i in ids]),
                                    np.array([results["nominal"][i].nmac for i in ids]))
    return Estimates(rates, ratio, errors, ess(np.array([s.weight for s in samples])), len(samples))


def format_estimates(est: Estimates) -> str:
    """The estimates as a plain-text table."""
    lines = [f"{'policy':<8} {'runs':>5} {'ESS':>8}  {'P(NMAC) [95% CI]':<34} "
             f"{'P(loss of separation) [95% CI]':<34}"]
    for policy, ev in est.rates.items():
        n = ev["nmac"]
        lines.append(f"{policy:<8} {n.runs:>5} {n.ess:>8.1f}  {n.text():<34} "
                     f"{ev['loss_of_separation'].text():<34}")
    if est.risk_ratio is not None:
        r = est.risk_ratio
        text = "undefined (no nominal NMAC)" if r.estimate is None else \
            f"{r.estimate:.4g} [{r.low:.4g}, {r.high:.4g}]"
        lines.append(f"risk ratio P(NMAC|visafe)/P(NMAC|nominal) over {r.pairs} paired runs: {text}")
    if est.errors:
        lines.append(f"{est.errors} run(s) ended in an error and are left out of the estimates")
    return "\n".join(lines)
