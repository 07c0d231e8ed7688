"""CI scenario checks: ``visafe-sim check CARDS... [--runs N] [--junit FILE]``.

Each card's ``[expect]`` block is evaluated on ``--runs`` runs (default: the card's ``runs``) of
the policy ``expect.policy``. Every criterion comes out PASS, FAIL or INCONCLUSIVE (see
:mod:`encounters.criteria`): a criterion passes only on evidence, never on nothing. The
criteria (unset ones are not checked):

=====================  ===========================================================
``min_separation_m``   every run keeps its separation minimum >= the value (the worst
                       run is reported); FAIL when a finite one is below it,
                       INCONCLUSIVE when a run has no finite separation minimum (no
                       tick compared the aircraft) and none is below it
``p_nmac_max``         P(NMAC) <= the value, decided on the exact 95 % Clopper-Pearson
                       interval of NMAC runs / runs: PASS when its upper bound <= the
                       value, FAIL when its lower bound > the value, else INCONCLUSIVE
                       with the runs that would decide it (0 is refused: no number of
                       runs can show P(NMAC) <= 0)
``max_violations``     runs that lost separation (below ``cbf.d_thr_m``) <= the value
``hroc_min_mps``       mean HROC >= the value (HROC < 0 is closing, so -15 means "close no
                       faster than 15 m/s on average"), over the runs that entered the
                       encounter window; INCONCLUSIVE when none did (no closure to judge)
``min_vertical_        the least vertical separation at the closest approach >= the value
separation_m``         (INCONCLUSIVE without a finite one, as ``min_separation_m``)
``max_wind_mps``       the abort wind of a field card: the strongest steady wind any run
                       flew (the card's wind, or the top of its ``[randomise]`` wind draws)
                       <= the value, i.e. the rehearsal stays inside the crew's wind limit;
                       the separation of the windiest run is shown beside it
``min_reaction_        the worst-case reaction-time margin of the plans (reaction time
margin_s``             available d_max / closure at the tolerance envelope's corners, minus
                       the avoidance need; see :mod:`encounters.rehearsal`) >= the value, s
=====================  ===========================================================

With no run to judge, every criterion is INCONCLUSIVE, and the ``runs completed`` case fails.
A run that raised, or ended in ``AUTOPILOT_FAULT``, fails the card's ``runs completed`` case.
A card whose ``[expect]`` sets no criterion is refused before anything flies (a gate with
nothing to judge would pass on nothing); :func:`check_records` judges such a card FAIL.

The verdict: FAIL when any criterion fails, else INCONCLUSIVE when any is inconclusive, else
PASS. Exit code: 0 PASS, 1 FAIL, 3 INCONCLUSIVE, 2 bad input (an unwritable ``--junit`` or
``--out`` is bad input, found before any run). ``--junit`` writes JUnit XML (one ``testsuite``
per card, one ``testcase`` per criterion; an inconclusive criterion is a ``failure`` of type
``Inconclusive``) for CI. Card arguments expand as in ``visafe-sim batch`` (``E1`` is both
horizons).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from encounters.batch import (
    DEFAULT_RUN_FUNCTION,
    BatchSpec,
    add_engine_options,
    expand_card_refs,
    run_batch,
)
from encounters.cards import Card, ExpectCard, load_card
from encounters.criteria import (
    EXIT_FAIL,
    Verdict,
    check_output_file,
    combine,
    decide_at_most,
    write_file_atomic,
)
from encounters.errors import VisafeSimError
from encounters.results import EncounterResult, Outcome
from encounters.seeding import randomise, run_seeds
from encounters.store import ResultStore, RunRecord

EXIT_FAILED = EXIT_FAIL
CRITERIA = tuple(f.name for f in dataclasses.fields(ExpectCard) if f.name != "policy")
_PASS, _FAIL, _INCONCLUSIVE = Verdict.PASS, Verdict.FAIL, Verdict.INCONCLUSIVE


@dataclass(frozen=True)
class CriterionResult:
    """One criterion of one card.

    Attributes:
        name: the [expect] key (or "runs completed", or "[expect]" for a block without any
            criterion).
        requirement: e.g. ``min_separation_m >= 30``.
        value: the measured value (m, 1, count, m/s or s), None when there is none to judge.
        verdict: PASS, FAIL or INCONCLUSIVE (see :mod:`encounters.criteria`).
        detail: one line on how it was found (worst run, interval, ...).
        runs_needed: for an INCONCLUSIVE probability, the total runs that would decide it at
            the observed rate (:func:`encounters.criteria.runs_to_decide`); else None.
    """

    name: str
    requirement: str
    value: float | None
    verdict: Verdict
    detail: str
    runs_needed: int | None = None

    @property
    def passed(self) -> bool:
        """Whether the verdict is PASS (an inconclusive criterion has not passed)."""
        return self.verdict is Verdict.PASS


@dataclass(frozen=True)
class CardCheck:
    """The check of one card: its criteria, the runs flown and their wall time (s)."""

    card_id: str
    source: str
    policy: str
    runs: int
    criteria: tuple[CriterionResult, ...]
    wall_time_s: float

    @property
    def verdict(self) -> Verdict:
        """FAIL if a criterion fails, else INCONCLUSIVE if one is (or there is none), else PASS."""
        return combine(c.verdict for c in self.criteria)

    @property
    def passed(self) -> bool:
        """Whether the verdict is PASS."""
        return self.verdict is Verdict.PASS

    @property
    def runs_needed(self) -> int | None:
        """The most runs any inconclusive criterion needs to be decided, or None."""
        needed = [c.runs_needed for c in self.criteria
                  if c.verdict is Verdict.INCONCLUSIVE and c.runs_needed is not None]
        return max(needed) if needed else None


def expect_is_empty(expect: ExpectCard) -> bool:
    """Whether the block sets no criterion."""
    return all(getattr(expect, name) is None for name in CRITERIA)


def gate_problem(card: Card) -> str | None:
    """Why ``card``'s [expect] block cannot gate anything, or None when it can.

    A block with no criterion judges nothing; ``p_nmac_max = 0`` can never be shown (the
    Clopper-Pearson upper bound of 0 NMAC in n runs is 1 - 0.025^(1/n) > 0 for every n).
    """
    expect = card.expect
    if expect_is_empty(expect):
        return (f"{card.source}: [expect] sets no criterion, so there is nothing to judge; "
                f"set at least one of {', '.join('expect.' + n for n in CRITERIA)}")
    if expect.p_nmac_max is not None and expect.p_nmac_max <= 0.0:
        return (f"{card.source}: expect.p_nmac_max = {expect.p_nmac_max:g} can never be shown "
                "by a finite number of runs (the 95 % upper bound of 0 NMAC in n runs is "
                "1 - 0.025^(1/n) > 0); allowed: 0 < p_nmac_max <= 1 (to forbid any NMAC in the "
                "runs flown, set expect.min_separation_m to thresholds.nmac_horizontal_m)")
    return None


def require_gate(card: Card) -> None:
    """Raise :class:`VisafeSimError` (exit 2) when :func:`gate_problem` finds a problem."""
    problem = gate_problem(card)
    if problem is not None:
        raise VisafeSimError(problem)


def _no_runs(name: str, requirement: str) -> CriterionResult:
    return CriterionResult(name, requirement, None, _INCONCLUSIVE, "no runs: nothing to judge")


def evaluate_plan_criteria(card: Card, records: Sequence[RunRecord]
                           ) -> tuple[CriterionResult, ...]:
    """The [expect] criteria judged on the runs' plans (their randomised cards), not on the flight.

    ``max_wind_mps`` and ``min_reaction_margin_s`` (see the module docstring); INCONCLUSIVE
    without runs.
    """
    expect = card.expect
    out: list[CriterionResult] = []
    if expect.max_wind_mps is not None:
        limit = expect.max_wind_mps
        req = f"strongest wind flown <= {limit:g} m/s"
        flown = [(randomise(card, run_seeds(r.key.seed, r.key.run_index).randomise)
                  .environment.wind_speed_mps, r) for r in records]
        if flown:
            wind, rec = max(flown, key=lambda w: w[0])
            sep = (f", separation min {rec.result.separation_min_m:.2f} m"
                   if rec.result is not None else "")
            out.append(CriterionResult(
                "max_wind_mps", req, wind, _PASS if wind <= limit else _FAIL,
                f"strongest steady wind {wind:.2f} m/s (run {rec.key.run_index}{sep}); "
                f"turbulence {card.environment.turbulence_mps:g} m/s rms"))
        else:
            out.append(_no_runs("max_wind_mps", req))
    if expect.min_reaction_margin_s is not None:
        from encounters.rehearsal import reaction_profile  # rehearsal imports this module

        limit = expect.min_reaction_margin_s
        req = f"reaction-time margin >= {limit:g} s"
        if records:
            seed = records[0].key.seed
            n = max(r.key.run_index for r in records) + 1
            prof = reaction_profile(card, n, seed)
            margin = prof.worst_available_s - prof.needed_s
            text = (f"worst case {prof.worst_available_s:.2f} s available - "
                    f"{prof.needed_s:.2f} s needed = {margin:.2f} s (d_max {prof.d_max_m:.1f} m)")
            if not math.isfinite(margin):
                out.append(CriterionResult("min_reaction_margin_s", req, None, _INCONCLUSIVE,
                                           f"{text}: no finite margin to judge"))
            else:
                out.append(CriterionResult("min_reaction_margin_s", req, margin,
                                           _PASS if margin >= limit else _FAIL, text))
        else:
            out.append(_no_runs("min_reaction_margin_s", req))
    return tuple(out)


def _at_least(name: str, requirement: str, limit: float, results: Sequence[EncounterResult],
              value_of: Callable[[EncounterResult], float], what: str,
              describe: Callable[[EncounterResult, float], str]) -> CriterionResult:
    """Judge "every run's value >= limit".

    FAIL on a finite value below the limit; PASS only when every run has a finite value at or
    above it; else INCONCLUSIVE (a run without a value cannot be judged).
    """
    if not results:
        return _no_runs(name, requirement)
    finite = [r for r in results if math.isfinite(value_of(r))]
    missing = len(results) - len(finite)
    gap = f"{missing} of {len(results)} runs have no finite {what}"
    if not finite:
        return CriterionResult(name, requirement, None, _INCONCLUSIVE,
                               f"{gap}: nothing to judge")
    worst = min(finite, key=value_of)
    value = value_of(worst)
    text = describe(worst, value)
    if value < limit:
        return CriterionResult(name, requirement, value, _FAIL,
                               text + (f"; {gap}" if missing else ""))
    if missing:
        return CriterionResult(name, requirement, value, _INCONCLUSIVE,
                               f"{text}; {gap}, so they cannot be judged")
    return CriterionResult(name, requirement, value, _PASS, text)


def evaluate_expect(expect: ExpectCard, results: Sequence[EncounterResult],
                    errors: Sequence[str] = ()) -> tuple[CriterionResult, ...]:
    """Evaluate an [expect] block on the results of ``expect.policy`` runs."""
    out: list[CriterionResult] = []
    n = len(results)
    faults = [r for r in results if r.outcome is Outcome.AUTOPILOT_FAULT]
    done_ok = not errors and not faults and n > 0
    detail = ("no runs finished: nothing was judged" if n == 0 and not errors
              else f"{n} runs finished") + (
        f", {len(errors)} raised (first: {errors[0]})" if errors else "") + (
        f", {len(faults)} autopilot faults (first: {faults[0].message})" if faults else "")
    out.append(CriterionResult("runs completed", "every run finishes without error or fault",
                               float(n), _PASS if done_ok else _FAIL, detail))
    if expect.min_separation_m is not None:
        out.append(_at_least(
            "min_separation_m", f"separation min >= {expect.min_separation_m:g} m",
            expect.min_separation_m, results, lambda r: r.separation_min_m,
            "separation minimum", lambda r, v: f"worst run {r.run_index} (seed {r.seed}): "
                                               f"{v:.2f} m at t={r.t_cpa_s:.1f} s"))
    if expect.p_nmac_max is not None:
        limit = expect.p_nmac_max
        k = sum(r.nmac for r in results)
        d = decide_at_most(k, n, limit, "NMAC")
        out.append(CriterionResult("p_nmac_max", f"P(NMAC) <= {limit:g}", k / n if n else None,
                                   d.verdict, d.detail, d.runs_needed))
    if expect.max_violations is not None:
        limit_i = expect.max_violations
        req = f"violations <= {limit_i}"
        if n:
            viol = [r for r in results if r.loss_of_separation]
            text = f"{len(viol)}/{n} runs below d_thr" + (
                f" (runs {', '.join(str(r.run_index) for r in viol[:8])}"
                f"{', ...' if len(viol) > 8 else ''})" if viol else "")
            out.append(CriterionResult("max_violations", req, float(len(viol)),
                                       _PASS if len(viol) <= limit_i else _FAIL, text))
        else:
            out.append(_no_runs("max_violations", req))
    if expect.hroc_min_mps is not None:
        limit = expect.hroc_min_mps
        req = f"mean HROC >= {limit:g} m/s"
        hroc = [r.hroc_mps for r in results
                if r.hroc_mps is not None and math.isfinite(r.hroc_mps)]
        if hroc:
            mean = sum(hroc) / len(hroc)
            outside = "" if len(hroc) == n else (
                f"; {n - len(hroc)} runs never entered the encounter window")
            out.append(CriterionResult("hroc_min_mps", req, mean,
                                       _PASS if mean >= limit else _FAIL,
                                       f"mean of {len(hroc)} runs {mean:.2f} m/s, worst "
                                       f"{min(hroc):.2f} m/s{outside}"))
        elif n:
            window = results[0].encounter_window_m
            out.append(CriterionResult(
                "hroc_min_mps", req, None, _INCONCLUSIVE,
                f"no run entered the encounter window (thresholds.encounter_window_m "
                f"{window:g} m): no closure rate to judge"))
        else:
            out.append(_no_runs("hroc_min_mps", req))
    if expect.min_vertical_separation_m is not None:
        limit = expect.min_vertical_separation_m
        out.append(_at_least(
            "min_vertical_separation_m", f"vertical separation at CPA >= {limit:g} m", limit,
            results, lambda r: r.vertical_separation_at_cpa_m, "vertical separation at CPA",
            lambda r, v: f"worst run {r.run_index}: {v:.2f} m at the closest approach"))
    return tuple(out)


def check_records(card: Card, records: Sequence[RunRecord], wall_time_s: float = 0.0
                  ) -> CardCheck:
    """Evaluate ``card``'s [expect] on its stored runs (any weather) of ``expect.policy``.

    A card whose [expect] sets no criterion gets a failing ``[expect]`` case: nothing judged
    is not a pass.
    """
    mine = [r for r in records if r.key.scenario == card.id
            and r.key.policy == card.expect.policy]
    results = [r.result for r in mine if r.status == "ok" and r.result is not None]
    errors = [r.error.splitlines()[0] if r.error else "error" for r in mine if r.status != "ok"]
    criteria = evaluate_expect(card.expect, results, errors) + evaluate_plan_criteria(card, mine)
    if expect_is_empty(card.expect):
        criteria += (CriterionResult("[expect]", "at least one criterion", None, _FAIL,
                                     "the card's [expect] block sets no criterion: nothing "
                                     "to judge"),)
    return CardCheck(card.id, card.source, card.expect.policy, len(mine), criteria, wall_time_s)


def run_checks(refs: Sequence[str], *, runs: int | None = None, seed: int | None = None,
               overrides: Sequence[str] = (), perception: str | None = None,
               workers: int = 2, engine: str = "local", ray_address: str | None = None,
               run_fn: str | Callable[..., Any] = DEFAULT_RUN_FUNCTION,
               out_dir: Path | None = None, progress: bool = False,
               echo: Callable[[str], None] | None = None) -> list[CardCheck]:
    """Fly and evaluate every card (one batch per distinct ``expect.policy``).

    Every card is loaded and its [expect] block checked (:func:`require_gate`) before anything
    flies; so is ``out_dir``, which must not hold a check's batch already.
    """
    if runs is not None and runs < 1:
        raise VisafeSimError(f"--runs {runs}: must be >= 1 (a check of no run judges nothing)")
    extra = list(overrides) + ([f"perception.mode={perception}"] if perception else [])
    cards = [(ref, load_card(ref, extra)) for ref in expand_card_refs(refs)]
    ids = [c.id for _, c in cards]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise VisafeSimError(f"two cards have the id {dup[0]!r}; checks need unique card ids")
    for _, card in cards:
        require_gate(card)
    policies = sorted({c.expect.policy for _, c in cards})
    if out_dir is not None:
        from encounters.outputs import check_output_dir

        check_output_dir(out_dir)
        for policy in policies:
            if ResultStore.exists_in(out_dir / f"check-{policy}"):
                raise VisafeSimError(f"--out {out_dir}: {out_dir / f'check-{policy}'} already "
                                     "holds a check's runs; give an empty --out")
    checks: dict[str, CardCheck] = {}
    with tempfile.TemporaryDirectory(prefix="visafe-check-") as tmp:
        base = out_dir or Path(tmp)
        for policy in policies:
            group = [(ref, c) for ref, c in cards if c.expect.policy == policy]
            spec = BatchSpec(cards=tuple(ref for ref, _ in group), runs=runs, seed=seed,
                             policies=(policy,), perception=perception,
                             overrides=tuple(overrides), keep_logs=0)
            start = time.perf_counter()
            run_batch(spec, base / f"check-{policy}", workers=workers, engine=engine,
                      ray_address=ray_address, run_fn=run_fn, progress=progress, echo=echo)
            wall = time.perf_counter() - start
            with ResultStore.in_dir_read_only(base / f"check-{policy}") as store:
                records = list(store.records())
            for _, card in group:
                checks[card.id] = check_records(card, records, wall / len(group))
    return [checks[c.id] for _, c in cards]


def junit_xml(checks: Sequence[CardCheck]) -> ET.ElementTree:
    """JUnit XML of the checks: a testsuite per card, a testcase per criterion.

    A failing criterion is a ``failure`` of type ``ExpectFailure``; an inconclusive one is a
    ``failure`` of type ``Inconclusive`` whose message starts with "inconclusive" (never a
    pass); both count in ``failures``.
    """
    root = ET.Element("testsuites", name="visafe-sim check")
    total = failures = 0
    for check in checks:
        fails = sum(not c.passed for c in check.criteria)
        suite = ET.SubElement(root, "testsuite", name=check.card_id,
                              tests=str(len(check.criteria)), failures=str(fails), errors="0",
                              skipped="0", time=f"{check.wall_time_s:.3f}")
        props = ET.SubElement(suite, "properties")
        for name, value in (("source", check.source), ("policy", check.policy),
                            ("runs", str(check.runs)), ("verdict", check.verdict.value)):
            ET.SubElement(props, "property", name=name, value=value)
        for c in check.criteria:
            case = ET.SubElement(suite, "testcase", classname=f"visafe-sim.check.{check.card_id}",
                                 name=f"{c.name}: {c.requirement}",
                                 time=f"{check.wall_time_s / max(len(check.criteria), 1):.3f}")
            if c.verdict is Verdict.FAIL:
                failure = ET.SubElement(case, "failure", type="ExpectFailure",
                                        message=f"{c.requirement} failed: {c.detail}")
                failure.text = c.detail
            elif c.verdict is Verdict.INCONCLUSIVE:
                failure = ET.SubElement(case, "failure", type="Inconclusive",
                                        message=f"inconclusive: {c.requirement}: {c.detail}")
                failure.text = c.detail
            else:
                ET.SubElement(case, "system-out").text = c.detail
        total += len(check.criteria)
        failures += fails
    root.set("tests", str(total))
    root.set("failures", str(failures))
    root.set("errors", "0")
    ET.indent(root)
    return ET.ElementTree(root)


def verdict_of(checks: Sequence[CardCheck]) -> Verdict:
    """The verdict of the whole check: FAIL, else INCONCLUSIVE, else PASS (none: INCONCLUSIVE)."""
    return combine(c.verdict for c in checks)


def format_checks(checks: Sequence[CardCheck]) -> str:
    """One line per criterion: PASS/FAIL/INCONCLUSIVE, requirement and detail; then the verdict."""
    lines = []
    for check in checks:
        lines.append(f"{check.card_id} ({check.policy}, {check.runs} runs, {check.source})")
        for c in check.criteria:
            lines.append(f"  {c.verdict.value:<12}  {c.requirement:<44} {c.detail}")
        if check.verdict is Verdict.INCONCLUSIVE and check.runs_needed is not None:
            lines.append(f"  -> {check.card_id}: about --runs {check.runs_needed} would decide "
                         "it if the observed rates held")
    crit = [c for ch in checks for c in ch.criteria]
    n_fail = sum(c.verdict is Verdict.FAIL for c in crit)
    n_inc = sum(c.verdict is Verdict.INCONCLUSIVE for c in crit)
    lines.append(f"check: {len(crit) - n_fail - n_inc}/{len(crit)} criteria passed on "
                 f"{len(checks)} card(s)" + (f"; {n_fail} FAILED" if n_fail else "")
                 + (f"; {n_inc} INCONCLUSIVE" if n_inc else ""))
    lines.append(f"verdict: {verdict_of(checks).value}")
    return "\n".join(lines)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim check``."""
    p = subparsers.add_parser(
        "check", help="evaluate cards' [expect] blocks (CI gate)",
        description="Fly each card and evaluate its [expect] block. Exit codes: 0 every "
                    "criterion passed; 1 a criterion failed; 3 inconclusive (no criterion "
                    "failed, but the runs flown cannot show one either way, e.g. too few runs "
                    "for the 95 % Clopper-Pearson bound of P(NMAC); the output says how many "
                    "would decide it); 2 bad input (a card without criteria, an unwritable "
                    "--junit or --out: found before anything flies). E1 expands to both "
                    "horizons.")
    p.add_argument("cards", nargs="+", metavar="CARD", help="card ids, files or patterns")
    p.add_argument("--runs", type=int, help="runs per card (default: the card's)")
    p.add_argument("--seed", type=int, help="seed of every card (default: each card's own)")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--junit", type=Path, metavar="FILE",
                   help="write JUnit XML here (inconclusive criteria are failures)")
    p.add_argument("--out", type=Path, help="keep the runs' store here (default: discarded)")
    add_engine_options(p)
    return p


def cmd_check(args: argparse.Namespace) -> int:
    """``visafe-sim check``: 0 all pass, 1 a criterion failed, 3 inconclusive."""
    if args.runs is not None and args.runs < 1:
        raise VisafeSimError(f"--runs {args.runs}: must be >= 1")
    if args.junit is not None:
        check_output_file(args.junit, "--junit")
    checks = run_checks(args.cards, runs=args.runs, seed=args.seed, overrides=args.overrides,
                        perception=args.perception, workers=args.workers, engine=args.engine,
                        ray_address=args.ray_address, run_fn=args.run_function,
                        out_dir=args.out, progress=not args.no_progress)
    if args.junit is not None:
        tree = junit_xml(checks)
        data = ET.tostring(tree.getroot(), encoding="utf-8", xml_declaration=True) + b"\n"
        write_file_atomic(args.junit, data, "--junit")
    print(format_checks(checks))
    if args.junit is not None:
        print(f"wrote {args.junit}")
    return verdict_of(checks).exit_code
