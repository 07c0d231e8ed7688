"""Falsification: directed search for failures of a policy with the cross-entropy method.

``visafe-sim falsify CARD_OR_MODEL --budget N --out DIR`` searches the randomised parameters
of a card (its ``[randomise]`` ranges: the search space and the target density) or an
encounter model (:mod:`encounters.campaign.encounter_model`; its continuous and categorical
variables) for runs where the policy fails: an NMAC (default), a loss of separation
(``--failure los``) or an infeasible safety filter (``--failure infeasible``).

Cross-entropy method (Rubinstein; on numpy): generation g draws ``--population`` encounters
from a sampling density, flies them through the batch engine (one batch directory per
generation under ``DIR/gen-NNN``, local or Ray; finished runs are kept, and the same command
continues an interrupted search: every draw is a function of the seed and the results before
it; a larger ``--budget`` extends a finished search with more generations, the same as a
search started with it, when the earlier budget was a whole number of generations), and
refits the density to the generation's elites:

- generation 0 draws from the target itself (the card's distributions or the model);
- the sampling density of a continuous variable is a normal truncated to the target's support
  (per category when the variable depends on one), of a categorical variable its category
  probabilities (at least :data:`MIN_CATEGORY_P` each, so none is lost);
- elites (``--elites``, :func:`select_elites`), ``n = elite_fraction x population`` runs:
  ``archive`` (default): the n runs of lowest failure score (:func:`failure_score`: at most 1
  is a failure, lower is deeper) among *every* run of the search so far, so a lucky generation
  (the policy's failures are random where the perception is: the same encounter fails under one
  seed and not another) neither drags the density away nor is forgotten; ``generation`` (the
  rule before): while the last generation has fewer than n failures its n runs of lowest score,
  once it has more its failures of highest *target* density (towards the most likely failure;
  with a uniform box they tie and the first found are taken);
- refit: the mean of the elites (not smoothed) and their standard deviation smoothed,
  sd = b sd_elites + (1 - b) sd_old with b = :data:`STD_SMOOTHING`, and kept above
  :data:`MIN_STD_FRACTION` of the support (a standard deviation that collapses as fast as the
  elites' stalls the search: measured on the falsification tests' card, 6 seeds), category
  probabilities smoothed with :data:`CATEGORY_SMOOTHING`.

``--method mc`` draws every generation from the target (plain Monte Carlo through the same
code), the baseline the search is measured against.

Results (``DIR``): ``runs.csv`` (every run: generation, card, values, target log density,
score, failure, outcome), ``failures/`` (every failing card, replayable with ``visafe-sim run``
and the policy), ``summary.json`` (runs to the first failure, failures per 1,000 runs, the
most likely failure, which parameters matter) and ``report.html``.

Which parameters matter (:func:`parameter_influence`): for each variable, the Kolmogorov-Smirnov
distance between the failures' values and the target distribution (0: failures spread like
the target, the parameter does not matter; near 1: failures confined to a small part of its
range) and the failures' range; for a categorical variable the total variation distance.

A card's normal distributions are clipped to [low, high] when a card is flown; the search
treats them as truncated (the point masses at the bounds are left out of the density).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import shutil
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from encounters.campaign.encounter_model import (
    EncounterModel,
    Marginal,
    Variable,
    card_toml,
    load_model,
    resolve_model_path,
    validate_card,
)
from encounters.core.cards import SEED_MAX, load_card, merge_overrides, resolve_card_path
from encounters.core.errors import CardError, VisafeSimError

FAILURES = ("nmac", "los", "infeasible")
METHODS = ("ce", "mc")
ELITE_RULES = ("archive", "generation")
STD_SMOOTHING = 0.6
CATEGORY_SMOOTHING = 0.7
MIN_STD_FRACTION = 0.03
MIN_CATEGORY_P = 0.02
SPEC_FILE = "falsify.json"
SUMMARY_FILE = "summary.json"
RUNS_FILE = "runs.csv"
FAILURES_DIR = "failures"


@dataclass(frozen=True)
class FalsifySpec:
    """What a search runs (stored in ``DIR/falsify.json``; continuing needs the same).

    target: the card or model argument; overrides: ``--set`` on it; budget: runs in all;
    population: runs per generation; elite_fraction: of a generation; policy: nominal or
    visafe; failure: one of :data:`FAILURES`; method: one of :data:`METHODS`; seed: of the draws;
    elites: the elite rule, one of :data:`ELITE_RULES` (see the module docstring).
    """

    target: str
    budget: int
    population: int = 50
    elite_fraction: float = 0.2
    policy: str = "visafe"
    failure: str = "nmac"
    method: str = "ce"
    seed: int = 0
    overrides: tuple[str, ...] = ()
    elites: str = "archive"

    def __post_init__(self) -> None:
        """Refuse a search that cannot run, before anything is written."""
        if self.failure not in FAILURES:
            raise VisafeSimError(f"--failure {self.failure!r}: allowed: {', '.join(FAILURES)}")
        if self.method not in METHODS:
            raise VisafeSimError(f"--method {self.method!r}: allowed: {', '.join(METHODS)}")
        if self.elites not in ELITE_RULES:
            raise VisafeSimError(f"--elites {self.elites!r}: allowed: {', '.join(ELITE_RULES)}")
        if self.policy not in ("nominal", "visafe"):
            raise VisafeSimError(f"--policy {self.policy!r}: allowed: nominal, visafe")
        if isinstance(self.budget, bool) or not 1 <= self.budget <= 1_000_000:
            raise VisafeSimError(f"--budget {self.budget}: allowed 1 .. 1000000")
        if isinstance(self.population, bool) or not 4 <= self.population <= 100_000:
            raise VisafeSimError(f"--population {self.population}: allowed 4 .. 100000")
        if not 0.0 < self.elite_fraction < 1.0:
            raise VisafeSimError(f"--elite-fraction {self.elite_fraction}: allowed (0, 1)")
        if not 0 <= self.seed <= SEED_MAX:
            raise VisafeSimError(f"--seed {self.seed}: allowed 0 .. {SEED_MAX}")


def model_of_card(card_ref: str, overrides: Sequence[str] = ()) -> EncounterModel:
    """The search space of a card: its ``[randomise]`` distributions as model variables.

    The rest of the card (validated by the card loader) is the fixed part of every draw.
    """
    card = load_card(card_ref, list(overrides))
    if not card.randomise:
        raise CardError(card.source, "randomise", "the card randomises nothing, so there is "
                                                  "nothing to search; give a card with "
                                                  "[randomise] ranges or a model")
    path = resolve_card_path(card_ref)
    data = merge_overrides(tomllib.loads(path.read_text(encoding="utf-8-sig")), list(overrides))
    fixed = {k: v for k, v in data.items() if k not in ("id", "seed", "runs", "randomise", "expect")}
    variables = []
    for key, dist in card.randomise:
        if dist.distribution == "uniform":
            m = Marginal("uniform", low=dist.low, high=dist.high)
        else:
            m = Marginal("normal", low=dist.low, high=dist.high, mean=dist.mean, std=dist.std)
        variables.append(Variable(key, "", (("", m),), (("", m),),
                                  f"the card's [randomise] {key}"))
    return EncounterModel(card.id[:50], card.title, (card.source,), "the card's NMAC volume",
                          fixed, tuple(variables), card.source)


def load_search_space(target: str, overrides: Sequence[str] = ()) -> EncounterModel:
    """A card (file or built-in id) or a model (file or shipped name) as a search space."""
    try:
        path = resolve_model_path(target)
        text = path.read_text(encoding="utf-8-sig")
        is_model = "[[variable]]" in text or path.parent.name == "encounter_models"
    except CardError:
        is_model = False
    if is_model:
        return load_model(target, overrides)
    return model_of_card(target, overrides)


def failure_score(result: Any, failure: str) -> tuple[float, bool]:
    """(score, failed) of one run's result: score <= 1 for a failure, lower = deeper.

    nmac: max(horizontal separation minimum / NMAC radius, |vertical separation at that
    CPA| / NMAC half-height); los: separation minimum / d_thr; infeasible: 1 / (1 + steps
    that needed slack) for a failure, else 1 + separation minimum / d_thr.
    """
    if failure == "nmac":
        score = max(result.separation_min_m / result.nmac_horizontal_m,
                    abs(result.vertical_separation_at_cpa_m) / result.nmac_vertical_m)
        failed = bool(result.nmac)
    elif failure == "los":
        score = result.separation_min_m / result.d_thr_m
        failed = bool(result.loss_of_separation)
    else:
        failed = result.qp_infeasible_steps > 0
        score = 1.0 / (1.0 + result.qp_infeasible_steps) if failed else \
            1.0 + result.separation_min_m / result.d_thr_m
    if failed:
        score = min(score, 1.0)
    elif score <= 1.0:
        score = math.nextafter(1.0, 2.0)
    return float(score), failed


@dataclass(frozen=True)
class SamplingDensity:
    """The cross-entropy method's sampling density (generation 0 uses the target instead).

    normals: (variable, category) -> (mean, std) of a normal truncated to the target's support
    (units of the variable); categories: categorical variable -> its probabilities.
    """

    normals: Mapping[tuple[str, str], tuple[float, float]]
    categories: Mapping[str, tuple[float, ...]]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form."""
        return {"normals": {f"{k[0]}|{k[1]}": list(v) for k, v in self.normals.items()},
                "categories": {k: list(v) for k, v in self.categories.items()}}


def _initial_density(model: EncounterModel) -> SamplingDensity:
    normals: dict[tuple[str, str], tuple[float, float]] = {}
    cats: dict[str, tuple[float, ...]] = {}
    for v in model.variables:
        for c, m in v.marginals:
            if m.kind == "categorical":
                cats[v.name] = m.weights
            elif m.kind == "uniform":
                normals[(v.name, c)] = ((m.low + m.high) / 2, (m.high - m.low) / math.sqrt(12.0))
            else:
                normals[(v.name, c)] = (m.mean, m.std)
    return SamplingDensity(normals, cats)


def draw_from(model: EncounterModel, density: SamplingDensity | None,
              rng: np.random.Generator) -> dict[str, float | str]:
    """One draw from the CE density (the target when ``density`` is None)."""
    if density is None:
        return model.draw(rng)
    fixed = dict(model.fixed)
    out: dict[str, float | str] = {}
    for v in model.variables:
        if v.name in fixed:
            out[v.name] = fixed[v.name]
            continue
        m = v.marginal(out)
        if m.kind == "categorical":
            out[v.name] = Marginal("categorical", values=m.values,
                                   weights=density.categories[v.name]).draw(rng)
        else:
            cat = str(out[v.given]) if v.given else ""
            mu, sd = density.normals[(v.name, cat)]
            out[v.name] = Marginal("normal", low=m.low, high=m.high, mean=mu, std=sd).draw(rng)
    return out


def sampling_log_density(model: EncounterModel, density: SamplingDensity | None,
                         draw: Mapping[str, float | str]) -> float:
    """Log density of ``draw`` under the density :func:`draw_from` drew it from (fixed ones out)."""
    if density is None:
        return model.log_density(draw)
    fixed = dict(model.fixed)
    total = 0.0
    for v in model.variables:
        if v.name in fixed:
            continue
        m = v.marginal(draw)
        if m.kind == "categorical":
            total += Marginal("categorical", values=m.values,
                              weights=density.categories[v.name]).log_pdf(draw[v.name])
        else:
            mu, sd = density.normals[(v.name, str(draw[v.given]) if v.given else "")]
            total += Marginal("normal", low=m.low, high=m.high, mean=mu, std=sd).log_pdf(draw[v.name])
    return total


def density_from_dict(data: Mapping[str, Any] | None) -> SamplingDensity | None:
    """The inverse of :meth:`SamplingDensity.to_dict` (None stays None: the target)."""
    if data is None:
        return None
    normals = {tuple(k.split("|", 1)): (float(v[0]), float(v[1])) for k, v in data["normals"].items()}
    return SamplingDensity(normals,  # type: ignore[arg-type]
                           {k: tuple(float(x) for x in v) for k, v in data["categories"].items()})


def target_failure_rate(model: EncounterModel, method: str,
                        densities: Sequence[Mapping[str, Any] | None],
                        runs: Sequence[tuple[int, Mapping[str, float | str], bool | None, float]]
                        ) -> tuple[float, float, int]:
    """The failure probability under the target from a search's own runs: (P, SE, runs judged).

    ``runs``: (generation, draw, failed or None for an error, log target density); ``densities``:
    per generation, :meth:`SamplingDensity.to_dict` or None (the target). Each failure is
    weighted by target / the density it was drawn from; every generation's density is fixed
    before its draws, so each weighted run is unbiased for P (adaptive importance sampling);
    the standard error treats the runs as independent. For a Monte Carlo search (``method``
    "mc") every weight is 1 and P is the plain failure fraction.
    """
    terms = []
    for generation, draw, failed, log_target in runs:
        if failed is None:
            continue
        if not failed:
            terms.append(0.0)
            continue
        density = None if method == "mc" else density_from_dict(densities[generation])
        terms.append(math.exp(log_target - sampling_log_density(model, density, draw)))
    x = np.array(terms)
    if x.size < 2:
        return (float(x.mean()) if x.size else math.nan), math.nan, int(x.size)
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size)), int(x.size)


def search_runs_from_csv(model: EncounterModel, text: str
                         ) -> list[tuple[int, dict[str, float | str], bool | None, float]]:
    """``runs.csv`` of a search as :func:`target_failure_rate`'s ``runs``."""
    out = []
    for row in csv.DictReader(io.StringIO(text)):
        draw = {v.name: row[v.name] if v.categorical else float(row[v.name]) for v in model.variables}
        failed = None if row["failed"] == "" else row["failed"] == "1"
        out.append((int(row["generation"]), draw, failed, float(row["log_target"])))
    return out


def refit(model: EncounterModel, old: SamplingDensity, elites: Sequence[Mapping[str, float | str]]
          ) -> SamplingDensity:
    """The smoothed CE update of ``old`` to the elites' values (see the module docstring)."""
    normals = dict(old.normals)
    cats = dict(old.categories)
    for v in model.variables:
        if v.name in dict(model.fixed):
            continue
        if v.categorical:
            m = v.marginals[0][1]
            freq = np.array([sum(1 for e in elites if e[v.name] == c) for c in m.values], float)
            if freq.sum() == 0:
                continue
            p = CATEGORY_SMOOTHING * freq / freq.sum() + \
                (1 - CATEGORY_SMOOTHING) * np.asarray(old.categories[v.name])
            p = np.where(np.asarray(m.weights) > 0, np.maximum(p, MIN_CATEGORY_P), 0.0)
            cats[v.name] = tuple(float(x) for x in p / p.sum())
            continue
        for c, m in v.marginals:
            xs = np.array([float(e[v.name]) for e in elites if not v.given or e[v.given] == c])
            if xs.size < 2:
                continue
            sd0 = old.normals[(v.name, c)][1]
            mu = float(xs.mean())
            sd = STD_SMOOTHING * float(xs.std()) + (1 - STD_SMOOTHING) * sd0
            normals[(v.name, c)] = (mu, max(sd, MIN_STD_FRACTION * (m.high - m.low)))
    return SamplingDensity(normals, cats)


@dataclass(frozen=True)
class SearchRun:
    """One flown encounter of a search.

    generation, card_id, path (its card file), draw (variable -> value), log_target (log
    density under the target), score and failed (:func:`failure_score`; None for an error
    run), outcome (the result's, or "ERROR"), result (the EncounterResult or None).
    """

    generation: int
    card_id: str
    path: Path
    draw: Mapping[str, float | str]
    log_target: float
    score: float | None
    failed: bool | None
    outcome: str
    result: Any


@dataclass(frozen=True)
class SearchResult:
    """A finished search: its runs in order, the densities per generation and counts."""

    spec: FalsifySpec
    model: EncounterModel
    runs: tuple[SearchRun, ...]
    densities: tuple[dict[str, Any] | None, ...]

    @property
    def failures(self) -> list[SearchRun]:
        """The failing runs, in the order flown."""
        return [r for r in self.runs if r.failed]

    @property
    def runs_to_first_failure(self) -> int | None:
        """1-based count of runs up to and including the first failure (None: none found)."""
        for i, r in enumerate(self.runs):
            if r.failed:
                return i + 1
        return None

    @property
    def failures_per_1000(self) -> float:
        """Failures per 1,000 judged runs (error runs left out)."""
        judged = [r for r in self.runs if r.failed is not None]
        return 1000.0 * len(self.failures) / len(judged) if judged else math.nan

    @property
    def most_likely_failure(self) -> SearchRun | None:
        """The failure of highest target density (None when none was found).

        Ties (every failure of a uniform box has the same density) go to the first found.
        """
        fails = self.failures
        return max(fails, key=lambda r: r.log_target) if fails else None


def select_elites(rule: str, generation: Sequence[SearchRun], flown: Sequence[SearchRun],
                  n_elite: int) -> list[SearchRun]:
    """The runs the density is refitted to (error runs never are).

    ``generation``: the last generation's runs; ``flown``: every run of the search so far
    (the last generation's included). ``archive``: the ``n_elite`` judged runs of ``flown``
    of lowest score (ties: the first flown); ``generation``: see the module docstring.
    """
    if rule == "archive":
        judged = [r for r in flown if r.failed is not None]
        return sorted(judged, key=lambda r: r.score)[:n_elite]  # type: ignore[arg-type, return-value]
    fails = [r for r in generation if r.failed]
    if len(fails) >= n_elite:
        return sorted(fails, key=lambda r: -r.log_target)[:n_elite]
    judged = [r for r in generation if r.failed is not None]
    return sorted(judged, key=lambda r: r.score)[:n_elite]  # type: ignore[arg-type, return-value]


def _gen_dir(out_dir: Path, g: int) -> Path:
    return out_dir / f"gen-{g:03d}"


def run_search(spec: FalsifySpec, out_dir: Path, *, workers: int = 1, engine: str = "local",
               ray_address: str | None = None, run_fn: str | Callable[..., Any] | None = None,
               progress: bool = False, echo: Callable[[str], None] | None = None) -> SearchResult:
    """Run (or continue) a search into ``out_dir``; see the module docstring."""
    from encounters.campaign.batch import (
        DEFAULT_RUN_FUNCTION,
        BatchSpec,
        check_engine,
        run_batch,
    )
    from encounters.campaign.store import ResultStore
    from encounters.core.output_paths import check_output_dir

    say = echo or (lambda text: None)
    check_output_dir(out_dir)
    model = load_search_space(spec.target, spec.overrides)
    # refused before anything is written
    check_engine(engine, workers, run_fn or DEFAULT_RUN_FUNCTION)
    stored_path = out_dir / SPEC_FILE
    spec_json = dataclasses.asdict(spec)
    spec_json["overrides"] = list(spec.overrides)
    if stored_path.exists():
        stored = json.loads(stored_path.read_text(encoding="utf-8"))
        stored.setdefault("elites", "generation")  # searches stored before the option had it
        # only --budget may change; a Monte Carlo search has no elites
        free = {"budget", "elites"} if spec.method == "mc" else {"budget"}
        differ = sorted(k for k in spec_json if k not in free and stored.get(k) != spec_json[k])
        if differ:
            raise VisafeSimError(f"--out {out_dir}: holds a search started with {differ[0]} = "
                                 f"{stored.get(differ[0])!r}, not {spec_json[differ[0]]!r}; "
                                 "repeat its arguments to continue it (only --budget may "
                                 "change) or choose another --out")
        if stored.get("budget") != spec.budget:  # a longer (or shorter) run of the same search
            stored_path.write_text(json.dumps(spec_json, indent=2) + "\n", encoding="utf-8")
    else:
        if out_dir.exists() and any(out_dir.iterdir()):
            raise VisafeSimError(f"--out {out_dir}: exists and is not empty; choose another --out")
        out_dir.mkdir(parents=True, exist_ok=True)
        stored_path.write_text(json.dumps(spec_json, indent=2) + "\n", encoding="utf-8")
    generations = math.ceil(spec.budget / spec.population)
    n_elite = max(2, int(round(spec.elite_fraction * spec.population)))
    density: SamplingDensity | None = None
    runs: list[SearchRun] = []
    densities: list[dict[str, Any] | None] = []
    for g in range(generations):
        size = min(spec.population, spec.budget - g * spec.population)
        gen_dir = _gen_dir(out_dir, g)
        cards_dir = gen_dir / "cards"
        cards_dir.mkdir(parents=True, exist_ok=True)
        gen_runs: list[tuple[str, Path, dict[str, float | str], float]] = []
        for i in range(size):
            rng = np.random.Generator(np.random.PCG64(
                np.random.SeedSequence(spec.seed, spawn_key=(g, i))))
            draw = draw_from(model, density if spec.method == "ce" else None, rng)
            card_seed = int(rng.integers(0, SEED_MAX))
            card_id = f"{model.name[:40]}-g{g:03d}-{i:04d}"
            data = model.card_mapping(draw, card_id, card_seed)
            if validate_card(data, model.source) is None:
                raise VisafeSimError(f"{model.source}: its cards name an intruder platform this "
                                     "build does not register; they cannot fly")
            path = cards_dir / f"{card_id}.toml"
            text = card_toml(data, f"Falsification of {spec.target}, generation {g}, draw {i}.")
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                tmp = path.with_name(f".{path.name}.tmp")
                tmp.write_text(text, encoding="utf-8")
                os.replace(tmp, path)
            gen_runs.append((card_id, path, draw, model.log_density(draw)))
        bspec = BatchSpec(cards=tuple(str(p) for _, p, _, _ in gen_runs), runs=1,
                          policies=(spec.policy,), keep_logs=0)
        run_batch(bspec, gen_dir / "runs", workers=workers, engine=engine,
                  ray_address=ray_address, resume=True, run_fn=run_fn or DEFAULT_RUN_FUNCTION,
                  progress=progress, echo=lambda _text: None)
        with ResultStore.in_dir(gen_dir / "runs") as store:
            by_id = {rec.key.scenario: rec for rec in store.records()}
        this: list[SearchRun] = []
        for card_id, path, draw, lp in gen_runs:
            rec = by_id.get(card_id)
            if rec is None or rec.status != "ok" or rec.result is None:
                this.append(SearchRun(g, card_id, path, draw, lp, None, None, "ERROR", None))
                continue
            score, failed = failure_score(rec.result, spec.failure)
            this.append(SearchRun(g, card_id, path, draw, lp, score, failed,
                                  rec.result.outcome.value, rec.result))
        runs.extend(this)
        densities.append(None if density is None else density.to_dict())
        fails = [r for r in this if r.failed]
        say(f"falsify: generation {g}: {len(this)} runs, {len(fails)} failures "
            f"({len(runs)} runs, {sum(1 for r in runs if r.failed)} failures so far)")
        judged = [r for r in this if r.failed is not None]
        if spec.method == "ce" and judged:
            elites = select_elites(spec.elites, this, runs, n_elite)
            density = refit(model, density or _initial_density(model), [e.draw for e in elites])
    result = SearchResult(spec, model, tuple(runs), tuple(densities))
    write_results(result, out_dir)
    return result


# ---------------------------------------------------------------------------------------------
# Analysis and outputs


def _cdf(m: Marginal, x: np.ndarray) -> np.ndarray:
    if m.kind == "uniform":
        return np.clip((x - m.low) / (m.high - m.low), 0.0, 1.0)
    from scipy.stats import norm

    lo, hi = norm.cdf((m.low - m.mean) / m.std), norm.cdf((m.high - m.mean) / m.std)
    return np.clip((norm.cdf((x - m.mean) / m.std) - lo) / (hi - lo), 0.0, 1.0)


def parameter_influence(result: SearchResult) -> list[dict[str, Any]]:
    """Which parameters matter, most first (see the module docstring); empty without failures.

    Conditional variables are judged against the target mixture over their categories.
    """
    fails = result.failures
    if not fails:
        return []
    out = []
    fixed = dict(result.model.fixed)
    for v in result.model.variables:
        if v.name in fixed:
            continue
        if v.categorical:
            m = v.marginals[0][1]
            freq = np.array([sum(1 for r in fails if r.draw[v.name] == c) for c in m.values], float)
            tv = 0.5 * float(np.abs(freq / freq.sum() - np.asarray(m.weights)).sum())
            out.append({"variable": v.name, "kind": "categorical", "distance": tv,
                        "failures": {c: int(f) for c, f in zip(m.values, freq, strict=True)}})
            continue
        xs = np.sort(np.array([float(r.draw[v.name]) for r in fails]))
        if v.given:
            given = result.model.variable(v.given).marginals[0][1]
            probs = dict(zip(given.values, given.weights, strict=True))
            cdf = sum(probs[c] * _cdf(m, xs) for c, m in v.marginals)
        else:
            cdf = _cdf(v.marginals[0][1], xs)
        n = xs.size
        ks = float(np.max(np.maximum(np.arange(1, n + 1) / n - cdf, cdf - np.arange(n) / n)))
        out.append({"variable": v.name, "kind": "continuous", "distance": ks,
                    "failure_min": float(xs[0]), "failure_max": float(xs[-1]),
                    "failure_mean": float(xs.mean())})
    return sorted(out, key=lambda d: -d["distance"])


def summary_of(result: SearchResult) -> dict[str, Any]:
    """The search's summary (what ``summary.json`` holds)."""
    best = result.most_likely_failure
    errors = sum(1 for r in result.runs if r.failed is None)
    return {
        "spec": {**dataclasses.asdict(result.spec), "overrides": list(result.spec.overrides)},
        "model": {"name": result.model.name, "source": result.model.source},
        "runs": len(result.runs), "errors": errors, "failures": len(result.failures),
        "runs_to_first_failure": result.runs_to_first_failure,
        "failures_per_1000": result.failures_per_1000,
        "most_likely_failure": None if best is None else {
            "card_id": best.card_id, "card": str(Path(FAILURES_DIR) / best.path.name),
            "log_target_density": best.log_target, "outcome": best.outcome,
            "score": best.score, "separation_min_m": best.result.separation_min_m,
            "values": dict(best.draw)},
        "parameter_influence": parameter_influence(result),
        "densities": list(result.densities),
    }


def runs_csv(result: SearchResult) -> str:
    """Every run of the search as CSV."""
    names = [v.name for v in result.model.variables]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["generation", "card_id", *names, "log_target", "score", "failed", "outcome",
                "separation_min_m"])
    for r in result.runs:
        w.writerow([r.generation, r.card_id, *(r.draw[n] for n in names), repr(r.log_target),
                    "" if r.score is None else repr(r.score), "" if r.failed is None else int(r.failed),
                    r.outcome, "" if r.result is None else repr(r.result.separation_min_m)])
    return buf.getvalue()


def write_results(result: SearchResult, out_dir: Path) -> None:
    """Write ``runs.csv``, ``failures/`` and ``summary.json`` (each replaced whole)."""
    for name, text in ((RUNS_FILE, runs_csv(result)),
                       (SUMMARY_FILE, json.dumps(summary_of(result), indent=2) + "\n")):
        tmp = out_dir / f".{name}.tmp"
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, out_dir / name)
    tmp_dir = out_dir / f".{FAILURES_DIR}.tmp"
    if tmp_dir.exists():
        shutil.rmtree(tmp_dir)
    tmp_dir.mkdir()
    for r in result.failures:
        shutil.copyfile(r.path, tmp_dir / r.path.name)
    final = out_dir / FAILURES_DIR
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp_dir, final)


def format_summary(result: SearchResult) -> str:
    """A few lines for the terminal."""
    s = summary_of(result)
    lines = [f"falsify: {s['runs']} runs ({s['errors']} errors), {s['failures']} failures "
             f"({result.spec.failure}, policy {result.spec.policy}, method {result.spec.method}); "
             f"runs to the first failure: {s['runs_to_first_failure'] or 'none found'}; "
             f"failures per 1,000 runs: {s['failures_per_1000']:.1f}"]
    best = s["most_likely_failure"]
    if best:
        values = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in best["values"].items())
        lines.append(f"most likely failure: {best['card']} (log density {best['log_target_density']:.3f}, "
                     f"{best['outcome']}, separation {best['separation_min_m']:.1f} m): {values}")
    for d in s["parameter_influence"]:
        extra = f" failures in [{d['failure_min']:.4g}, {d['failure_max']:.4g}]" \
            if d["kind"] == "continuous" else f" failures {d['failures']}"
        lines.append(f"  {d['variable']:<30} distance from the target {d['distance']:.2f};{extra}")
    return "\n".join(lines)
