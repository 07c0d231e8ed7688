"""Encounter loop cost: runs per second of E1 (truth perception, embedded ownship), and the
ratio of the whole loop's cost to the bare JSBSim stepping of the same runs (same process)."""

from __future__ import annotations

import statistics
import time

import aircraft
from encounters.core.cards import TICK_HZ, load_card
from encounters.core.geometry import initial_conditions
from encounters.core.loop import run_encounter, site_of, wind_of
from encounters.core.seeding import randomise, run_seeds


def _bare_jsbsim(card, run_index: int) -> float:
    """Wall time of stepping the same two airframes for the same duration, no loop around them."""
    seeds = run_seeds(card.seed, run_index)
    flown = randomise(card, seeds.randomise)
    ic = initial_conditions(flown)
    period = card.period_ticks(card.rates.physics_hz)
    site, wind = site_of(flown), wind_of(flown)
    intruder = aircraft.load(flown.intruder.platform, site, wind, period / TICK_HZ)
    ownship = aircraft.load("x6", site, wind, period / TICK_HZ)
    intruder.reset(ic.p_int_ned, ic.v_int_ned, ic.chi_int_rad)
    intruder.command_course(ic.chi_int_rad, flown.intruder.speed_mps, -ic.p_int_ned[2])
    ownship.reset(ic.p_own_ned, ic.v_own_ned, ic.chi_own_rad)
    ownship.command_velocity(ic.v_own_ned, 0.0)
    steps = round(ic.duration_s * TICK_HZ) // period
    start = time.perf_counter()
    for _ in range(steps):
        intruder.step()
        ownship.step()
    return time.perf_counter() - start


def run(quick: bool) -> list[dict]:
    card = load_card("E1")
    n = 3 if quick else 10
    loop_times, bare_times, sim_s = [], [], []
    for i in range(n):
        start = time.perf_counter()
        r = run_encounter(card, policy="nominal", run_index=i)
        loop_times.append(time.perf_counter() - start)
        sim_s.append(r.result.duration_s)
        bare_times.append(_bare_jsbsim(card, i))
    med_loop = statistics.median(loop_times)
    med_bare = statistics.median(bare_times)
    rows = [
        {"benchmark": "E1 nominal, truth, embedded ownship", "value": 1.0 / med_loop,
         "unit": "runs/s", "note": f"median of {n}; {statistics.median(sim_s):.0f} s simulated per run"},
        {"benchmark": "E1 loop real-time factor", "value": statistics.median(sim_s) / med_loop,
         "unit": "x real time", "note": "simulated s per wall s"},
        {"benchmark": "E1 loop / bare JSBSim stepping", "value": med_loop / med_bare, "unit": "ratio",
         "note": f"bare = both airframes stepped, median {med_bare * 1e3:.0f} ms"},
    ]
    try:
        t0 = time.perf_counter()
        run_encounter(card, policy="visafe", run_index=0)
        rate = 1.0 / (time.perf_counter() - t0)
        rows.append({"benchmark": "E1 visafe, truth, embedded ownship", "value": rate,
                     "unit": "runs/s", "note": "one run"})
    except Exception as exc:  # noqa: BLE001
        rows.append({"benchmark": "E1 visafe", "value": "n/a", "unit": "", "note": repr(exc)[:80]})
    return rows
