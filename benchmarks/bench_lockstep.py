"""Lockstep SITL real-time factor (truth and rendered perception) beside free-running SITL.

Needs ``VISAFE_ARDUCOPTER`` (else the rows say n/a). The clock starts when ``reset`` returns
(SITL booted, airborne, at the start point) and stops at ``close``: real-time factor =
encounter seconds / wall seconds of the loop; the CPU-bound factor is encounter seconds /
(CPU seconds of this process + of the SITL process) in the same window: what a machine with
a free core each would reach (the wall figure on a shared machine is partly the other jobs'
share; load averages noted).

- E1 nominal truth, FLIGHTS flights (3 with ``--quick``), each a process of its own
  (``benchmarks/compare_lockstep_rtf.py --json``): the median real-time factor, with the
  flights' range. With ``BENCH_BASELINE_TREE`` (another checkout, e.g. ``git worktree add
  --detach /tmp/base COMMIT``; it may have the compiled build of its own sources in its
  ``.compiled``) the same flights of that tree, alternated with this tree's, and the ratio of
  the medians.
- The per-frame budget: one more flight of this tree with the counters on
  (``--timed``: ~1 us per frame of their own), CPU per 800 Hz frame of this process split
  into the physics frame, the loop thread's receive and send system calls, the MAVLink
  deliveries, the rest of the loop thread and the other threads (DroneKit, the pty relay),
  SITL's own (all its threads), and the wall time per frame; against BUDGET_US, the
  budget of both processes for 10x real time (they alternate in lockstep).
- Not with ``--quick``: E1 ViSafe with rendered perception (lockstep) and the free-running
  SITL (``--speedup`` 10, the CLI default: its factor cannot exceed the speed-up, and it
  follows SITL's clock, not the loop's), one flight each.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sitl.ownship import TICK_HZ, OwnshipOdometry, VelocitySetpoint

FLIGHTS = 5
"""E1 nominal truth flights per tree (3 with --quick)."""
BUDGET_US = 125.0
"""CPU per 800 Hz frame of both processes together for 10x real time, us."""
INSTANCE = 21
"""SITL instance of the flights (ports + 10 * instance)."""
HERE = Path(__file__).resolve().parent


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


def _flight(tree: Path, timed: bool = False) -> dict:
    """One E1 nominal truth flight of a tree in a process of its own (compare_lockstep_rtf)."""
    cmd = [sys.executable, str(HERE / "compare_lockstep_rtf.py"), str(INSTANCE), "--json"]
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(cmd + (["--timed"] if timed else []), cwd=tree, env=env,
                         capture_output=True, text=True, timeout=600)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        raise RuntimeError(f"lockstep flight of {tree} failed (exit {out.returncode}): "
                           f"{out.stderr.strip().splitlines()[-1:] or out.stdout[-300:]}")
    return json.loads(lines[-1])


def _rtf(f: dict) -> float:
    return f["sim_s"] / f["wall_s"]


def _us(seconds: float, f: dict) -> float:
    return seconds / f["frames"] * 1e6


def _flights_rows(label: str, flights: list[dict]) -> list[dict]:
    rtf = [_rtf(f) for f in flights]
    bound = [f["sim_s"] / (f["cpu_s"] + f["sitl_cpu_s"]) for f in flights]
    own = [_us(f["cpu_s"], f) for f in flights]
    sitl = [_us(f["sitl_cpu_s"], f) for f in flights]
    loads = [x for f in flights for x in f["load"]]
    note = (f"{label} ({flights[0]['path']} physics path); median of {len(flights)} flights, "
            f"range {min(rtf):.2f}-{max(rtf):.2f}; {flights[0]['sim_s']:.0f} s each; load "
            f"{min(loads):.1f}-{max(loads):.1f}")
    return [
        {"benchmark": f"lockstep SITL E1 nominal truth, real-time factor, {label}",
         "value": statistics.median(rtf), "unit": "x real time", "note": note},
        {"benchmark": f"lockstep SITL E1 nominal truth, CPU-bound factor, {label}",
         "value": statistics.median(bound), "unit": "x real time",
         "note": f"range {min(bound):.2f}-{max(bound):.2f}"},
        {"benchmark": f"lockstep CPU per frame, this process, {label}",
         "value": statistics.median(own), "unit": "us/frame",
         "note": f"range {min(own):.1f}-{max(own):.1f}; 800 Hz frames"},
        {"benchmark": f"lockstep CPU per frame, SITL, {label}",
         "value": statistics.median(sitl), "unit": "us/frame",
         "note": f"range {min(sitl):.1f}-{max(sitl):.1f}; ArduCopter, all threads"},
    ]


def _budget_rows(f: dict) -> list[dict]:
    """The per-frame budget of one timed flight (see the module docstring)."""
    recv_ns, frame_ns, send_ns = f["physics_ns"]
    n_deliv, deliv_ns = f["deliveries"]
    main = _us(f["main_s"], f)
    frame, syscalls, deliv = _us(frame_ns * 1e-9, f), _us((recv_ns + send_ns) * 1e-9, f), \
        _us(deliv_ns * 1e-9, f)
    rest = main - frame - syscalls - deliv
    others = {k: _us(v, f) for k, v in f["threads_s"].items() if k != "MainThread"}
    mav = sum(v for k, v in others.items() if "mavlink" in k or "relay" in k)
    other = sum(others.values()) - mav
    own = _us(f["cpu_s"], f)
    sitl = _us(f["sitl_cpu_s"], f)
    sitl_threads = ", ".join(f"{k} {_us(v, f):.1f}" for k, v in
                             sorted(f["sitl_threads_s"].items(), key=lambda kv: -kv[1]) if v)
    wall = _us(f["wall_s"], f)
    both = own + sitl
    verdict = "within" if both <= BUDGET_US else "over"
    per = (f"{deliv_ns / n_deliv / 1e3:.0f} us each" if n_deliv else "none")
    note0 = f"timed flight ({f['path']}), {_rtf(f):.2f}x real time, load {f['load'][0]:.1f}"
    row = "lockstep budget per frame: "
    return [
        {"benchmark": row + "physics frame (handle_datagram)", "value": frame,
         "unit": "us/frame", "note": f"{note0}; servo parse, X6 JSBSim step, JSON reply"},
        {"benchmark": row + "receive + send system calls (loop thread)", "value": syscalls,
         "unit": "us/frame", "note": f"recvfrom {_us(recv_ns * 1e-9, f):.1f} (kernel work, "
                                      f"blocking and waking), sendto {_us(send_ns * 1e-9, f):.1f}"},
        {"benchmark": row + "MAVLink deliveries (loop thread)", "value": deliv, "unit": "us/frame",
         "note": f"{n_deliv} setpoints, {per}: encode, write into SITL's pty at the next "
                 "frame, wait until it is in SITL's input"},
        {"benchmark": row + "rest of the loop thread", "value": rest, "unit": "us/frame",
         "note": "encounter loop (compiled), intruder JSBSim, odometry, frame stepping, counters"},
        {"benchmark": row + "MAVLink threads (DroneKit reader + writer, pty relay)", "value": mav,
         "unit": "us/frame", "note": ", ".join(f"{k} {v:.1f}" for k, v in others.items()
                                                if v and ("mavlink" in k or "relay" in k))
                                      + (f"; other threads {other:.1f}" if other else "")},
        {"benchmark": row + "this process in all", "value": own, "unit": "us/frame",
         "note": f"loop thread {main:.1f} + other threads {sum(others.values()):.1f}"},
        {"benchmark": row + "SITL (ArduCopter, all threads)", "value": sitl, "unit": "us/frame",
         "note": sitl_threads or "per-thread CPU not readable"},
        {"benchmark": row + "both processes", "value": both, "unit": "us/frame",
         "note": f"budget for 10x: {BUDGET_US:g} us: {verdict} it"},
        {"benchmark": row + "wall time", "value": wall, "unit": "us/frame",
         "note": f"wall - CPU of both {wall - both:.1f} (waits and hand-offs; below 0 where "
                 f"helper threads ran beside them); 10x needs <= {BUDGET_US:g}"},
    ]


def run(quick: bool) -> list[dict]:
    if not os.environ.get("VISAFE_ARDUCOPTER"):
        return [{"benchmark": "lockstep SITL E1 real-time factor", "value": "n/a", "unit": "",
                 "note": "VISAFE_ARDUCOPTER not set"}]
    this = HERE.parent
    base = os.environ.get("BENCH_BASELINE_TREE")
    n = 3 if quick else FLIGHTS
    ours: list[dict] = []
    theirs: list[dict] = []
    for _ in range(n):  # alternated: the host's speed drifts
        if base:
            theirs.append(_flight(Path(base)))
        ours.append(_flight(this))
    rows = _flights_rows("this tree", ours)
    if base:
        rows += _flights_rows(f"baseline {base}", theirs)
        rows.append({"benchmark": "lockstep real-time factor, this tree vs baseline",
                     "value": statistics.median(_rtf(f) for f in ours)
                     / statistics.median(_rtf(f) for f in theirs), "unit": "x",
                     "note": f"ratio of the medians, {n} flights each, alternated in this run"})
    rows += _budget_rows(_flight(this, timed=True))
    if quick:
        return rows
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
