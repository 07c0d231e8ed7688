"""Lockstep SITL pieces that need no ArduCopter binary: wiring, parameters, sockets, faults."""

from __future__ import annotations

import re
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from aircraft.geodesy import Site
from aircraft.wind import CALM
from encounters.core.autopilots import AUTOPILOTS, ownship_factory
from encounters.core.errors import VisafeSimError
from sitl.ardupilot.process import SitlConfig, SitlHome, netns_available
from sitl.lockstep import PHYSICS_RATE_HZ, PROJECT_PARAMS, LockstepError, LockstepPhysics
from sitl.lockstep.physics import json_port, open_physics_socket
from sitl.lockstep.process import JSON_MODEL, LockstepSitlProcess

NARDO = Site("Nardo Airfield", 40.583400556, -79.899774722, 300.0)


def _params(path: Path) -> dict[str, float]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, value = re.split(r"[\s,]+", line)[:2]
            out[name] = float(value)
    return out


def test_project_params_fit_the_airframe_and_the_physics_rate() -> None:
    p = _params(PROJECT_PARAMS)
    assert p["FRAME_CLASS"] == 2 and p["FRAME_TYPE"] == 1  # hexa X: step_motors' order
    assert p["SIM_RATE_HZ"] == PHYSICS_RATE_HZ
    assert PHYSICS_RATE_HZ >= 1.8 * 400  # SITL's IMU rate must pass ArduCopter's pre-arm check
    assert (p["MOT_PWM_MIN"], p["MOT_PWM_MAX"]) == (1000, 2000)  # u = (PWM - 1000) / 1000
    assert p["MOT_SPIN_ARM"] <= p["MOT_SPIN_MIN"] < p["MOT_SPIN_MAX"] <= 1.0
    # the hover throttle written there follows from the X6's rotors (see the file's comments)
    from aircraft.multirotor import X6Ownship
    from aircraft.multirotor_control import G_MSS, command_for_thrust

    rp = X6Ownship.ROTORS
    u = command_for_thrust(X6Ownship.DIMENSIONS.mass_kg * G_MSS / 6.0, rp)
    a = (u - p["MOT_SPIN_MIN"]) / (p["MOT_SPIN_MAX"] - p["MOT_SPIN_MIN"])
    e = p["MOT_THST_EXPO"]
    assert e == rp.thrust_expo
    assert p["MOT_THST_HOVER"] == pytest.approx((1 - e) * a + e * a * a, abs=0.005)
    # repeatability: no log, no hover-throttle saving (both wait on SITL's IO thread)
    assert p["LOG_BACKEND_TYPE"] == 0 and p["MOT_HOVER_LEARN"] == 1
    for noise in ("SIM_ACC1_RND", "SIM_GYR1_RND", "SIM_BARO_RND", "SIM_MAG_RND", "SIM_GPS1_NOISE"):
        assert p[noise] == 0.0


def test_cli_choice_and_factory_checks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert "ardupilot-lockstep" in AUTOPILOTS
    monkeypatch.delenv("VISAFE_ARDUCOPTER", raising=False)
    with pytest.raises(VisafeSimError, match="--sitl-bin"):
        ownship_factory("ardupilot-lockstep")
    with pytest.raises(VisafeSimError, match="--instance 99"):
        ownship_factory("ardupilot-lockstep", instance=99)
    with pytest.raises(VisafeSimError, match="allowed: embedded, ardupilot, ardupilot-lockstep"):
        ownship_factory("px4")


def test_sitl_command_uses_the_json_backend(tmp_path: Path) -> None:
    binary = tmp_path / "arducopter"
    binary.write_text("")
    cfg = SitlConfig(binary=binary, param_files=(PROJECT_PARAMS,),
                     home=SitlHome(NARDO.lat_deg, NARDO.lon_deg, NARDO.alt_m), instance=3)
    cmd = LockstepSitlProcess(cfg, on_spawn=lambda pid: None).command("uart:/dev/null")
    assert cmd[cmd.index("--model") + 1] == JSON_MODEL == "JSON:127.0.0.1"
    assert "hexa" not in cmd and json_port(3) == 9032
    # the simulated GPS's UTC is fixed, not the system clock's at boot
    from sitl.lockstep.process import START_TIME_UTC

    assert cmd[cmd.index("--start-time") + 1] == str(START_TIME_UTC)


def test_lockstep_sitl_runs_at_speedup_1() -> None:
    """Above 1, SITL reads its MAVLink port early when its output waits in the pty (wall clock).

    The physics' replies carry no_time_sync, so speed-up 1 does not slow SITL down.
    """
    from sitl.lockstep import LockstepOwnshipConfig

    assert LockstepOwnshipConfig(site=NARDO).sitl_speedup == 1.0


def _udp_ports(table: Path) -> set[tuple[str, int]]:
    out = set()
    for line in table.read_text().splitlines()[1:]:
        local = line.split()[1]
        ip_hex, port_hex = local.split(":")
        ip = socket.inet_ntoa(bytes.fromhex(ip_hex)[::-1])
        out.add((ip, int(port_hex, 16)))
    return out


@pytest.mark.skipif(not netns_available(), reason="needs `unshare --net` (root or user ns)")
def test_physics_socket_lives_in_the_isolated_namespace() -> None:
    """The socket is bound to loopback inside the other process's namespace, not in ours."""
    from sitl.ardupilot.process import _unshare_prefix

    prefix = _unshare_prefix()
    assert prefix is not None
    proc = subprocess.Popen([*prefix, "sleep", "20"])
    try:
        port = 39_402
        sock = open_physics_socket(port, proc.pid)
        try:
            theirs = _udp_ports(Path(f"/proc/{proc.pid}/net/udp"))
            ours = _udp_ports(Path("/proc/self/net/udp"))
            assert ("127.0.0.1", port) in theirs
            assert all(p != port for _, p in ours)
            # the namespace's loopback is up (a fresh one has it down): a datagram from a
            # second socket in there arrives
            peer = open_physics_socket(port + 1, proc.pid)
            try:
                peer.sendto(b"ping", ("127.0.0.1", port))
                sock.settimeout(2.0)
                assert sock.recvfrom(16) == (b"ping", ("127.0.0.1", port + 1))
            finally:
                peer.close()
        finally:
            sock.close()
    finally:
        proc.kill()
        proc.wait(timeout=5)


def test_no_frame_in_time_is_a_lockstep_error() -> None:
    physics = LockstepPhysics(NARDO, CALM, np.zeros(3), 0.0)
    physics.attach(open_physics_socket(0))
    try:
        start = time.monotonic()
        with pytest.raises(LockstepError, match="no SITL frame for 0.3 s"):
            physics.run_to_frame(10, wall_timeout_s=0.3)
        assert time.monotonic() - start < 2.0
        with pytest.raises(LockstepError, match="SITL exited"):
            physics.run_to_frame(10, wall_timeout_s=5.0, alive=lambda: "SITL exited (code -9)")
    finally:
        physics.close()


class _OwnshipCountersTestDouble:
    """What a frame delivery reads and counts on its lockstep ownship (test double)."""

    def __init__(self, slave: int) -> None:
        self.slave = slave
        self.stray_bytes = self.late_deliveries = self.delivery_cpu_ns = 0

    def _pty_slave(self) -> int:
        return self.slave


def test_frame_delivery_writes_into_the_pty_and_waits_until_it_is_in() -> None:
    """A delivery handed to the next frame (sitl.lockstep.ownship._FrameDelivery): its bytes
    are in SITL's serial input when the call returns, counted on time; a relay that holds
    bytes back (its thread stopped) makes it a late delivery, after the wait, not a hang."""
    import os
    import termios

    from sitl.ardupilot.process import _PtyRelay, make_raw
    from sitl.lockstep import ownship as lo

    master, slave = os.openpty()
    make_raw(slave)
    relay = _PtyRelay(master, 9)  # the UDP side is not used here
    own = _OwnshipCountersTestDouble(slave)
    try:
        lo._FrameDelivery(own, relay, b"\xfd" + b"m" * 52)()  # type: ignore[arg-type]
        assert lo._tty_inq(slave) == 53 and own.late_deliveries == 0 and own.stray_bytes == 0
        assert own.delivery_cpu_ns > 0
        termios.tcflush(slave, termios.TCIFLUSH)
        relay._stop.set()
        relay._thread.join(timeout=5)
        with relay._pty_lock:
            relay._to_pty += b"queued"  # nothing flushes it now: the delivery queues behind
        wall = lo.DELIVER_WALL_S
        lo.DELIVER_WALL_S = 0.2
        try:
            t0 = time.monotonic()
            lo._FrameDelivery(own, relay, b"late")()  # type: ignore[arg-type]
        finally:
            lo.DELIVER_WALL_S = wall
        assert own.late_deliveries == 1 and time.monotonic() - t0 < 2.0
    finally:
        relay._sock.close()
        for fd in (master, slave):
            os.close(fd)


def test_one_cpu_pins_sitl_and_the_loop_thread_while_it_steps() -> None:
    """one_cpu: SITL's main thread (here a child process standing in for it) on one allowed
    CPU, the calling thread on the same CPU only while it steps frames, its own CPUs back
    between steps (and for the threads it starts there) and after a fault inside a step."""
    import os

    from sitl.lockstep import ownship as lo

    allowed = os.sched_getaffinity(0)
    assert lo.choose_cpu(allowed, 0.01) in allowed
    assert lo.choose_cpu({min(allowed)}, 0.01) == min(allowed)
    child = subprocess.Popen(["sleep", "30"])
    try:
        own = lo.ArduPilotLockstepOwnship.__new__(lo.ArduPilotLockstepOwnship)
        own._own_affinity = None
        own.lockstep_cpu = None
        own.process = type("SitlProcessTestDouble", (), {"pid": child.pid})()  # type: ignore[assignment]
        own._share_one_cpu()
        cpu = own.lockstep_cpu
        assert cpu in allowed and os.sched_getaffinity(child.pid) == {cpu}
        assert os.sched_getaffinity(0) == allowed
        with own._on_lockstep_cpu():
            assert os.sched_getaffinity(0) == {cpu}
        assert os.sched_getaffinity(0) == allowed
        with pytest.raises(RuntimeError), own._on_lockstep_cpu():
            raise RuntimeError("a fault while stepping")
        assert os.sched_getaffinity(0) == allowed
        own._restore_affinity()
        assert own._own_affinity is None and own.lockstep_cpu is None
        with own._on_lockstep_cpu():  # no longer pinned: left alone
            assert os.sched_getaffinity(0) == allowed
    finally:
        os.sched_setaffinity(0, allowed)
        child.kill()
        child.wait()
