"""Pre-flight rehearsal of a field card: ``visafe-sim rehearse FIELD_CARD [--runs N]``.

A field card (``encounters/field_cards/E1.toml`` ... ``E5.toml``: the paper's flight tests at
their real sites) is an ordinary card whose ``[randomise]`` block states the crew's timing and
position tolerances and whose ``[expect]`` block states the go/no-go (abort) criteria. Both
are required: a card without a criterion, or without a tolerance, is not a field card and is
refused before anything flies (exit 2), since a rehearsal of it would judge nothing or fly one
plan many times (:func:`require_field_card`). The rehearsal flies it ``--runs`` times across
those tolerances with both policies on the same seeds (a batch in ``--out``, resumable), then
prints:

- GO / NO-GO / INCONCLUSIVE per criterion of ``[expect]`` (evaluated as in ``visafe-sim check``
  on the runs of ``expect.policy``: a probability is decided on its 95 % Clopper-Pearson
  bound, and a criterion with no value to judge is inconclusive, see
  :mod:`encounters.criteria`), and the decision: NO-GO when a criterion fails or the
  reaction time available is shorter than the need (a WARNING), else INCONCLUSIVE when a
  criterion is inconclusive (with the runs that would decide it), else GO;
- the reaction-time profile: d_max = 163.2 l (``aircraft.dimensions(platform)
  .reliable_detection_range_m``: 287 m for the hexarotor intruder, 525 m for the VTOL),
  the closure rate of each run's plan and the reaction time available d_max / closure
  (14.36 s for E1 at 20 m/s, 13.14 s for E4 at 40 m/s with this project's airframe sizes; the
  paper, rounding d_max to 287 and 525 m, gives 14.35 s and 13.12 s);
- a WARNING when the reaction time available is shorter than the avoidance needs (and a
  NOTE when the margin is under :data:`MARGIN_FACTOR` x the need).

The avoidance need (s) is estimated, conservatively for a non-cooperative intruder that only
the ownship avoids, as ``t_track + t_response + t_manoeuvre``:

- ``t_track``: a confirmed track, :data:`CONFIRM_FRAMES` detections at the card's perception
  rate plus its perception latency (3 / 8 Hz = 0.375 s at the defaults);
- ``t_response``: the autopilot's delay to 10 % of a velocity step,
  :data:`AUTOPILOT_T10_S` = 0.77 s (ArduCopter SITL GUIDED, shared/reference);
- ``t_manoeuvre``: the time to displace laterally by ``d_thr - miss`` (the separation
  the plan lacks, at the low end of the miss-distance tolerance) at the ownship's lateral
  acceleration limit ``controller.a_lat_max_mps2`` from rest: ``sqrt(2 (d_thr - miss) / a_lat)``.

The warning compares the need with the worst reaction time available: over the drawn plans
and the corners of the speed tolerances (:func:`envelope_corners`), whichever is less.

Finally it writes the batch's HTML report (``--out``/report.html) with this rehearsal's
summary at its top, and ``rehearsal.txt``. Exit code 0 = GO, 1 = NO-GO, 3 = INCONCLUSIVE,
2 = bad input (not a field card, an unusable ``--out``), found before anything flies.
"""

from __future__ import annotations

import argparse
import math
import statistics
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import aircraft
from encounters.batch import (
    DEFAULT_RUN_FUNCTION,
    BatchSpec,
    add_engine_options,
    group_of,
    run_batch,
)
from encounters.cards import Card, load_card, with_value
from encounters.checks import CriterionResult, check_records, expect_is_empty, require_gate
from encounters.criteria import EXIT_FAIL, Verdict
from encounters.errors import CardError, VisafeSimError
from encounters.seeding import randomise, run_seeds
from encounters.store import ResultStore
from encounters.tables import compute_tables, format_rows, paper_reference

CONFIRM_FRAMES = 3
AUTOPILOT_T10_S = 0.77
MARGIN_FACTOR = 1.5
EXIT_NO_GO = EXIT_FAIL
DECISIONS = {Verdict.PASS: "GO", Verdict.FAIL: "NO-GO", Verdict.INCONCLUSIVE: "INCONCLUSIVE"}


def field_cards_dir() -> Path:
    """Directory of the shipped field cards."""
    return Path(str(resources.files("encounters") / "field_cards"))


def field_card_ids() -> list[str]:
    """Names of the shipped field cards (file stems), sorted."""
    return sorted(p.stem for p in field_cards_dir().glob("*.toml"))


def resolve_field_card(ref: str) -> str:
    """Resolve a path, or a shipped field card's name (``E1``, ``e1``, ``E1-field``), to a path."""
    if ref.endswith(".toml") or Path(ref).exists():
        return ref
    name = ref.lower().removesuffix("-field")
    for stem in field_card_ids():
        if stem.lower() == name:
            return str(field_cards_dir() / f"{stem}.toml")
    raise CardError(ref, "", "unknown field card; shipped field cards: "
                             + ", ".join(field_card_ids()) + " (or give a .toml path)")


def require_field_card(card: Card) -> None:
    """Refuse (exit 2) a card that is not a field card: no go/no-go criterion or no tolerance.

    A field card needs an ``[expect]`` block with at least one criterion (and no
    ``p_nmac_max = 0``, which no rehearsal can show) and a ``[randomise]`` block with the
    crew's tolerances.
    """
    missing = []
    if expect_is_empty(card.expect):
        missing.append("[expect] sets no go/no-go criterion")
    if not card.randomise:
        missing.append("[randomise] states no tolerance")
    if missing:
        raise VisafeSimError(
            f"{card.source}: not a field card ({'; '.join(missing)}): a field card needs an "
            "[expect] block with at least one go/no-go criterion (min_separation_m, "
            "p_nmac_max, max_violations, hroc_min_mps, min_vertical_separation_m, "
            "max_wind_mps, min_reaction_margin_s) and a [randomise] block with the crew's "
            "tolerances; shipped field cards: " + ", ".join(field_card_ids()))
    require_gate(card)


def closure_rate_mps(card: Card) -> float:
    """Horizontal closure rate of the card's nominal plan (|v_int - v_own|), m/s."""
    v_own, v_int = card.ownship.speed_mps, card.intruder.speed_mps
    angle = {"head-on": math.pi, "overtake": 0.0,
             "crossing": math.radians(card.intruder.crossing_angle_deg)}[card.intruder.geometry]
    return math.sqrt(max(v_own**2 + v_int**2 - 2 * v_own * v_int * math.cos(angle), 0.0))


@dataclass(frozen=True)
class ReactionProfile:
    """Reaction time available vs needed over the runs' randomised plans (s, m, m/s).

    Attributes:
        d_max_m: reliable detection range of the intruder, 163.2 l.
        closure_mps: (min, median, max) closure rate of the plans.
        available_s: (min, median, max) reaction time available d_max / closure.
        needed_s: the avoidance need of the worst plan (see the module docstring).
        track_s, response_s, manoeuvre_s: its parts.
        lateral_needed_m: the largest separation the plans lack, d_thr - miss.
        warnings: WARNING/NOTE lines.
        plan_closure_mps, plan_available_s: the same for the card's plan without tolerances.
        worst_available_s: the least reaction time over the draws and the envelope's corners.
    """

    d_max_m: float
    closure_mps: tuple[float, float, float]
    available_s: tuple[float, float, float]
    needed_s: float
    track_s: float
    response_s: float
    manoeuvre_s: float
    lateral_needed_m: float
    warnings: tuple[str, ...]
    plan_closure_mps: float
    plan_available_s: float
    worst_available_s: float


def _spread(values: list[float]) -> tuple[float, float, float]:
    return (min(values), statistics.median(values), max(values))


def reaction_profile(card: Card, runs: int, seed: int | None = None) -> ReactionProfile:
    """Profile the plans of runs 0..runs-1 (drawn with the simulator's seeding rule)."""
    d_max = aircraft.dimensions(card.intruder.platform).reliable_detection_range_m
    plans = [randomise(card, run_seeds(card.seed if seed is None else seed, i).randomise)
             for i in range(runs)]
    closures = [closure_rate_mps(p) for p in plans]
    if min(closures) <= 0.0:
        raise VisafeSimError(f"{card.source}: a plan has no closure; no encounter to rehearse")
    available = [d_max / c for c in closures]
    corners = envelope_corners(card)
    worst_available = min([d_max / max(closure_rate_mps(c), 1e-9) for c in corners]
                          + available)
    rates = card.rates
    track = CONFIRM_FRAMES / rates.perception_hz + rates.perception_latency_s
    lateral = max(max(p.cbf.d_thr_m - p.intruder.miss_distance_m, 0.0)
                  for p in [*plans, *corners])
    a_lat = min(p.controller.a_lat_max_mps2 for p in plans)
    manoeuvre = math.sqrt(2.0 * lateral / a_lat)
    needed = track + AUTOPILOT_T10_S + manoeuvre
    warnings = []
    if worst_available < needed:
        warnings.append(f"WARNING: the reaction time available ({worst_available:.2f} s, worst "
                        f"case) is shorter than the avoidance needs ({needed:.2f} s): "
                        "the intruder is seen too late to open the separation")
    elif worst_available < MARGIN_FACTOR * needed:
        warnings.append(f"NOTE: the reaction time available ({worst_available:.2f} s, worst "
                        f"case) is less than {MARGIN_FACTOR:g} x the avoidance need "
                        f"({needed:.2f} s)")
    plan_closure = closure_rate_mps(card)
    return ReactionProfile(d_max, _spread(closures), _spread(available), needed, track,
                           AUTOPILOT_T10_S, manoeuvre, lateral, tuple(warnings), plan_closure,
                           d_max / plan_closure if plan_closure > 0 else math.inf,
                           worst_available)


def envelope_corners(card: Card) -> list[Card]:
    """List the corners of the tolerance envelope that matter for the reaction time.

    Every combination of the low/high ends of the randomised ownship and intruder speeds, each
    with the randomised miss distance at its low end (the least separation, the most to open).
    """
    tol = dict(card.randomise)
    base = card
    if "intruder.miss_distance_m" in tol:
        base = with_value(base, "intruder.miss_distance_m", tol["intruder.miss_distance_m"].low)
    corners = [base]
    for path in ("ownship.speed_mps", "intruder.speed_mps"):
        if path in tol:
            corners = [with_value(c, path, end) for c in corners
                       for end in (tol[path].low, tol[path].high)]
    return corners


def format_profile(card: Card, p: ReactionProfile) -> str:
    """Format the profile as text."""
    c, a = p.closure_mps, p.available_s
    lines = [
        f"intruder {card.intruder.platform}: d_max = 163.2 l = {p.d_max_m:.1f} m",
        f"plan              closure {p.plan_closure_mps:.2f} m/s, reaction time "
        f"{p.plan_available_s:.2f} s available (no tolerances)",
        f"closure rate      min {c[0]:.2f}  median {c[1]:.2f}  max {c[2]:.2f} m/s",
        f"reaction time     min {a[0]:.2f}  median {a[1]:.2f}  max {a[2]:.2f} s available "
        "(d_max / closure)",
        f"avoidance needs   {p.needed_s:.2f} s = track {p.track_s:.2f} s + autopilot response "
        f"{p.response_s:.2f} s + manoeuvre {p.manoeuvre_s:.2f} s "
        f"(lateral {p.lateral_needed_m:.1f} m at a_lat {card.controller.a_lat_max_mps2:g} m/s^2)",
        f"worst case        {p.worst_available_s:.2f} s available at the tolerance envelope's "
        "corners (fastest closure)",
        f"margin            {p.worst_available_s - p.needed_s:.2f} s (worst case)",
    ]
    return "\n".join(lines + list(p.warnings))


@dataclass(frozen=True)
class Rehearsal:
    """The outcome of a rehearsal: criteria, profile, text and the decision.

    Attributes:
        verdict: PASS = GO, FAIL = NO-GO, INCONCLUSIVE (see the module docstring).
        runs_needed: runs per policy that would decide an inconclusive rehearsal at the
            observed rates, or None.
    """

    card: Card
    criteria: tuple[CriterionResult, ...]
    profile: ReactionProfile
    text: str
    verdict: Verdict
    report: Path | None
    runs_needed: int | None = None

    @property
    def go(self) -> bool:
        """Whether the decision is GO."""
        return self.verdict is Verdict.PASS


def rehearse(ref: str, out_dir: Path, *, runs: int | None = None, seed: int | None = None,
             overrides: tuple[str, ...] = (), perception: str | None = None, workers: int = 2,
             engine: str = "local", ray_address: str | None = None,
             run_fn: Any = DEFAULT_RUN_FUNCTION, resume: bool = False,
             progress: bool = True, write: bool = True) -> Rehearsal:
    """Fly the field card across its tolerances and judge it (see the module docstring)."""
    path = resolve_field_card(ref)
    extra = list(overrides) + ([f"perception.mode={perception}"] if perception else [])
    card = load_card(path, extra)
    require_field_card(card)
    n = card.runs if runs is None else runs
    if n < 1:
        raise VisafeSimError(f"--runs {n}: must be >= 1")
    from encounters.outputs import check_output_dir

    check_output_dir(out_dir)
    spec = BatchSpec(cards=(path,), runs=n, seed=seed, policies=("nominal", "visafe"),
                     perception=perception, overrides=tuple(overrides), keep_logs=2)
    run_batch(spec, out_dir, workers=workers, engine=engine, ray_address=ray_address,
              resume=resume, run_fn=run_fn, progress=progress)
    with ResultStore.in_dir(out_dir) as store:
        records = list(store.records())
    check = check_records(card, records)
    profile = reaction_profile(card, n, seed)
    ok = [r for r in records if r.status == "ok"]
    nominal = [r.result for r in ok if r.key.policy == "nominal" and r.result]
    warned = any(w.startswith("WARNING") for w in profile.warnings)
    verdict = Verdict.FAIL if warned else check.verdict
    lines = [f"rehearsal of {card.id}: {card.title}",
             f"site {card.site.name} ({card.site.lat_deg:.6f}, {card.site.lon_deg:.6f}, "
             f"{card.site.alt_m:g} m); {n} runs per policy across the card's tolerances "
             f"({', '.join(k for k, _ in card.randomise) or 'none'})", "",
             f"go/no-go on the {card.expect.policy} runs:"]
    for c in check.criteria:
        lines.append(f"  {DECISIONS[c.verdict]:<12}  {c.requirement:<44} {c.detail}")
    if nominal:
        conflicts = sum(r.loss_of_separation for r in nominal)
        lines.append(f"  nominal plan: {conflicts}/{len(nominal)} runs lose separation"
                     + ("" if conflicts == len(nominal) else
                        " (NOTE: not every nominal run is a conflict; those runs do not "
                        "exercise the avoidance)"))
    lines += ["", "reaction-time profile:", format_profile(card, profile), ""]
    tables = compute_tables(ok)
    lines += [*format_rows(tables.summary)]
    flight = paper_reference("flight").get(group_of(card.id.removesuffix("-field"))[0])
    if flight is not None:
        lines.append(f"paper (flight, Table III): nominal {flight.sep_nominal_mean_m}±"
                     f"{flight.sep_nominal_std_m} m, ViSafe {flight.sep_visafe_mean_m}±"
                     f"{flight.sep_visafe_std_m} m, P(NMAC) ViSafe {flight.p_nmac_visafe}")
    decision = f"decision: {DECISIONS[verdict]}"
    if warned:
        decision += " (the reaction time available is shorter than the avoidance needs)"
    elif verdict is Verdict.INCONCLUSIVE:
        decision += (f" ({n} runs per policy cannot show every criterion either way"
                     + (f"; about --runs {check.runs_needed} would decide it if the observed "
                        "rates held)" if check.runs_needed is not None else ")"))
    lines += ["", decision]
    text = "\n".join(lines)
    report = None
    if write:
        from encounters.report import write_report

        (out_dir / "rehearsal.txt").write_text(text + "\n", encoding="utf-8")
        report = write_report(out_dir, title=f"Rehearsal of {card.id}",
                              preamble=(("Rehearsal: go/no-go and reaction time", text),))
    return Rehearsal(card, check.criteria, profile, text, verdict, report, check.runs_needed)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim rehearse``."""
    p = subparsers.add_parser("rehearse", help="rehearse a flight-test field card (go/no-go)",
                              description="Fly a field card N times across its tolerances; "
                                          "print go/no-go, the reaction-time profile; write "
                                          "the report. Shipped field cards: E1 ... E5. Exit "
                                          "codes: 0 GO; 1 NO-GO (a criterion failed, or the "
                                          "reaction time is too short); 3 INCONCLUSIVE (no "
                                          "criterion failed, but the runs flown cannot show "
                                          "one either way, e.g. too few runs for the 95 % "
                                          "Clopper-Pearson bound of P(NMAC); the output says "
                                          "how many would decide it); 2 bad input (not a field "
                                          "card: it needs [expect] criteria and [randomise] "
                                          "tolerances), found before anything flies.")
    p.add_argument("card", metavar="FIELD_CARD", help="a field card file or a shipped one (E1)")
    p.add_argument("--runs", type=int, help="runs per policy (default: the card's)")
    p.add_argument("--seed", type=int, help="seed (default: the card's)")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", type=Path, help="batch directory (default out/rehearse-<card>)")
    p.add_argument("--resume", action="store_true", help="continue the rehearsal in --out")
    add_engine_options(p)
    return p


def cmd_rehearse(args: argparse.Namespace) -> int:
    """``visafe-sim rehearse``: 0 = GO, 1 = NO-GO, 3 = INCONCLUSIVE."""
    out = args.out or Path("out") / f"rehearse-{Path(resolve_field_card(args.card)).stem}"
    r = rehearse(args.card, out, runs=args.runs, seed=args.seed,
                 overrides=tuple(args.overrides), perception=args.perception,
                 workers=args.workers, engine=args.engine, ray_address=args.ray_address,
                 run_fn=args.run_function, resume=args.resume, progress=not args.no_progress)
    print(r.text)
    if r.report:
        print(f"wrote {r.report}")
    return r.verdict.exit_code
