"""Real-time factor of each airframe's step at 120 Hz (JSBSim + motor model + controller).

``run(quick)`` returns rows {"benchmark", "value", "unit", "note"}; the median of several
repeats of a fixed flight (trimmed cruise, then a velocity/course change) per airframe.
Run directly: ``python3 benchmarks/bench_airframes.py [--quick]``.
"""

from __future__ import annotations

import importlib
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aircraft.geodesy import Site  # noqa: E402
from aircraft.wind import Wind  # noqa: E402

DT = 1.0 / 120.0
SITE = Site("Nardo Airfield", 40.583401, -79.899775, 300.0)
GOAL_RTF = 200.0


def _time_airframe(cls: type, speed: float, steps: int, velocity: bool) -> tuple[float, float]:
    """(wall s, CPU s of this process) for ``steps`` steps after a trimmed reset.

    A 90 deg change of course (velocity + 20 deg/s yaw-rate setpoint for the ownship, course
    hold for the intruders) in a 3 m/s wind: the controller works, it does not just cruise.
    """
    ac = cls(SITE, Wind(from_deg=270.0, speed_mps=3.0), DT)
    ac.reset(np.array([0.0, 0.0, -60.0]), np.array([speed, 0.0, 0.0]), 0.0)
    if velocity:
        ac.command_velocity(np.array([0.0, speed, 0.0]), math.radians(20.0))
    else:
        ac.command_course(math.pi / 2, speed, 60.0)
    t0 = time.perf_counter()
    c0 = time.process_time()
    for _ in range(steps):
        ac.step()
    return time.perf_counter() - t0, time.process_time() - c0


def run(quick: bool) -> list[dict]:
    """Benchmark rows: real-time factor (x real time) and microseconds per step."""
    cases = [
        ("m600", "aircraft.multirotor", "M600Intruder", 10.0, False),
        ("x6", "aircraft.multirotor", "X6Ownship", 10.0, True),
    ]
    try:
        importlib.import_module("aircraft.vtol")
        cases.append(("vtol", "aircraft.vtol", "VtolQuadplane", 25.0, False))
    except Exception:  # noqa: BLE001 - the VTOL may not exist (yet)
        pass
    steps = 1200 if quick else 6000
    repeats = 3 if quick else 5
    rows: list[dict] = []
    for name, module, clsname, speed, velocity in cases:
        try:
            cls = getattr(importlib.import_module(module), clsname)
            times = [_time_airframe(cls, speed, steps, velocity) for _ in range(repeats)]
        except Exception as exc:  # noqa: BLE001 - report, do not crash the suite
            rows.append(
                {
                    "benchmark": f"airframe_rtf_{name}",
                    "value": float("nan"),
                    "unit": "x real time",
                    "note": f"failed: {exc!r}",
                }
            )
            continue
        per_step = statistics.median(t[0] for t in times) / steps
        cpu_step = statistics.median(t[1] for t in times) / steps
        rtf = DT / per_step
        note = (
            f"median of {repeats} x {steps} steps at 120 Hz, JSBSim + rotors + controller; "
            f"goal >= {GOAL_RTF:.0f}x"
        )
        if rtf < GOAL_RTF:
            note += " (below goal on this run: see the CPU-time row; the machine may be loaded)"
        rows.append(
            {"benchmark": f"airframe_rtf_{name}", "value": rtf, "unit": "x real time", "note": note}
        )
        rows.append(
            {
                "benchmark": f"airframe_step_us_{name}",
                "value": per_step * 1e6,
                "unit": "us/step",
                "note": f"wall clock, median of {repeats} repeats",
            }
        )
        rows.append(
            {
                "benchmark": f"airframe_rtf_cpu_{name}",
                "value": DT / cpu_step,
                "unit": "x real time",
                "note": "CPU time of this process (robust against other load on a shared machine)",
            }
        )
    return rows


if __name__ == "__main__":
    for row in run("--quick" in sys.argv):
        print(f"{row['benchmark']:28s} {row['value']:10.1f} {row['unit']:12s} {row['note']}")
