"""Lockstep SITL real-time factor (truth and rendered perception) beside free-running SITL.

Needs ``VISAFE_ARDUCOPTER`` (else the rows say n/a). Both autopilots fly E1 nominal, truth
perception, one run each (``--quick`` and full run the same: a SITL boot costs ~20-40 s).
The clock starts when ``reset`` returns (SITL booted, airborne, at the start point) and stops
at ``close``: real-time factor = encounter seconds / wall seconds of the loop. The lockstep
row also gives a CPU-bound factor, encounter seconds / (CPU seconds of this process + of the
SITL process) in the same window: what a machine with a free core each would reach, since
the wall figure on a shared machine is mostly the other jobs' share (load average noted).
The free-running SITL runs at ``--speedup`` 10 (the CLI default); its factor cannot exceed
the speed-up, and it follows SITL's clock, not the loop's.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from sitl.ownship import TICK_HZ, OwnshipOdometry, VelocitySetpoint


def _cpu_s(pid: int | None) -> float:
    """User + system CPU seconds of a process (0 if unknown)."""
    if pid is None:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Timed:
    """Wraps an Ownship: times the loop from the end of reset to close."""

    def __init__(self, inner) -> None:  # noqa: ANN001
        self.inner = inner
        self.wall0 = self.cpu0 = self.sitl0 = 0.0
        self.tick0 = self.last_tick = 0
        self.wall_s = self.cpu_s = self.sitl_cpu_s = 0.0

    @property
    def autopilot_version(self) -> str:
        return self.inner.autopilot_version

    def _pid(self) -> int | None:
        proc = getattr(self.inner, "process", None)
        return None if proc is None else proc.pid

    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float, tick: int) -> None:
        self.inner.reset(p_ned, v_ned, yaw_rad, tick)
        self.tick0 = self.last_tick = tick
        self.wall0, self.cpu0, self.sitl0 = time.perf_counter(), time.process_time(), _cpu_s(
            self._pid())

    def send_setpoint(self, setpoint: VelocitySetpoint, tick: int) -> object:
        return self.inner.send_setpoint(setpoint, tick)

    def advance_to(self, tick: int) -> None:
        self.inner.advance_to(tick)
        self.last_tick = tick

    def odometry(self) -> OwnshipOdometry:
        return self.inner.odometry()

    def close(self) -> None:
        if not self.wall_s and self.wall0:
            self.wall_s = time.perf_counter() - self.wall0
            self.cpu_s = time.process_time() - self.cpu0
            self.sitl_cpu_s = _cpu_s(self._pid()) - self.sitl0
        self.inner.close()

    @property
    def sim_s(self) -> float:
        return (self.last_tick - self.tick0) / TICK_HZ


def _fly(autopilot: str, instance: int, perception: str = "truth",
         policy: str = "nominal") -> _Timed:
    from encounters.core.autopilots import ownship_factory
    from encounters.core.cards import load_card
    from encounters.core.loop import run_encounter

    base = ownship_factory(autopilot, None, None, 10.0, instance)
    made: list[_Timed] = []

    def factory(card, seeds):  # noqa: ANN001, ANN202
        made.append(_Timed(base(card, seeds)))
        return made[-1]

    card = load_card("E1", [f"perception.mode={perception}"])
    run = run_encounter(card, policy=policy, run_index=0, ownship_factory=factory)
    close = getattr(run.perception, "close", None)
    if close is not None:
        close()
    return made[-1]


def run(quick: bool) -> list[dict]:
    del quick  # one run each either way
    if not os.environ.get("VISAFE_ARDUCOPTER"):
        return [{"benchmark": "lockstep SITL E1 real-time factor", "value": "n/a", "unit": "",
                 "note": "VISAFE_ARDUCOPTER not set"}]
    rows = []
    load0 = os.getloadavg()[0]
    lock = _fly("ardupilot-lockstep", 21)
    load1 = os.getloadavg()[0]
    cpu = lock.cpu_s + lock.sitl_cpu_s
    rows.append({"benchmark": "lockstep SITL E1 nominal truth, real-time factor",
                 "value": lock.sim_s / lock.wall_s, "unit": "x real time",
                 "note": f"{lock.sim_s:.0f} s in {lock.wall_s:.1f} s wall, load {load0:.1f}-{load1:.1f}"})
    rows.append({"benchmark": "lockstep SITL E1 nominal truth, CPU-bound factor",
                 "value": lock.sim_s / cpu if cpu > 0 else float("nan"), "unit": "x real time",
                 "note": f"CPU: loop+physics {lock.cpu_s:.1f} s, SITL {lock.sitl_cpu_s:.1f} s"})
    rend = _fly("ardupilot-lockstep", 23, perception="rendered", policy="visafe")
    load_r = os.getloadavg()[0]
    rows.append({"benchmark": "lockstep SITL E1 visafe rendered (2 cameras at 8 Hz), "
                              "real-time factor",
                 "value": rend.sim_s / rend.wall_s, "unit": "x real time",
                 "note": f"{rend.sim_s:.0f} s in {rend.wall_s:.1f} s wall (renderer, detector, "
                         f"fusion, CBF on the lockstep clock), load {load_r:.1f}; CPU loop "
                         f"{rend.cpu_s:.1f} s, SITL {rend.sitl_cpu_s:.1f} s"})
    free = _fly("ardupilot", 22)
    load2 = os.getloadavg()[0]
    rows.append({"benchmark": "free-running SITL (speed-up 10) E1 nominal truth, real-time factor",
                 "value": free.sim_s / free.wall_s, "unit": "x real time",
                 "note": f"{free.sim_s:.0f} s in {free.wall_s:.1f} s wall, load {load2:.1f}; "
                         f"CPU loop {free.cpu_s:.1f} s, SITL {free.sitl_cpu_s:.1f} s"})
    return rows
