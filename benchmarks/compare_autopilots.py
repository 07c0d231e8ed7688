"""Embedded ownship vs ArduPilot SITL, side by side on the same cards and seeds.

``VISAFE_ARDUCOPTER=/path/to/arducopter python3 -m benchmarks.compare_autopilots [--runs N]``
flies run indices 0..N-1 of E1-E5 with both policies on both autopilots (SITL at speed-up 10)
and prints a markdown table of separation minimum and HROC, plus the 0 -> 10 m/s GUIDED step
response of each autopilot (10/50/90 % times), measured the same way for both.
"""

from __future__ import annotations

import argparse
import os
import statistics

import numpy as np

from encounters.core.autopilots import ownship_factory
from encounters.core.cards import load_card
from encounters.core.loop import run_encounter
from sitl.ownship import TICK_HZ, VelocitySetpoint

CARDS = ("E1-above", "E2-above", "E3-above", "E4", "E5")


def step_response(ownship) -> tuple[float, float, float]:  # noqa: ANN001
    """10/50/90 % times of a 0 -> 10 m/s north step after ``reset`` at rest at 30 m, s.

    The SITL ownship's reset flies to the start point (it cannot be placed), so its step
    starts from whatever residual motion that leaves; the embedded one starts at rest.
    """
    ownship.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0, 0)
    times, speeds = [], []
    tick = 0
    step = TICK_HZ // 50
    while tick < 12 * TICK_HZ:
        ownship.send_setpoint(VelocitySetpoint(np.array([10.0, 0.0, 0.0]), 0.0), tick)
        tick += step
        ownship.advance_to(tick)
        o = ownship.odometry()
        times.append(tick / TICK_HZ)
        speeds.append(float(o.v_ned[0]))
    t, v = np.array(times), np.array(speeds)
    return tuple(float(np.interp(f * 10.0, v, t)) for f in (0.1, 0.5, 0.9))  # type: ignore[return-value]


def main() -> int:
    parser = argparse.ArgumentParser(prog="python3 -m benchmarks.compare_autopilots")
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--speedup", type=float, default=10.0)
    args = parser.parse_args()
    sitl = ownship_factory("ardupilot", None, None, args.speedup)
    embedded = ownship_factory("embedded")
    print("| card | policy | separation min, embedded (m) | separation min, SITL (m) | "
          "HROC embedded (m/s) | HROC SITL (m/s) | outcome embedded / SITL |")
    print("|---|---|---:|---:|---:|---:|---|")
    for card_id in CARDS:
        card = load_card(card_id)
        for policy in ("nominal", "visafe"):
            rows = {}
            for name, factory in (("embedded", embedded), ("sitl", sitl)):
                res = [run_encounter(card, policy, i, ownship_factory=factory).result
                       for i in range(args.runs)]
                rows[name] = res
            e, s = rows["embedded"], rows["sitl"]
            med = statistics.median
            print(f"| {card_id} | {policy} | {med(r.separation_min_m for r in e):.1f} | "
                  f"{med(r.separation_min_m for r in s):.1f} | "
                  f"{med(r.hroc_mps for r in e):.2f} | {med(r.hroc_mps for r in s):.2f} | "
                  f"{'/'.join(sorted({r.outcome.value for r in e}))} / "
                  f"{'/'.join(sorted({r.outcome.value for r in s}))} |", flush=True)
    card = load_card("E1")
    for name, factory in (("embedded", embedded), ("sitl", sitl)):
        from encounters.core.seeding import run_seeds

        ownship = factory(card, run_seeds(0, 0))
        try:
            t10, t50, t90 = step_response(ownship)
        finally:
            ownship.close()
        print(f"step 0 -> 10 m/s, {name}: 10/50/90 % at {t10:.2f} / {t50:.2f} / {t90:.2f} s")
    print("reference (ArduCopter SITL, shared/reference): 0.77 / 2.38 / 4.57 s")
    print(f"binary: {os.environ.get('VISAFE_ARDUCOPTER')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
