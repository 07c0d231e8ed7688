"""CI scenario checks: ``visafe-sim check CARDS... [--runs N] [--junit FILE]``.

Each card's ``[expect]`` block is evaluated on ``--runs`` runs (default: the card's ``runs``) of
the policy ``expect.policy``. The criteria (unset ones are not checked):

=====================  ===========================================================
``min_separation_m``   every run keeps its separation minimum >= the value (the worst
                       run is reported)
``p_nmac_max``         P(NMAC) (NMAC runs / runs) <= the value (the Clopper-Pearson
                       95 % upper bound is shown beside it)
``max_violations``     runs that lost separation (below ``cbf.d_thr_m``) <= the value
``hroc_min_mps``       mean HROC >= the value (HROC < 0 is closing, so -15 means "close no
                       faster than 15 m/s on average"); passes when no run entered the
                       encounter window (nothing closed)
``min_vertical_        the least vertical separation at the closest approach >= the value
separation_m``
``max_wind_mps``       the abort wind of a field card: the strongest steady wind any run
                       flew (the card's wind, or the top of its ``[randomise]`` wind draws)
                       <= the value, i.e. the rehearsal stays inside the crew's wind limit;
                       the separation of the windiest run is shown beside it
``min_reaction_        the worst-case reaction-time margin of the plans (reaction time
margin_s``             available d_max / closure at the tolerance envelope's corners, minus
                       the avoidance need; see :mod:`encounters.rehearsal`) >= the value, s
=====================  ===========================================================

A run that raised, or ended in ``AUTOPILOT_FAULT``, fails the card's ``runs completed`` case.
Exit code: 0 when everything passed, 1 when a criterion failed, 2 on bad input. ``--junit``
writes JUnit XML (one ``testsuite`` per card, one ``testcase`` per criterion) for CI. Card
arguments expand as in ``visafe-sim batch`` (``E1`` is both horizons).
"""

from __future__ import annotations

import argparse
import dataclasses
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
from encounters.errors import VisafeSimError
from encounters.results import EncounterResult, Outcome
from encounters.seeding import randomise, run_seeds
from encounters.store import ResultStore, RunRecord
from encounters.tables import clopper_pearson

EXIT_FAILED = 1


@dataclass(frozen=True)
class CriterionResult:
    """One criterion of one card.

    Attributes:
        name: the [expect] key (or "runs completed").
        requirement: e.g. ``min_separation_m >= 30``.
        value: the measured value (m, 1, count or m/s), None when not evaluable.
        passed: whether it holds.
        detail: one line on how it was found (worst run, interval, ...).
    """

    name: str
    requirement: str
    value: float | None
    passed: bool
    detail: str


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
    def passed(self) -> bool:
        """All criteria hold (a card without criteria passes)."""
        return all(c.passed for c in self.criteria)


def expect_is_empty(expect: ExpectCard) -> bool:
    """Whether the block sets no criterion."""
    return all(getattr(expect, f.name) is None for f in dataclasses.fields(expect)
               if f.name != "policy")


def evaluate_plan_criteria(card: Card, records: Sequence[RunRecord]
                           ) -> tuple[CriterionResult, ...]:
    """The [expect] criteria judged on the runs' plans (their randomised cards), not on the flight.

    ``max_wind_mps`` and ``min_reaction_margin_s`` (see the module docstring).
    """
    expect = card.expect
    out: list[CriterionResult] = []
    if expect.max_wind_mps is not None:
        limit = expect.max_wind_mps
        flown = [(randomise(card, run_seeds(r.key.seed, r.key.run_index).randomise)
                  .environment.wind_speed_mps, r) for r in records]
        if flown:
            wind, rec = max(flown, key=lambda w: w[0])
            sep = (f", separation min {rec.result.separation_min_m:.2f} m"
                   if rec.result is not None else "")
            out.append(CriterionResult(
                "max_wind_mps", f"strongest wind flown <= {limit:g} m/s", wind, wind <= limit,
                f"strongest steady wind {wind:.2f} m/s (run {rec.key.run_index}{sep}); "
                f"turbulence {card.environment.turbulence_mps:g} m/s rms"))
        else:
            out.append(CriterionResult("max_wind_mps", f"strongest wind flown <= {limit:g} m/s",
                                       None, False, "no runs"))
    if expect.min_reaction_margin_s is not None:
        from encounters.rehearsal import reaction_profile  # rehearsal imports this module

        limit = expect.min_reaction_margin_s
        if records:
            seed = records[0].key.seed
            n = max(r.key.run_index for r in records) + 1
            prof = reaction_profile(card, n, seed)
            margin = prof.worst_available_s - prof.needed_s
            out.append(CriterionResult(
                "min_reaction_margin_s", f"reaction-time margin >= {limit:g} s", margin,
                margin >= limit, f"worst case {prof.worst_available_s:.2f} s available - "
                f"{prof.needed_s:.2f} s needed = {margin:.2f} s (d_max {prof.d_max_m:.1f} m)"))
        else:
            out.append(CriterionResult("min_reaction_margin_s",
                                       f"reaction-time margin >= {limit:g} s", None, False,
                                       "no runs"))
    return tuple(out)


def evaluate_expect(expect: ExpectCard, results: Sequence[EncounterResult],
                    errors: Sequence[str] = ()) -> tuple[CriterionResult, ...]:
    """Evaluate an [expect] block on the results of ``expect.policy`` runs."""
    out: list[CriterionResult] = []
    n = len(results)
    faults = [r for r in results if r.outcome is Outcome.AUTOPILOT_FAULT]
    done_ok = not errors and not faults and n > 0
    detail = f"{n} runs finished" + (f", {len(errors)} raised (first: {errors[0]})" if errors
                                     else "") + (f", {len(faults)} autopilot faults (first: "
                                                 f"{faults[0].message})" if faults else "")
    out.append(CriterionResult("runs completed", "every run finishes without error or fault",
                               float(n), done_ok, detail))
    if expect.min_separation_m is not None:
        limit = expect.min_separation_m
        if n:
            worst = min(results, key=lambda r: r.separation_min_m)
            value: float | None = worst.separation_min_m
            text = (f"worst run {worst.run_index} (seed {worst.seed}): {value:.2f} m at "
                    f"t={worst.t_cpa_s:.1f} s")
        else:
            value, text = None, "no runs"
        out.append(CriterionResult("min_separation_m", f"separation min >= {limit:g} m", value,
                                   value is not None and value >= limit, text))
    if expect.p_nmac_max is not None:
        limit = expect.p_nmac_max
        k = sum(r.nmac for r in results)
        p = k / n if n else None
        ci = clopper_pearson(k, n)
        text = (f"{k}/{n} NMAC, 95 % CI [{ci.low:.3f}, {ci.high:.3f}]" if n else "no runs")
        out.append(CriterionResult("p_nmac_max", f"P(NMAC) <= {limit:g}", p,
                                   p is not None and p <= limit, text))
    if expect.max_violations is not None:
        limit_i = expect.max_violations
        viol = [r for r in results if r.loss_of_separation]
        text = f"{len(viol)}/{n} runs below d_thr" + (
            f" (runs {', '.join(str(r.run_index) for r in viol[:8])}"
            f"{', ...' if len(viol) > 8 else ''})" if viol else "")
        out.append(CriterionResult("max_violations", f"violations <= {limit_i}",
                                   float(len(viol)), n > 0 and len(viol) <= limit_i, text))
    if expect.hroc_min_mps is not None:
        limit = expect.hroc_min_mps
        hroc = [r.hroc_mps for r in results if r.hroc_mps is not None]
        if hroc:
            mean = sum(hroc) / len(hroc)
            out.append(CriterionResult("hroc_min_mps", f"mean HROC >= {limit:g} m/s", mean,
                                       mean >= limit, f"mean of {len(hroc)} runs "
                                       f"{mean:.2f} m/s, worst {min(hroc):.2f} m/s"))
        else:
            out.append(CriterionResult("hroc_min_mps", f"mean HROC >= {limit:g} m/s", None,
                                       n > 0, "no run entered the encounter window"))
    if expect.min_vertical_separation_m is not None:
        limit = expect.min_vertical_separation_m
        if n:
            worst = min(results, key=lambda r: r.vertical_separation_at_cpa_m)
            value_v: float | None = worst.vertical_separation_at_cpa_m
            text = f"worst run {worst.run_index}: {value_v:.2f} m at the closest approach"
        else:
            value_v, text = None, "no runs"
        out.append(CriterionResult("min_vertical_separation_m",
                                   f"vertical separation at CPA >= {limit:g} m", value_v,
                                   value_v is not None and value_v >= limit, text))
    return tuple(out)


def check_records(card: Card, records: Sequence[RunRecord], wall_time_s: float = 0.0
                  ) -> CardCheck:
    """Evaluate ``card``'s [expect] on its stored runs (any weather) of ``expect.policy``."""
    mine = [r for r in records if r.key.scenario == card.id
            and r.key.policy == card.expect.policy]
    results = [r.result for r in mine if r.status == "ok" and r.result is not None]
    errors = [r.error.splitlines()[0] if r.error else "error" for r in mine if r.status != "ok"]
    criteria = evaluate_expect(card.expect, results, errors) + evaluate_plan_criteria(card, mine)
    return CardCheck(card.id, card.source, card.expect.policy, len(mine), criteria, wall_time_s)


def run_checks(refs: Sequence[str], *, runs: int | None = None, seed: int | None = None,
               overrides: Sequence[str] = (), perception: str | None = None,
               workers: int = 2, engine: str = "local", ray_address: str | None = None,
               run_fn: str | Callable[..., Any] = DEFAULT_RUN_FUNCTION,
               out_dir: Path | None = None, progress: bool = False,
               echo: Callable[[str], None] | None = None) -> list[CardCheck]:
    """Fly and evaluate every card (one batch per distinct ``expect.policy``)."""
    extra = list(overrides) + ([f"perception.mode={perception}"] if perception else [])
    cards = [(ref, load_card(ref, extra)) for ref in expand_card_refs(refs)]
    ids = [c.id for _, c in cards]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise VisafeSimError(f"two cards have the id {dup[0]!r}; checks need unique card ids")
    checks: dict[str, CardCheck] = {}
    with tempfile.TemporaryDirectory(prefix="visafe-check-") as tmp:
        base = out_dir or Path(tmp)
        for policy in sorted({c.expect.policy for _, c in cards}):
            group = [(ref, c) for ref, c in cards if c.expect.policy == policy]
            spec = BatchSpec(cards=tuple(ref for ref, _ in group), runs=runs, seed=seed,
                             policies=(policy,), perception=perception,
                             overrides=tuple(overrides), keep_logs=0)
            start = time.perf_counter()
            run_batch(spec, base / f"check-{policy}", workers=workers, engine=engine,
                      ray_address=ray_address, run_fn=run_fn, progress=progress, echo=echo)
            wall = time.perf_counter() - start
            with ResultStore.in_dir(base / f"check-{policy}") as store:
                records = list(store.records())
            for _, card in group:
                checks[card.id] = check_records(card, records, wall / len(group))
    return [checks[c.id] for _, c in cards]


def junit_xml(checks: Sequence[CardCheck]) -> ET.ElementTree:
    """JUnit XML of the checks: a testsuite per card, a testcase per criterion."""
    root = ET.Element("testsuites", name="visafe-sim check")
    total = failures = 0
    for check in checks:
        fails = sum(not c.passed for c in check.criteria)
        suite = ET.SubElement(root, "testsuite", name=check.card_id,
                              tests=str(len(check.criteria)), failures=str(fails), errors="0",
                              skipped="0", time=f"{check.wall_time_s:.3f}")
        props = ET.SubElement(suite, "properties")
        for name, value in (("source", check.source), ("policy", check.policy),
                            ("runs", str(check.runs))):
            ET.SubElement(props, "property", name=name, value=value)
        for c in check.criteria:
            case = ET.SubElement(suite, "testcase", classname=f"visafe-sim.check.{check.card_id}",
                                 name=f"{c.name}: {c.requirement}",
                                 time=f"{check.wall_time_s / max(len(check.criteria), 1):.3f}")
            if not c.passed:
                failure = ET.SubElement(case, "failure", type="ExpectFailure",
                                        message=f"{c.requirement} failed: {c.detail}")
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


def format_checks(checks: Sequence[CardCheck]) -> str:
    """One line per criterion: PASS/FAIL, card, requirement, value and detail."""
    lines = []
    for check in checks:
        lines.append(f"{check.card_id} ({check.policy}, {check.runs} runs, {check.source})")
        for c in check.criteria:
            lines.append(f"  {'PASS' if c.passed else 'FAIL'}  {c.requirement:<48} {c.detail}")
    n_fail = sum(not c.passed for ch in checks for c in ch.criteria)
    n_all = sum(len(ch.criteria) for ch in checks)
    lines.append(f"check: {n_all - n_fail}/{n_all} criteria passed on {len(checks)} card(s)"
                 + (f"; {n_fail} FAILED" if n_fail else ""))
    return "\n".join(lines)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim check``."""
    p = subparsers.add_parser("check", help="evaluate cards' [expect] blocks (CI gate)",
                              description="Fly each card and evaluate its [expect] block; exit "
                                          "1 when a criterion fails. E1 expands to both horizons.")
    p.add_argument("cards", nargs="+", metavar="CARD", help="card ids, files or patterns")
    p.add_argument("--runs", type=int, help="runs per card (default: the card's)")
    p.add_argument("--seed", type=int, help="seed of every card (default: each card's own)")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--junit", type=Path, metavar="FILE", help="write JUnit XML here")
    p.add_argument("--out", type=Path, help="keep the runs' store here (default: discarded)")
    add_engine_options(p)
    return p


def cmd_check(args: argparse.Namespace) -> int:
    """``visafe-sim check``: 0 all pass, 1 a criterion failed."""
    if args.runs is not None and args.runs < 1:
        raise VisafeSimError(f"--runs {args.runs}: must be >= 1")
    if args.junit is not None and args.junit.parent and not args.junit.parent.exists():
        raise VisafeSimError(f"--junit {args.junit}: directory {args.junit.parent} does not exist")
    checks = run_checks(args.cards, runs=args.runs, seed=args.seed, overrides=args.overrides,
                        perception=args.perception, workers=args.workers, engine=args.engine,
                        ray_address=args.ray_address, run_fn=args.run_function,
                        out_dir=args.out, progress=not args.no_progress)
    print(format_checks(checks))
    if args.junit is not None:
        try:
            junit_xml(checks).write(args.junit, encoding="utf-8", xml_declaration=True)
        except OSError as exc:
            raise VisafeSimError(f"--junit {args.junit}: cannot write: {exc}") from None
        print(f"wrote {args.junit}")
    return 0 if all(c.passed for c in checks) else EXIT_FAILED

