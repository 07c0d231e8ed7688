"""TEST DOUBLE of encounters.core.loop.run_encounter for the batch/store/checks tests.

It flies nothing: it draws the card's randomised plan with the real seeding rule and makes up
a deterministic result from it (nominal: separation = nominal miss distance; ViSafe: the miss
distance plus a seeded push-out), so that batches are fast and their results depend only on
the task identity. It takes the flight-group arguments (``intruder_tape``, ``keep_log``) and
ignores them, so that batches group its flights as they group the real loop's. Behaviour
switches, through environment variables (inherited by spawned workers):

- RUN_DOUBLE_SLEEP_S: sleep this long per run (to kill a batch mid-way);
- RUN_DOUBLE_FAIL_INDEX: raise RuntimeError for this run index;
- RUN_DOUBLE_FAIL_FLAG: raise RuntimeError while this file exists;
- RUN_DOUBLE_DIE_INDEX: os._exit(1) the worker on this run index (a dying worker);
- RUN_DOUBLE_DIE_POLICY: with RUN_DOUBLE_DIE_INDEX, die only on this policy's run;
- RUN_DOUBLE_NOMINAL_WEATHER: let the nominal result depend on the weather.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from encounters.core.cards import Card
from encounters.core.results import EncounterResult, Outcome
from encounters.core.seeding import randomise, run_seeds
from encounters.core.trajectory_log import COLUMNS, TrajectoryLog

RUN_FUNCTION = "tests.unit.encounters.run_double:fake_run_encounter"


@dataclass(frozen=True)
class FakeRun:
    result: EncounterResult
    log: TrajectoryLog
    card: Card
    wall_time_s: float


WEATHER_PENALTY = {"light_fog": 6.0, "low_contrast_rain": 5.0, "dusk": 3.0, "haze": 2.0}


def fake_run_encounter(card: Card, policy: str = "nominal", run_index: int = 0,
                       seed: int | None = None, intruder_tape: object = None,
                       keep_log: bool = True) -> FakeRun:
    start = time.perf_counter()
    if os.environ.get("RUN_DOUBLE_SLEEP_S"):
        time.sleep(float(os.environ["RUN_DOUBLE_SLEEP_S"]))
    if os.environ.get("RUN_DOUBLE_FAIL_INDEX") == str(run_index):
        raise RuntimeError(f"double failure on run {run_index}")
    flag = os.environ.get("RUN_DOUBLE_FAIL_FLAG")
    if flag and Path(flag).exists():
        raise RuntimeError("double failure while the flag file exists")
    if os.environ.get("RUN_DOUBLE_DIE_INDEX") == str(run_index) \
            and os.environ.get("RUN_DOUBLE_DIE_POLICY", policy) == policy:
        os._exit(1)
    seeds = run_seeds(card.seed if seed is None else seed, run_index)
    flown = randomise(card, seeds.randomise)
    miss = flown.intruder.miss_distance_m
    if policy == "visafe":
        push = float(seeds.perception.uniform(0.0, 25.0))
        push -= WEATHER_PENALTY.get(flown.environment.weather, 0.0)
        if flown.intruder.horizon == "below":
            push -= 8.0
        sep = miss + max(push, 0.0)
    else:
        sep = miss
        if os.environ.get("RUN_DOUBLE_NOMINAL_WEATHER"):
            sep += WEATHER_PENALTY.get(flown.environment.weather, 0.0)
    closure = -(flown.ownship.speed_mps + flown.intruder.speed_mps)
    hroc = closure * (0.7 if policy == "visafe" else 1.0)
    nmac = sep < flown.thresholds.nmac_horizontal_m
    loss = sep < flown.cbf.d_thr_m
    outcome = Outcome.NMAC if nmac else Outcome.LOSS_OF_SEPARATION if loss else Outcome.CLEAR
    t_cpa = flown.intruder.time_to_cpa_s
    log = TrajectoryLog()
    for i in range(5):
        t = i * t_cpa / 4
        row = [math.nan] * len(COLUMNS)
        row[COLUMNS.index("t_s")] = t
        values = {"own_n": 10.0 * t, "own_e": 0.0, "own_d": -30.0,
                  "int_n": 10.0 * (2 * t_cpa - t), "int_e": -sep, "int_d": -40.0,
                  "d_true_m": float(np.hypot(10.0 * (2 * t_cpa - 2 * t), sep)),
                  "cbf_h": -1.0 + i * 0.3, "cbf_bound": 0.0,
                  "est_valid": 1.0, "cbf_active": float(i > 2)}
        for name, value in values.items():
            row[COLUMNS.index(name)] = value
        log.append(tuple(row))
    result = EncounterResult(
        card_id=card.id, run_index=run_index, seed=seeds.seed, policy=policy,
        perception=flown.perception.mode, autopilot="run-double", outcome=outcome,
        separation_min_m=sep, t_cpa_s=t_cpa, vertical_separation_at_cpa_m=10.0,
        p_own_cpa_ned=[10.0 * t_cpa, 0.0, -30.0], p_int_cpa_ned=[10.0 * t_cpa, -sep, -40.0],
        nmac=nmac, loss_of_separation=loss, hroc_mps=hroc, d_thr_m=flown.cbf.d_thr_m,
        nmac_horizontal_m=flown.thresholds.nmac_horizontal_m,
        nmac_vertical_m=flown.thresholds.nmac_vertical_m, encounter_window_m=287.0,
        miss_distance_nominal_m=miss, t_cpa_nominal_s=t_cpa, duration_s=t_cpa + 10.0,
        cbf_active_fraction=0.2 if policy == "visafe" else 0.0, qp_infeasible_steps=0,
        h_max=0.5 if policy == "visafe" else None, setpoint_clips=0,
    )
    return FakeRun(result, log, flown, time.perf_counter() - start)
