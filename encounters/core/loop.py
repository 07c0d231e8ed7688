"""The multi-rate closed loop of one encounter on the integer 600 Hz tick (DESIGN.md section 4).

Every rate is a whole number of ticks (physics 5, control 12, fusion 25, perception 75 at the
defaults). Within one tick the order is: perception (truth sampled now, delivered after the
card's latency), fusion, control (nominal PD -> CBF-QP when the policy is ``visafe`` ->
setpoint to the ownship, log row), physics (intruder step, ownship advanced to the next
physics tick, metrics from the truth at the new time).

Several intruders (``[[intruder]]``): one JSBSim instance each, stepped in card order at every
physics tick, each with its own turbulence seed (:meth:`RunSeeds.intruder_turbulence_seed_of`)
and its own separation metrics; perception sees all of them (each with its own size and
d_max), the safety filter gets one CBF row per confirmed track (at most ``max_intruders``),
the log gains each further intruder's truth columns
(:func:`encounters.core.trajectory_log.columns_for`) and the result is the worst intruder's,
with every intruder's own metrics in ``EncounterResult.intruders``. With one intruder the run
is the same, bit for bit, as before several were possible.

The stack under test (the card's ``[stack]``): the loop talks to the role interfaces of
:mod:`visafe.stack` only. The perception pipeline holds the detector (rendered mode) and the
tracker (surrogate and rendered modes); the avoidance part certifies the nominal input at each
control tick when the policy is ``visafe`` (default ``cbf-qp``: the SafetyFilter, giving the
same run bit for bit as calling it directly). A part that fails to build, raises, or returns
malformed output ends the run as ``STACK_FAULT`` with the message; the finished ticks' log and
metrics are kept. Parts whose answers carry no barrier values (no CertifiedCommand-like
``detail``) log NaN for h, the bound and the slack and are never counted infeasible.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

import aircraft
from aircraft import AircraftState
from aircraft.manoeuvres import ScheduledFlight, Segment
from encounters.core.cards import TICK_HZ, Card, IntruderCard
from encounters.core.errors import VisafeSimError
from encounters.core.geometry import InitialConditions, initial_conditions
from encounters.core.intruder_tape import (
    IntruderTape,
    RecordingIntruder,
    ReplayedIntruder,
    state_steps,
    tape_key,
)
from encounters.core.metrics import SeparationMetrics
from encounters.core.perception.pipeline import build_pipeline
from encounters.core.results import EncounterResult, IntruderResult, Outcome
from encounters.core.seeding import RunSeeds, randomise, run_seeds
from encounters.core.standards_metrics import run_standards
from encounters.core.trajectory_log import TrajectoryLog, columns_for
from sitl.ownship import Ownship, OwnshipFault, OwnshipOdometry, VelocitySetpoint
from visafe.control import (
    ActuationLimits,
    CBFParams,
    NominalController,
    SetpointConverter,
)
from visafe.control.setpoint import SetpointBasis
from visafe.stack import AvoidanceSetup, StackError, build
from visafe.stack.checks import call_part, check_avoidance_command
from visafe.types import IntruderEstimate, Odometry

POLICIES = ("nominal", "visafe")

OwnshipFactory = Callable[[Card, RunSeeds], Ownship]
FrameObserver = Callable[[float, AircraftState, list[AircraftState]], None]



@dataclass(frozen=True)
class EncounterRun:
    """One finished run: its result, its log and the card actually flown (randomised).

    Attributes:
        result: the per-run metrics and outcome.
        log: the trajectory log (one row per control tick).
        card: the randomised card of this run.
        initial: the initial conditions drawn for it.
        wall_time_s: wall-clock time of the run, s (not part of the deterministic result).
        solve_times_s: (n,) the CBF-QP solve times of the run, s (empty for nominal).
        perception: the run's perception pipeline (the rendered one keeps its frames).
        link_stats: the autopilot link's counters (MAVLink packets received, lost and
            corrupted, ...) for an ownship that has a link (SITL), else None; wall-clock
            dependent, so kept out of the deterministic result.
    """

    result: EncounterResult
    log: TrajectoryLog
    card: Card
    initial: InitialConditions
    wall_time_s: float
    solve_times_s: np.ndarray
    perception: object | None = None
    link_stats: dict[str, int] | None = None


def embedded_ownship(card: Card, seeds: RunSeeds) -> Ownship:
    """The default autopilot: the in-process ArduCopter-like GUIDED model of the X6."""
    from sitl.embedded import EmbeddedOwnship

    return EmbeddedOwnship(
        site=site_of(card),
        wind=wind_of(card),
        physics_period_ticks=card.period_ticks(card.rates.physics_hz),
        turbulence_seed=seeds.ownship_turbulence_seed,
    )


def site_of(card: Card) -> aircraft.Site:
    """The card's site as the NED origin."""
    s = card.site
    return aircraft.Site(s.name, s.lat_deg, s.lon_deg, s.alt_m)


def wind_of(card: Card) -> aircraft.Wind:
    """The card's wind."""
    e = card.environment
    return aircraft.Wind(e.wind_from_deg, e.wind_speed_mps, e.turbulence_mps)


def actuation_limits(card: Card) -> ActuationLimits:
    """The CBF's actuation box from the card's controller section."""
    c = card.controller
    return ActuationLimits(
        v_dot_min_mps2=-c.v_dot_max_mps2,
        v_dot_max_mps2=c.v_dot_max_mps2,
        chi_dot_max_rad_s=math.radians(c.chi_dot_max_deg_s),
        a_lat_max_mps2=c.a_lat_max_mps2,
        v_min_mps=c.v_min_mps,
        v_max_mps=c.v_max_mps,
    )


def avoidance_setup(card: Card, limits: ActuationLimits) -> AvoidanceSetup:
    """What the card's avoidance part is built with (the built-in CBF-QP's parameters)."""
    cbf = card.cbf
    params = CBFParams(k=cbf.k, c=cbf.c, n=cbf.n, lam=cbf.lam, d_thr_m=cbf.d_thr_m,
                       margin_m=cbf.margin_m, horizon_s=cbf.horizon_s)
    return AvoidanceSetup(card.period_ticks(card.rates.control_hz) / TICK_HZ, limits, params,
                          cbf.slack_weight, cbf.variant)


def _diagnostics(detail: object) -> tuple[list[float], list[float], list[float], bool, float] | None:
    """(h, cbf_bound, slack, feasible, solve_time_s) of an avoidance answer's ``detail``.

    A detail with the CertifiedCommand's fields (the built-in CBF-QP, or a companion that
    reports them) gives its barrier values; any other part's ticks log NaN for h, the bound and
    the slack, count as feasible and have no solve time (None).
    """
    h = getattr(detail, "h", None)
    if h is None or not hasattr(detail, "cbf_bound") or not hasattr(detail, "slack"):
        return None
    return (np.asarray(h, dtype=float).tolist(), np.asarray(detail.cbf_bound, dtype=float).tolist(),
            np.asarray(detail.slack, dtype=float).tolist(), bool(getattr(detail, "feasible", True)),
            float(getattr(detail, "solve_time_s", math.nan)))


def _odometry(o: OwnshipOdometry) -> Odometry:
    return Odometry(o.time_s, o.p_ned, o.v_ned, o.euler_rad, o.omega_body)


def _own_state(o: OwnshipOdometry) -> AircraftState:
    return AircraftState(o.time_s, o.p_ned, o.v_ned, o.euler_rad, o.omega_body)


def _link_stats(ownship: Ownship) -> dict[str, int] | None:
    """The ownship's link counters (``link_stats()``, SITL ownships), None if it has none."""
    stats = getattr(ownship, "link_stats", None)
    if not callable(stats):
        return None
    value = stats()
    return dict(value) if value is not None else None


def segments_of(intruder: IntruderCard) -> tuple[Segment, ...]:
    """The intruder's manoeuvre schedule as the airframes' segments (degrees -> radians)."""
    out = []
    for m in intruder.manoeuvre:
        trigger, at = next((name, value) for name, value in
                           (("time", m.at_s), ("range", m.at_range_m), ("tcpa", m.at_tcpa_s))
                           if value is not None)
        out.append(Segment(
            kind=m.kind, trigger=trigger, at=float(at),
            heading_rad=math.radians(m.heading_deg or 0.0), direction=m.direction,
            turn_rate_rad_s=math.radians(m.rate_deg_s),
            altitude_m=float(m.altitude_m or 0.0), climb_rate_mps=m.climb_rate_mps,
            speed_mps=float(m.speed_mps or 0.0), accel_mps2=m.accel_mps2,
            waypoints_ne_m=m.waypoints_ne_m,
        ))
    return tuple(out)


def _truth_columns(floats_of: list[tuple[float, ...]], own_p: list[float],
                   own_v: list[float]) -> list[float]:
    """Log values of further intruders: per intruder its 7 truth values, d and d_dot (m, m/s)."""
    out: list[float] = []
    for f in floats_of:
        rel_n, rel_e = f[0] - own_p[0], f[1] - own_p[1]
        d = math.hypot(rel_n, rel_e)
        d_dot = (rel_n * (f[3] - own_v[0]) + rel_e * (f[4] - own_v[1])) / max(d, 1e-9)
        out.extend((*f[0:6], f[8], d, d_dot))
    return out


def _event_ticks(end_tick: int, periods: tuple[int, ...]) -> list[int]:
    """Every tick in [0, end_tick) at which at least one of the rates has an event, sorted."""
    ticks: set[int] = set()
    for period in periods:
        ticks.update(range(0, end_tick, period))
    return sorted(ticks)


def run_encounter(
    card: Card,
    policy: str = "nominal",
    run_index: int = 0,
    seed: int | None = None,
    ownship_factory: OwnshipFactory | None = None,
    on_frame: FrameObserver | None = None,
    intruder_tape: IntruderTape | None = None,
    keep_log: bool = True,
) -> EncounterRun:
    """Fly one encounter of ``card`` (randomised with run ``run_index`` of ``seed``).

    Args:
        card: the encounter card (not yet randomised).
        policy: "nominal" (PD on the route) or "visafe" (PD filtered by the CBF-QP).
        run_index: index of the run within the card's batch (the SeedSequence spawn key).
        seed: the card seed to use (default: ``card.seed``).
        ownship_factory: builds the autopilot (default: the embedded model).
        on_frame: called at every perception tick with (time_s, ownship truth, intruder
            truths), e.g. to record the states a video is rendered from.
        intruder_tape: fly the intruders from this tape when it holds a complete recording of
            the same intruder inputs, else fly them in JSBSim and record them to it (see
            :mod:`encounters.core.intruder_tape`; intruders with manoeuvres are always flown
            live). The run is the same, bit for bit, either way.
        keep_log: False when the caller keeps no log: a nominal run then skips perception and
            fusion (nothing else reads them: the nominal plan holds the route and its result
            carries no alert), so its log's estimate columns stay empty; its result is the
            same, bit for bit. A run with a companion process keeps its perception.
    """
    if policy not in POLICIES:
        raise VisafeSimError(f"unknown policy {policy!r}; allowed: {', '.join(POLICIES)}")
    wall_start = time.perf_counter()
    seeds = run_seeds(card.seed if seed is None else seed, run_index)
    flown = randomise(card, seeds.randomise)
    ic = initial_conditions(flown)
    limits = actuation_limits(flown)
    avoid_spec = flown.stack.avoidance
    avoidance = None  # the avoidance part (built in the run's try block), None for nominal

    rates = flown.rates
    physics_p = flown.period_ticks(rates.physics_hz)
    control_p = flown.period_ticks(rates.control_hz)
    fusion_p = flown.period_ticks(rates.fusion_hz)
    perception_p = flown.period_ticks(rates.perception_hz)
    latency_ticks = round(rates.perception_latency_s * TICK_HZ)
    end_tick = round(ic.duration_s * TICK_HZ)
    end_tick -= end_tick % physics_p

    site, wind = site_of(flown), wind_of(flown)
    intruders: list = []
    schedules: list[tuple[int, ScheduledFlight]] = []  # (intruder index, its schedule)
    tape = intruder_tape if not any(c.manoeuvre for c in flown.intruders) else None
    replaying = recording = False
    if tape is not None:
        turbulence_seeds = [seeds.intruder_turbulence_seed_of(k)
                            for k in range(len(flown.intruders))]
        key = tape_key((flown.intruders, ic.intruders, site, wind, physics_p, perception_p,
                        end_tick, turbulence_seeds))
        replaying = tape.can_replay(key)
        recording = not replaying
        if recording:
            tape.start_recording(key, len(flown.intruders))
            taped_steps = state_steps(end_tick, perception_p, physics_p)
    for k, (intr_card, start) in enumerate(zip(flown.intruders, ic.intruders, strict=True)):
        if replaying and tape is not None:
            intruders.append(ReplayedIntruder(tape, k))
            continue
        airframe = aircraft.load(intr_card.platform, site, wind, physics_p / TICK_HZ,
                                 seeds.intruder_turbulence_seed_of(k))
        airframe.reset(start.p_ned, start.v_ned, start.chi_rad)
        airframe.command_course(start.chi_rad, intr_card.speed_mps, float(-start.p_ned[2]))
        intruders.append(RecordingIntruder(airframe, tape, k, taped_steps)
                         if recording and tape is not None else airframe)
        if intr_card.manoeuvre:
            schedules.append((k, ScheduledFlight(airframe, segments_of(intr_card), start.chi_rad,
                                                 intr_card.speed_mps, float(-start.p_ned[2]))))
    n_int = len(intruders)
    windows_m = [flown.thresholds.encounter_window_m
                 or a.dimensions.reliable_detection_range_m for a in intruders]
    window_m = windows_m[0]
    # The stack's parts, built where the built-in ones always were (before the ownship: the
    # order of the components' set-up is kept, bit for bit); a part that fails to build ends
    # the run as STACK_FAULT once the ownship is at its start (the fault is raised there).
    perception = companion = None
    build_fault: StackError | None = None
    try:
        if policy == "visafe" and not flown.stack.companion.strip():
            avoidance = build("avoidance", avoid_spec, avoidance_setup(flown, limits))
        if flown.stack.companion.strip():
            from encounters.core.companion import Companion
            from encounters.core.perception.rig import camera_models

            rig = camera_models(flown)
            avoid_spec = f"companion {flown.stack.companion!r}"
            companion = Companion(flown.stack.companion, flown.stack.companion_timeout_s,
                                  flown.perception.mode, [rig[c] for c in flown.perception.cameras])
        perception = build_pipeline(flown, intruders[0].dimensions if n_int == 1
                                    else [a.dimensions for a in intruders],
                                    seeds.perception, latency_ticks,
                                    companion.tracker if companion is not None else None,
                                    companion.detector if companion is not None else None)
        if companion is not None:
            companion.start(avoidance_setup(flown, limits))
            avoidance = companion if policy == "visafe" else None
    except StackError as fault:
        build_fault = fault
    except BaseException:
        if companion is not None:  # no companion process outlives the run
            companion.close()
        raise

    nominal = NominalController(
        ic.chi_own_rad, flown.ownship.speed_mps, limits,
        kp_v=flown.controller.kp_v, kd_v=flown.controller.kd_v,
        kp_chi=flown.controller.kp_chi, kd_chi=flown.controller.kd_chi,
        p_route_ne=ic.p_own_ned[:2], lookahead_m=flown.controller.lookahead_m,
    )
    basis = cast(SetpointBasis, flown.controller.setpoint_basis)  # one of them: checked at load
    converter = SetpointConverter(control_p / TICK_HZ, basis=basis,
                                  limits=limits, z_ref_m=float(ic.p_own_ned[2]))
    converter.reset(flown.ownship.speed_mps, ic.chi_own_rad)
    metrics_of = [SeparationMetrics(flown.thresholds.nmac_horizontal_m,
                                    flown.thresholds.nmac_vertical_m, w) for w in windows_m]
    log = TrajectoryLog(columns_for(n_int))
    if policy == "visafe":
        log.metadata["cbf_variant"] = flown.cbf.variant
    estimates: list[IntruderEstimate] = []
    solve_times: list[float] = []
    active_steps = control_steps = infeasible_steps = clips = 0
    fail_safe_steps = 0  # control steps on the safety filter's fail-safe command
    h_max = -math.inf
    outcome_override: Outcome | None = None
    message = ""
    nan = math.nan

    try:
        ownship = (ownship_factory or embedded_ownship)(flown, seeds)
    except BaseException:
        for part in (perception, companion):  # no companion process outlives the run
            close = getattr(part, "close", None)
            if close is not None:
                close()
        raise
    autopilot = ownship.autopilot_version
    simulated_tick = 0  # the last tick the ownship and the metrics reached
    # nominal runs whose log nobody keeps: no perception or fusion (nothing reads them)
    sensing = policy != "nominal" or keep_log or companion is not None
    # an ownship that gives its state as plain floats (the embedded one) is read so at every
    # physics step; its odometry is built only at the ticks that read it (own None till then)
    own_floats: Callable[[], tuple[float, ...]] | None = getattr(ownship, "state_floats", None)
    try:
        ownship.reset(ic.p_own_ned, ic.v_own_ned, ic.chi_own_rad, 0)
        own_start = ownship.odometry()
        own: OwnshipOdometry | None = own_start
        # the intruder's truth: plain floats every physics tick (metrics, log); the
        # AircraftState only where perception needs one (it costs ~10 us to build)
        floats_of = [a.read_state_floats() for a in intruders]
        int_floats = floats_of[0]
        int_states: list[AircraftState] | None = None
        odo: Odometry | None = None
        own_p, own_v = own_start.p_ned.tolist(), own_start.v_ned.tolist()
        for m, f in zip(metrics_of, floats_of, strict=True):
            m.update(0.0, own_p, own_v, f[0:3], f[3:6])
        if build_fault is not None:
            raise build_fault
        assert perception is not None  # built, or build_fault was raised
        for tick in _event_ticks(end_tick, (perception_p, fusion_p, control_p, physics_p)):
            t = tick / TICK_HZ
            if tick % perception_p == 0 and (sensing or on_frame is not None):
                if int_states is None:
                    int_states = [a.state() for a in intruders]
                own = own or ownship.odometry()
                own_truth = _own_state(own)
                if sensing:
                    perception.sense(tick, t, own_truth, int_states)
                if on_frame is not None:
                    on_frame(t, own_truth, int_states)
            if sensing and tick % fusion_p == 0:
                own = own or ownship.odometry()
                odo = odo or _odometry(own)
                estimates = perception.estimates(tick, t, odo)
            if tick % control_p == 0:
                own = own or ownship.odometry()
                odo = odo or _odometry(own)
                u_nom = nominal.command(odo)
                h = bound = slack = nan
                active = fail_safe = False
                if avoidance is not None:
                    certified = check_avoidance_command(avoid_spec, call_part(
                        "avoidance", avoid_spec, avoidance.certify, estimates, odo, u_nom, t))
                    u_safe = np.asarray(certified.u_safe, dtype=float)
                    diag = _diagnostics(certified.detail)
                    if estimates and diag is not None:
                        h = max(diag[0], default=nan)
                        bound = max(diag[1], default=nan)
                        slack = max(diag[2], default=0.0)
                        h_max = max(h_max, h)
                        solve_times.append(diag[4])
                    active = bool(certified.active)
                    active_steps += active
                    infeasible_steps += diag is not None and not diag[3]
                    fail_safe = certified.status.startswith("fail_safe:")
                    fail_safe_steps += fail_safe
                else:
                    u_safe = u_nom
                control_steps += 1
                command = converter.convert(u_safe, odo)
                ownship.send_setpoint(VelocitySetpoint(command.v_ned, command.yaw_rate_rad_s), tick)
                # the embedded ownship says what it clipped; an ArduPilot SITL clips inside the
                # autopilot and does not say (its runs count 0)
                result: object = getattr(ownship, "last_command_result", None)
                clips += bool(getattr(result, "clipped", False))
                est = estimates[0] if estimates else None
                own_p, own_v = own.p_ned.tolist(), own.v_ned.tolist()
                rel_n, rel_e = int_floats[0] - own_p[0], int_floats[1] - own_p[1]
                d_true = math.hypot(rel_n, rel_e)
                d_dot_true = (rel_n * (int_floats[3] - own_v[0])
                              + rel_e * (int_floats[4] - own_v[1])) / max(d_true, 1e-9)
                extra: tuple[float, ...] = ()
                if n_int > 1:
                    extra = (*_truth_columns(floats_of[1:], own_p, own_v),
                             float(len(estimates)))
                log.append((
                    t, *own_p, *own_v, *own.euler_rad.tolist(),
                    *int_floats[0:6], int_floats[8],
                    d_true, d_dot_true,
                    float(est is not None),
                    est.d_m if est else nan, est.theta_rad if est else nan,
                    est.d_dot_mps if est else nan, est.theta_dot_rad_s if est else nan,
                    float(u_nom[0]), float(u_nom[1]), float(u_safe[0]), float(u_safe[1]),
                    h, bound, float(active), slack, float(fail_safe),
                    *command.v_ned, command.yaw_rate_rad_s, *extra,
                ))
            if tick % physics_p == 0:
                if schedules:
                    own_pv = (*own_p, *own_v)
                    for k, flight in schedules:
                        flight.update(t, own_pv, floats_of[k])
                for airframe in intruders:
                    airframe.step()
                ownship.advance_to(tick + physics_p)
                if own_floats is None:
                    own = ownship.odometry()
                    own_p, own_v = own.p_ned.tolist(), own.v_ned.tolist()
                else:
                    own = None
                    own_f = own_floats()
                    own_p, own_v = list(own_f[0:3]), list(own_f[3:6])
                odo = None
                floats_of = [a.read_state_floats() for a in intruders]
                int_floats = floats_of[0]
                int_states = None
                t_next = (tick + physics_p) / TICK_HZ
                for m, f in zip(metrics_of, floats_of, strict=True):
                    m.update(t_next, own_p, own_v, f[0:3], f[3:6])
                simulated_tick = tick + physics_p
    except OwnshipFault as fault:
        outcome_override = Outcome.AUTOPILOT_FAULT
        message = f"{fault.kind.value}: {fault}"
    except StackError as fault:
        outcome_override = Outcome.STACK_FAULT
        message = str(fault)
    finally:
        autopilot = ownship.autopilot_version  # a SITL knows its version once connected
        ownship.close()
        link_stats = _link_stats(ownship)
        for part in (perception, avoidance if avoidance is not companion else None, companion):
            close = getattr(part, "close", None)
            if close is not None:
                close()

    if tape is not None and recording and outcome_override is None and simulated_tick == end_tick:
        tape.complete = True
    elif tape is not None and replaying:
        tape.replays += 1
    summaries = [m.summary() for m in metrics_of]
    worst = min(range(n_int), key=lambda k: (summaries[k].separation_min_m, k))
    summary = summaries[worst]
    d_thr = flown.cbf.d_thr_m
    loss = summary.separation_min_m < d_thr
    per_intruder: tuple[IntruderResult, ...] = ()
    if n_int > 1:
        per_intruder = tuple(
            IntruderResult(
                index=k, platform=flown.intruders[k].platform,
                separation_min_m=s.separation_min_m, t_cpa_s=s.t_cpa_s,
                vertical_separation_at_cpa_m=s.vertical_separation_at_cpa_m,
                p_own_cpa_ned=s.p_own_cpa_ned, p_int_cpa_ned=s.p_int_cpa_ned,
                nmac=s.nmac, loss_of_separation=s.separation_min_m < d_thr,
                hroc_mps=s.hroc_mps, encounter_window_m=windows_m[k],
                miss_distance_nominal_m=ic.intruders[k].miss_distance_m,
                t_cpa_nominal_s=ic.intruders[k].t_cpa_s,
            )
            for k, s in enumerate(summaries))
        window_m = windows_m[worst]
    nmac = any(s.nmac for s in summaries)
    if outcome_override is not None:
        outcome = outcome_override
    elif nmac:
        outcome = Outcome.NMAC
    elif loss:
        outcome = Outcome.LOSS_OF_SEPARATION
    elif infeasible_steps:
        outcome = Outcome.INFEASIBLE
    elif any(s.closing_at_end for s in summaries):
        outcome = Outcome.TIMEOUT
    else:
        outcome = Outcome.CLEAR
    result = EncounterResult(
        card_id=card.id,
        run_index=run_index,
        seed=seeds.seed,
        policy=policy,
        perception=flown.perception.mode,
        autopilot=autopilot,
        outcome=outcome,
        separation_min_m=summary.separation_min_m,
        t_cpa_s=summary.t_cpa_s,
        vertical_separation_at_cpa_m=summary.vertical_separation_at_cpa_m,
        p_own_cpa_ned=summary.p_own_cpa_ned,
        p_int_cpa_ned=summary.p_int_cpa_ned,
        nmac=nmac,
        loss_of_separation=loss,
        hroc_mps=summary.hroc_mps,
        d_thr_m=d_thr,
        nmac_horizontal_m=flown.thresholds.nmac_horizontal_m,
        nmac_vertical_m=flown.thresholds.nmac_vertical_m,
        encounter_window_m=window_m,
        miss_distance_nominal_m=ic.intruders[worst].miss_distance_m,
        t_cpa_nominal_s=ic.intruders[worst].t_cpa_s,
        duration_s=simulated_tick / TICK_HZ,
        cbf_active_fraction=active_steps / control_steps if control_steps else 0.0,
        qp_infeasible_steps=infeasible_steps,
        h_max=h_max if math.isfinite(h_max) else None,
        setpoint_clips=clips,
        message=message,
        fail_safe_steps=fail_safe_steps,
        intruders=per_intruder,
        worst_intruder=worst,
        standards=run_standards(flown, log, policy),
    )
    return EncounterRun(result, log, flown, ic, time.perf_counter() - wall_start,
                        np.asarray(solve_times), perception, link_stats)
