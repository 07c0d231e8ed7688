#!/usr/bin/env python3
"""A stand-in for the ArduCopter SITL binary (test double), started by SitlProcess.

It takes SITL's command line, prints SITL's "ready" line for its ``--serial0`` and then,
depending on ``FAKE_SITL_MODE``:

* ``autopilot`` (default): runs :class:`FakeArduCopter` on the ``--serial0`` link
  (``udpclient:127.0.0.1:P`` or ``uart:/dev/pts/N:baud``) at ``--speedup``;
* ``tree``: spawns a child which spawns a grandchild (all sleeping), listens on TCP
  127.0.0.1 (and on UDP 0.0.0.0 when ``FAKE_SITL_EXPOSE=1``), and writes the pids of the
  three processes to ``FAKE_SITL_PIDFILE``;
* ``crash``: exits with status 3 after printing the ready line's opposite (nothing).

``FAKE_SITL_IGNORE_TERM=1`` makes the tree's top process ignore SIGTERM.
``FAKE_SITL_DIE=velocity`` (``interval``) makes the autopilot SIGKILL itself at its first
velocity setpoint (SET_MESSAGE_INTERVAL). ``FAKE_SITL_SPEEDUP`` overrides ``--speedup`` (the
lockstep ownship asks for 1000).
``FAKE_SITL_ARGS`` (a file path) receives the argument list, one per line.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _sleeper() -> list[str]:
    """A grandchild that dies with its parent (pdeathsig) and says so once armed."""
    code = ("import ctypes, signal, time\n"
            "ctypes.CDLL('libc.so.6').prctl(1, signal.SIGKILL)\n"
            "print('armed', flush=True)\n"
            "while True: time.sleep(1)\n")
    return [sys.executable, "-c", code]


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model")
    parser.add_argument("--speedup", type=float, default=1.0)
    parser.add_argument("-I", dest="instance", type=int, default=0)
    parser.add_argument("--home")
    parser.add_argument("--defaults")
    parser.add_argument("--start-time")  # the lockstep SITL's fixed UTC (ignored here)
    for i in range(10):
        parser.add_argument(f"--serial{i}")
    args = parser.parse_args()
    if os.environ.get("FAKE_SITL_ARGS"):
        Path(os.environ["FAKE_SITL_ARGS"]).write_text("\n".join(sys.argv[1:]))
    mode = os.environ.get("FAKE_SITL_MODE", "autopilot")
    if mode == "crash":
        print("fake SITL: crashing", flush=True)
        return 3
    kind, _, rest = args.serial0.partition(":")
    if kind == "udpclient":
        host, port = rest.split(":")
        device = f"udpout:{host}:{port}"
        print(f"UDP connection {host}:{port}", flush=True)
    elif kind == "uart":
        device = rest.rsplit(":", 1)[0]
        print(f"Opened {device}", flush=True)
    else:
        print(f"unsupported serial0 {args.serial0}", flush=True)
        return 2
    if mode == "tree":
        tcp = socket.socket()
        tcp.bind(("127.0.0.1", 0))
        tcp.listen()
        if os.environ.get("FAKE_SITL_EXPOSE") == "1":
            udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            udp.bind(("0.0.0.0", 0))
        # the child starts a grandchild; both die with their parent if it is SIGKILLed
        child_code = (
            "import ctypes, signal, subprocess, sys, time\n"
            "ctypes.CDLL('libc.so.6').prctl(1, signal.SIGKILL)\n"
            f"g = subprocess.Popen({_sleeper()!r}, stdout=subprocess.PIPE)\n"
            "assert g.stdout.readline().strip() == b'armed'\n"
            "print(g.pid, flush=True)\n"
            "while True: time.sleep(1)\n"
        )
        child = subprocess.Popen([sys.executable, "-c", child_code], stdout=subprocess.PIPE)
        assert child.stdout is not None
        grandchild = int(child.stdout.readline())
        pidfile = os.environ.get("FAKE_SITL_PIDFILE")
        if pidfile:
            Path(pidfile).write_text(f"{os.getpid()} {child.pid} {grandchild}\n")
        if os.environ.get("FAKE_SITL_IGNORE_TERM") == "1":
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # make stop() escalate to SIGKILL
        while True:
            time.sleep(1)
    sys.path.insert(0, str(HERE))
    from fake_autopilot import FakeArduCopter  # noqa: PLC0415

    lat, lon, alt, _yaw = (float(x) for x in args.home.split(","))
    speedup = float(os.environ.get("FAKE_SITL_SPEEDUP", args.speedup))
    fake = FakeArduCopter(device, speedup=speedup, origin=(lat, lon, alt),
                          armable_after_s=float(os.environ.get("FAKE_SITL_ARMABLE_S", "5")))
    fake.die_on_velocity = os.environ.get("FAKE_SITL_DIE") == "velocity"
    fake.die_on_interval = os.environ.get("FAKE_SITL_DIE") == "interval"
    fake.start()
    try:
        while True:
            time.sleep(0.5)
    finally:
        fake.stop()


if __name__ == "__main__":
    sys.exit(main())
