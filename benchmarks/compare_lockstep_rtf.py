"""Lockstep SITL real-time factor of one source tree: one E1 nominal truth flight.

Run it once per tree, alternating, to compare two versions of the lockstep physics on the same
machine in one session (the tree on PYTHONPATH is imported before the installed one; this
script is run from the checkout, the older tree need not have it)::

    git worktree add --detach /tmp/before <commit>
    for i in 1 2 3; do for tree in /tmp/before $PWD; do
        (cd $tree && PYTHONPATH=$tree python3 $OLDPWD/benchmarks/compare_lockstep_rtf.py $((30 + i)))
    done; done

Prints one line: which path (``fast``: the per-frame fast path of handle_datagram is there;
``compiled``: the physics server is the compiled build's), the real-time factor (encounter s /
wall s from the end of reset to close), the CPU-bound factor, and CPU per 800 Hz frame of
this process and of SITL. Needs ``VISAFE_ARDUCOPTER``.

``--json`` prints the figures as one JSON object instead (what ``bench_lockstep`` reads);
``--timed`` also splits this process's CPU per frame (trees that have the counters:
``LockstepPhysics.frame_timing``, the ownship's ``delivery_cpu_ns``): the loop thread's
receive and send system calls, the physics frame, the MAVLink deliveries and the rest of the
loop, and the other threads by name (DroneKit's reader and writer, the pty relay).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

from benchmarks import bench_lockstep


def _task_cpu_s(task: Path) -> float:
    """CPU seconds of one thread (``/proc/.../task/TID``): schedstat's ns, else stat's ticks."""
    try:
        return int((task / "schedstat").read_text().split()[0]) * 1e-9
    except (OSError, ValueError, IndexError):
        pass
    try:
        fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _thread_cpu_s(pid: int | str = "self") -> dict[str, float]:
    """CPU seconds of each thread of a process, by thread name (this process: Python's names)."""
    names = {t.native_id: t.name for t in threading.enumerate()} if pid == "self" else {}
    out: dict[str, float] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        task = Path(f"/proc/{pid}/task/{tid}")
        name = names.get(int(tid)) or _comm(task) or f"thread {tid}"
        out[name] = out.get(name, 0.0) + _task_cpu_s(task)
    return out


def _comm(task: Path) -> str:
    try:
        return task.joinpath("comm").read_text().strip()
    except OSError:
        return ""


class _Split(bench_lockstep._Timed):
    """_Timed plus the split of this process's CPU over the same window."""

    def reset(self, *args) -> None:  # noqa: ANN002
        super().reset(*args)
        physics = getattr(self.inner, "physics", None)
        if physics is not None and hasattr(physics, "frame_timing"):
            physics.frame_timing = True
        self.threads0 = _thread_cpu_s()
        self.sitl_threads0 = _thread_cpu_s(self._pid() or 0)
        self.main0 = time.thread_time()
        self.deliveries0 = (getattr(self.inner, "deliveries", 0),
                            getattr(self.inner, "delivery_cpu_ns", 0))

    def close(self) -> None:
        if not self.wall_s and self.wall0:
            self.main_s = time.thread_time() - self.main0
            threads = _thread_cpu_s()
            self.threads_s = {k: v - self.threads0.get(k, 0.0) for k, v in threads.items()}
            sitl = _thread_cpu_s(self._pid() or 0)
            self.sitl_threads_s = {k: v - self.sitl_threads0.get(k, 0.0) for k, v in sitl.items()}
            physics = getattr(self.inner, "physics", None)
            self.physics_ns = None if physics is None or not hasattr(physics, "frame_timing") \
                else (physics.recv_cpu_ns, physics.frame_cpu_ns, physics.send_cpu_ns)
            self.deliveries = (getattr(self.inner, "deliveries", 0) - self.deliveries0[0],
                               getattr(self.inner, "delivery_cpu_ns", 0) - self.deliveries0[1])
        super().close()


def main(argv: list[str]) -> int:
    if not os.environ.get("VISAFE_ARDUCOPTER"):
        print("VISAFE_ARDUCOPTER is not set (the ArduCopter SITL binary)", file=sys.stderr)
        return 2
    as_json, timed = "--json" in argv, "--timed" in argv
    numbers = [a for a in argv if not a.startswith("--")]
    instance = int(numbers[0]) if numbers else 30
    import sitl.lockstep.physics as physics

    load0 = os.getloadavg()[0]
    if timed:
        real_timed = bench_lockstep._Timed
        bench_lockstep._Timed = _Split  # the flight's ownship wrapper, for this flight only
        try:
            t = bench_lockstep._fly("ardupilot-lockstep", instance)
        finally:
            bench_lockstep._Timed = real_timed
    else:
        t = bench_lockstep._fly("ardupilot-lockstep", instance)
    frames = t.sim_s * physics.PHYSICS_RATE_HZ
    compiled = not str(physics.__file__).endswith(".py")
    path = ("compiled " if compiled else "") + (
        "fast" if hasattr(physics, "unpack_servo_16") else "general")
    if as_json:
        out = {"tree": str(Path(bench_lockstep.__file__).resolve().parents[1]), "path": path,
               "sim_s": t.sim_s, "wall_s": t.wall_s, "cpu_s": t.cpu_s,
               "sitl_cpu_s": t.sitl_cpu_s, "frames": frames, "load": [load0, os.getloadavg()[0]]}
        if timed:
            out.update(main_s=t.main_s, threads_s=t.threads_s, sitl_threads_s=t.sitl_threads_s,
                       physics_ns=t.physics_ns, deliveries=t.deliveries)
        print(json.dumps(out), flush=True)
        return 0
    print(f"{path} path ({physics.__file__}): real-time factor {t.sim_s / t.wall_s:.2f}x, "
          f"CPU-bound {t.sim_s / (t.cpu_s + t.sitl_cpu_s):.2f}x, this process "
          f"{t.cpu_s / frames * 1e6:.1f} us/frame, SITL {t.sitl_cpu_s / frames * 1e6:.1f} "
          f"us/frame, load avg {os.getloadavg()[0]:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
