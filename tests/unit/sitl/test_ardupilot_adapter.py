"""The ArduPilot SITL ownship against test doubles: a fake ArduCopter and a fake SITL binary."""

from __future__ import annotations

import os
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from aircraft.geodesy import Site
from sitl.ardupilot.adapter import (
    TYPE_MASK_VELOCITY_YAW_RATE,
    AdapterTimeouts,
    DroneKitAdapter,
    version_string,
)
from sitl.ardupilot.ownship import ArduPilotOwnship, ArduPilotOwnshipConfig
from sitl.ardupilot.process import (
    SitlConfig,
    SitlConfigError,
    SitlHome,
    SitlProcess,
    SitlProcessError,
    exposed_sockets,
    find_default_params,
    list_sockets,
    net_namespace,
    netns_available,
    resolve_binary,
)
from sitl.ownship import Ownship, OwnshipFault, OwnshipFaultKind, VelocitySetpoint

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from fake_autopilot import GUIDED, FakeArduCopter  # noqa: E402

FAKE_BIN = HERE / "fake_sitl_bin.py"
SITE = Site("Nardo test", 40.5834, -79.8998, 300.0)
FAST = AdapterTimeouts(heartbeat_wall_s=5.0, params_ap_s=20.0, armable_ap_s=20.0,
                       command_ack_wall_s=1.0, link_loss_wall_s=1.5, stale_wall_s=1.0,
                       wall_slack_s=5.0)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purposes
    stat_text = Path(f"/proc/{pid}/stat").read_text() if Path(f"/proc/{pid}").exists() else ""
    return bool(stat_text) and stat_text.split(")")[-1].split()[0] != "Z"


def wait_dead(pids: list[int], timeout_s: float = 8.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = [p for p in pids if pid_alive(p)]
        if not alive:
            return []
        time.sleep(0.05)
    return [p for p in pids if pid_alive(p)]


def connected(fake: FakeArduCopter, port: int, **kw: object) -> DroneKitAdapter:
    adapter = DroneKitAdapter(f"udpin:127.0.0.1:{port}", SITE, timeouts=FAST, **kw)
    adapter.connect()
    return adapter


# --------------------------------------------------------------------------- adapter protocol


def test_adapter_flies_the_guided_protocol_against_the_fake() -> None:
    port = free_udp_port()
    fake = FakeArduCopter(port, speedup=5.0, armable_after_s=8.0,
                          origin=SITE.ned_to_geodetic(np.array([40.0, -25.0, -2.0]))).start()
    adapter = None
    try:
        adapter = connected(fake, port)
        # parameter download, streams, version
        assert adapter.params_count == len(fake.params) == 40
        assert adapter.frame_class == 2.0
        assert adapter.parameter("GUID_TIMEOUT") == 3.0
        assert fake.rx.param_list_requests >= 1
        assert fake.rx.stream_requests >= 1
        assert fake.rx.intervals[32] == pytest.approx(20000.0)  # LOCAL_POSITION_NED 50 Hz
        assert fake.rx.intervals[30] == pytest.approx(20000.0)  # ATTITUDE 50 Hz
        time.sleep(0.2)
        assert adapter.version == "ArduCopter V4.7.0-dev (90700977)"
        assert adapter.armable() and fake.t_ap() >= 8.0  # connect() waited for it

        adapter.start_flight(30.0)
        assert fake.mode == GUIDED and fake.armed
        # the EKF origin is 40 m N, 25 m W and 2 m above the site origin: frames are converted
        s = adapter.sample()
        assert s.p_ned[0] == pytest.approx(40.0, abs=0.05)
        assert s.p_ned[1] == pytest.approx(-25.0, abs=0.05)
        assert s.p_ned[2] == pytest.approx(-2.0 - 30.0, abs=1.6)

        # velocity + yaw-rate setpoints in MAV_FRAME_LOCAL_NED with type mask 1479
        n_before = len(fake.rx.setpoints)
        adapter.send_velocity(VelocitySetpoint(np.array([10.0, -2.0, 0.0]), 0.1))
        t0 = adapter.autopilot_time_s
        assert t0 is not None
        wall0 = time.monotonic()
        count = {"n": 0}
        assert adapter.vehicle is not None
        adapter.vehicle.add_message_listener(
            "LOCAL_POSITION_NED", lambda *_: count.__setitem__("n", count["n"] + 1))
        sample = adapter.wait_until(t0 + 5.0)  # longer than GUID_TIMEOUT (3 s)
        wall = time.monotonic() - wall0
        assert sample.t_ap_s >= t0 + 5.0
        # one clock: 5 s of autopilot time at speed-up 5 took about 1 s of wall time
        assert 0.7 < wall < 2.5
        assert count["n"] / (sample.t_ap_s - t0) >= 24.0  # state at >= 24 Hz autopilot time
        new = fake.rx.setpoints[n_before:]
        assert {(frame, mask) for _, frame, mask, _ in new} == {(1, TYPE_MASK_VELOCITY_YAW_RATE)}
        assert new[0][3][3:6] == pytest.approx((10.0, -2.0, 0.0))
        assert new[0][3][7] == pytest.approx(0.1)
        # the adapter kept the setpoint alive (re-sent), so the fake never timed out
        gaps = np.diff([t for t, *_ in new])
        assert len(new) >= 8 and gaps.max() < 3.0
        assert sample.v_ned[:2] == pytest.approx([10.0, -2.0], abs=0.2)
        assert sample.euler_rad[2] > 0.3  # yawing at 0.1 rad/s for 5 s
    finally:
        if adapter is not None:
            adapter.close()
        fake.stop()


def test_stop_data_streams_then_the_intervals_again() -> None:
    """The lockstep's telemetry: the classic streams stopped (REQUEST_DATA_STREAM, all, stop),
    then the two state messages' intervals set again, acked, so the stop was handled first."""
    port = free_udp_port()
    fake = FakeArduCopter(port, speedup=5.0, armable_after_s=0.5).start()
    adapter = None
    try:
        adapter = connected(fake, port)
        assert fake.rx.stream_stops == 0
        adapter.stop_data_streams()
        adapter.set_message_interval(32, 10.0)
        assert fake.rx.stream_stops == 1 and fake.rx.intervals[32] == pytest.approx(100000.0)
    finally:
        if adapter is not None:
            adapter.close()
        fake.stop()


@pytest.mark.parametrize(("switch", "kind", "needle"), [
    ("refuse_mode", OwnshipFaultKind.MODE_REFUSED, "GUIDED"),
    ("refuse_arm", OwnshipFaultKind.ARM_REFUSED, "PreArm"),
])
def test_refused_mode_or_arm_is_a_fault(switch: str, kind: OwnshipFaultKind,
                                        needle: str) -> None:
    port = free_udp_port()
    fake = FakeArduCopter(port, speedup=10.0, armable_after_s=1.0, **{switch: True}).start()
    adapter = None
    try:
        adapter = connected(fake, port)
        with pytest.raises(OwnshipFault) as info:
            adapter.start_flight(30.0)
        assert info.value.kind is kind
        assert needle in str(info.value)
    finally:
        if adapter is not None:
            adapter.close()
        fake.stop()


def test_never_armable_times_out_in_autopilot_time() -> None:
    port = free_udp_port()
    fake = FakeArduCopter(port, speedup=20.0, armable_after_s=None).start()
    adapter = None
    try:
        adapter = DroneKitAdapter(f"udpin:127.0.0.1:{port}", SITE, timeouts=FAST)
        wall0 = time.monotonic()
        with pytest.raises(OwnshipFault) as info:
            adapter.connect()  # armable_ap_s = 20 s of autopilot time = 1 s of wall
        assert info.value.kind is OwnshipFaultKind.NOT_ARMABLE
        assert "autopilot time" in str(info.value)
        assert time.monotonic() - wall0 < 4.0
    finally:
        if adapter is not None:
            adapter.close()
        fake.stop()


@pytest.mark.parametrize(("fault", "kind"), [
    ("silent", OwnshipFaultKind.LINK_LOST),
    ("freeze_position", OwnshipFaultKind.STALE_STATE),
])
def test_link_loss_and_stale_state_end_the_wait(fault: str, kind: OwnshipFaultKind) -> None:
    port = free_udp_port()
    fake = FakeArduCopter(port, speedup=10.0, armable_after_s=1.0).start()
    adapter = None
    try:
        adapter = connected(fake, port)
        t = adapter.wait_until((adapter.autopilot_time_s or 0.0) + 1.0).t_ap_s
        setattr(fake, fault, True)
        wall0 = time.monotonic()
        with pytest.raises(OwnshipFault) as info:
            adapter.wait_until(t + 1000.0)
        assert info.value.kind is kind
        assert time.monotonic() - wall0 < FAST.link_loss_wall_s + 1.5
    finally:
        if adapter is not None:
            adapter.close()
        fake.stop()


def test_no_autopilot_at_all_is_link_lost_quickly() -> None:
    adapter = DroneKitAdapter(f"udpin:127.0.0.1:{free_udp_port()}", SITE,
                              timeouts=AdapterTimeouts(heartbeat_wall_s=1.0))
    wall0 = time.monotonic()
    with pytest.raises(OwnshipFault) as info:
        adapter.connect()
    adapter.close()
    assert info.value.kind is OwnshipFaultKind.LINK_LOST
    assert time.monotonic() - wall0 < 3.0


def test_version_string_from_autopilot_version() -> None:
    sw = (4 << 24) | (7 << 16) | (0 << 8) | 0
    assert version_string(sw, list(b"90700977")) == "ArduCopter V4.7.0-dev (90700977)"
    assert version_string((4 << 24) | (6 << 16) | (2 << 8) | 255, [0] * 8) == "ArduCopter V4.6.2"


def test_stream_rate_below_24_hz_is_rejected() -> None:
    with pytest.raises(ValueError, match="stream_hz"):
        DroneKitAdapter("udpin:127.0.0.1:14550", SITE, stream_hz=10.0)


# --------------------------------------------------------------------------- process


def test_resolve_binary_errors(tmp_path: Path) -> None:
    with pytest.raises(SitlConfigError, match="--sitl-bin PATH or set VISAFE_ARDUCOPTER"):
        resolve_binary(None, environ={})
    with pytest.raises(SitlConfigError, match="does not exist"):
        resolve_binary(tmp_path / "nope", environ={})
    plain = tmp_path / "arducopter"
    plain.write_text("not a program")
    plain.chmod(0o644)
    with pytest.raises(SitlConfigError, match="VISAFE_ARDUCOPTER: .* is not executable"):
        resolve_binary(None, environ={"VISAFE_ARDUCOPTER": str(plain)})
    plain.chmod(plain.stat().st_mode | stat.S_IXUSR)
    assert resolve_binary(str(plain), environ={"VISAFE_ARDUCOPTER": "/x"}) == plain.resolve()


def test_find_default_params(tmp_path: Path, params_dir: Path) -> None:
    assert find_default_params(FAKE_BIN, params_dir) == (params_dir / "copter.parm",
                                                         params_dir / "copter-hexa.parm")
    src = tmp_path / "ardupilot"
    (src / "Tools" / "autotest" / "default_params").mkdir(parents=True)
    for name in ("copter.parm", "copter-hexa.parm"):
        (src / "Tools" / "autotest" / "default_params" / name).write_text("")
    (src / "build" / "sitl" / "bin").mkdir(parents=True)
    binary = src / "build" / "sitl" / "bin" / "arducopter"
    binary.write_text("")
    found = find_default_params(binary)
    assert found[1] == src / "Tools" / "autotest" / "default_params" / "copter-hexa.parm"
    # an out-of-tree waf build names its source root in c4che/sitl_cache.py
    out = tmp_path / "out"
    (out / "c4che").mkdir(parents=True)
    (out / "c4che" / "sitl_cache.py").write_text(f"CONFIGURE_FILES = ['{src}/wscript']\n")
    (out / "sitl" / "bin").mkdir(parents=True)
    (out / "sitl" / "bin" / "arducopter").write_text("")
    assert find_default_params(out / "sitl" / "bin" / "arducopter") == found
    with pytest.raises(SitlConfigError, match="--sitl-params"):
        find_default_params(tmp_path / "elsewhere" / "arducopter")
    with pytest.raises(SitlConfigError, match="lacks copter-hexa.parm"):
        (params_dir / "copter-hexa.parm").unlink()
        find_default_params(FAKE_BIN, params_dir)


def test_config_validation(params_dir: Path) -> None:
    home = SitlHome(40.0, -80.0, 300.0)
    files = (params_dir / "copter.parm",)
    with pytest.raises(SitlConfigError, match="instance"):
        SitlConfig(FAKE_BIN, files, home, instance=100)
    with pytest.raises(SitlConfigError, match="speedup"):
        SitlConfig(FAKE_BIN, files, home, speedup=0.0)
    with pytest.raises(SitlConfigError, match="isolation: 'docker' is not one of auto, netns"):
        SitlConfig(FAKE_BIN, files, home, isolation="docker")
    assert SitlConfig(FAKE_BIN, files, home, instance=3).port == 14580


def _tree_process(params_dir: Path, tmp_path: Path, isolation: str, expose: bool = False,
                  ignore_term: bool = False) -> tuple[SitlProcess, list[int]]:
    pidfile = tmp_path / f"pids-{isolation}-{expose}"
    argfile = tmp_path / f"args-{isolation}-{expose}"
    os.environ.update(FAKE_SITL_MODE="tree", FAKE_SITL_PIDFILE=str(pidfile),
                      FAKE_SITL_ARGS=str(argfile), FAKE_SITL_EXPOSE="1" if expose else "0",
                      FAKE_SITL_IGNORE_TERM="1" if ignore_term else "0")
    try:
        proc = SitlProcess(SitlConfig(
            FAKE_BIN, (params_dir / "copter.parm", params_dir / "copter-hexa.parm"),
            SitlHome(40.5, -79.9, 300.0, 90.0), instance=2, speedup=10.0,
            isolation=isolation, scratch_root=tmp_path))
        proc.start()
    finally:
        for key in ("FAKE_SITL_MODE", "FAKE_SITL_PIDFILE", "FAKE_SITL_ARGS", "FAKE_SITL_EXPOSE",
                    "FAKE_SITL_IGNORE_TERM"):
            os.environ.pop(key, None)
    deadline = time.monotonic() + 10
    while not (pidfile.exists() and pidfile.read_text().endswith("\n")):
        assert time.monotonic() < deadline, "the fake SITL tree did not start"
        time.sleep(0.05)
    return proc, [int(p) for p in pidfile.read_text().split()]


def test_process_command_line_and_scratch(params_dir: Path, tmp_path: Path) -> None:
    proc, pids = _tree_process(params_dir, tmp_path, "loopback")
    with proc:
        args = (tmp_path / "args-loopback-False").read_text().splitlines()
        assert args[args.index("--model") + 1] == "hexa"
        assert args[args.index("-I") + 1] == "2"
        assert args[args.index("--speedup") + 1] == "10"
        assert args[args.index("--home") + 1] == "40.500000000,-79.900000000,300.000,90.00"
        assert args[args.index("--defaults") + 1].endswith("copter.parm,"
                                                          + str(params_dir / "copter-hexa.parm"))
        assert args[args.index("--serial0") + 1] == "udpclient:127.0.0.1:14570"
        for i in (1, 2, 5, 6, 7, 8):
            assert args[args.index(f"--serial{i}") + 1] == "none:"
        assert "--serial3" not in args  # the simulated GPS stays
        assert proc.connection_string == "udpin:127.0.0.1:14570"
        scratch = proc.scratch_dir
        assert scratch is not None and Path(f"/proc/{pids[0]}/cwd").resolve() == scratch
    assert not scratch.exists()
    assert wait_dead(pids) == []


@pytest.mark.parametrize("isolation", ["loopback", "netns"])
def test_sockets_are_loopback_only(params_dir: Path, tmp_path: Path, isolation: str) -> None:
    if isolation == "netns" and not netns_available():
        pytest.skip("unshare --net is not available here")
    proc, pids = _tree_process(params_dir, tmp_path, isolation, expose=True)
    with proc:
        socks = list_sockets(pids[0])
        if isolation == "loopback":
            assert any(s.proto == "tcp" and s.local_ip == "127.0.0.1" and s.listening
                       for s in socks)
            exposed = exposed_sockets(pids[0])
            # the double's deliberate 0.0.0.0 UDP socket is caught, the loopback one is not
            assert [(s.proto, s.local_ip) for s in exposed] == [("udp", "0.0.0.0")]
        else:
            assert net_namespace(pids[0]) != net_namespace(os.getpid())
            assert exposed_sockets(pids[0]) == []  # even the 0.0.0.0 socket: private netns
            assert proc.exposed_sockets() == []
    assert wait_dead(pids) == []


def test_cleanup_on_exception_and_ctrl_c(params_dir: Path, tmp_path: Path) -> None:
    for exc in (RuntimeError("boom"), KeyboardInterrupt()):
        scratch = tmp_path / type(exc).__name__
        scratch.mkdir()
        proc, pids = _tree_process(params_dir, scratch, "loopback",
                                   ignore_term=isinstance(exc, RuntimeError))
        with pytest.raises(type(exc)), proc:
            assert all(pid_alive(p) for p in pids)
            raise exc
        # SIGTERM is ignored by the double: stop() escalated to SIGKILL of the whole group
        assert wait_dead(pids) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_cleanup_when_the_run_is_interrupted_or_killed(params_dir: Path, tmp_path: Path,
                                                       sig: signal.Signals) -> None:
    """Ctrl-C of the run (atexit stops SITL) and a crash of the run (PR_SET_PDEATHSIG)."""
    pidfile = tmp_path / "pids"
    runner = textwrap.dedent(f"""
        import os, signal, sys, time
        # Ctrl-C as in a terminal, even when the suite runs as a background job (SIGINT ignored)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        sys.path.insert(0, {str(Path.cwd())!r})
        from pathlib import Path
        from sitl.ardupilot.process import SitlConfig, SitlHome, SitlProcess
        os.environ.update(FAKE_SITL_MODE="tree", FAKE_SITL_PIDFILE={str(pidfile)!r})
        proc = SitlProcess(SitlConfig(Path({str(FAKE_BIN)!r}),
            (Path({str(params_dir / 'copter.parm')!r}),), SitlHome(40.5, -79.9, 300.0),
            isolation="loopback", scratch_root=Path({str(tmp_path)!r})))
        proc.start()
        print("started", flush=True)
        time.sleep(60)
    """)
    run = subprocess.Popen([sys.executable, "-c", runner], stdout=subprocess.PIPE)
    assert run.stdout is not None
    assert run.stdout.readline().strip() == b"started"
    deadline = time.monotonic() + 10
    while not (pidfile.exists() and pidfile.read_text().endswith("\n")):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    pids = [int(p) for p in pidfile.read_text().split()]
    assert all(pid_alive(p) for p in pids)
    run.send_signal(sig)  # SIGKILL: a crash of the run, no atexit and no finally
    run.wait(timeout=10)
    assert wait_dead(pids) == []


def test_a_binary_that_crashes_at_start_is_reported(params_dir: Path, tmp_path: Path) -> None:
    os.environ["FAKE_SITL_MODE"] = "crash"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    try:
        proc = SitlProcess(SitlConfig(FAKE_BIN, (params_dir / "copter.parm",),
                                      SitlHome(40.5, -79.9, 300.0), isolation="loopback",
                                      scratch_root=scratch))
        with pytest.raises(SitlProcessError, match=r"exited during start-up \(code 3\)"):
            proc.start()
    finally:
        del os.environ["FAKE_SITL_MODE"]
    assert not proc.running()
    assert list(scratch.iterdir()) == []  # the run's scratch directory was removed


# --------------------------------------------------------------------------- the ownship


@pytest.mark.parametrize("isolation", ["loopback", "netns"])
def test_ownship_end_to_end_on_the_fake_binary(params_dir: Path, isolation: str) -> None:
    if isolation == "netns" and not netns_available():
        pytest.skip("unshare --net is not available here")
    cfg = ArduPilotOwnshipConfig(site=SITE, binary=FAKE_BIN, params_dir=params_dir,
                                 speedup=10.0, isolation=isolation, stream_hz=25.0,
                                 instance=4, timeouts=FAST)
    with ArduPilotOwnship(cfg) as own:
        assert isinstance(own, Ownship)
        p0, v0 = np.array([100.0, 50.0, -30.0]), np.array([10.0, 0.0, 0.0])
        own.reset(p0, v0, 0.0, tick=600)
        odo = own.odometry()
        assert odo.time_s == pytest.approx(1.0, abs=0.5)  # tick 600 is the crossing
        # at the crossing (extrapolated back to t = 1 s) the ownship is at p0 at speed
        p_at_tick = odo.p_ned - odo.v_ned * (odo.time_s - 1.0)
        assert p_at_tick == pytest.approx(p0, abs=1.0)
        assert np.linalg.norm(odo.v_ned) == pytest.approx(10.0, abs=0.3)
        assert own.autopilot_version == "ArduCopter V4.7.0-dev (90700977)"
        assert own.process is not None and own.process.exposed_sockets() == []
        pid = own.process.pid
        for k in range(1, 101):  # 2 s at 50 Hz control, east at 5 m/s
            own.send_setpoint(VelocitySetpoint(np.array([0.0, 5.0, 0.0]), 0.0), 600 + 12 * k)
            own.advance_to(600 + 12 * k)
            assert own.autopilot_time_s is not None
        odo = own.odometry()
        assert odo.time_s >= 3.0
        assert odo.v_ned[1] > 4.0 and odo.v_ned[0] < 3.0
    assert pid is not None and wait_dead([pid]) == []
    with pytest.raises(OwnshipFault):
        own.reset(p0, v0, 0.0, tick=0)


def test_ownship_fault_when_sitl_dies(params_dir: Path) -> None:
    cfg = ArduPilotOwnshipConfig(site=SITE, binary=FAKE_BIN, params_dir=params_dir,
                                 speedup=10.0, isolation="loopback", stream_hz=25.0,
                                 instance=5, timeouts=FAST)
    own = ArduPilotOwnship(cfg)
    own.reset(np.array([0.0, 0.0, -20.0]), np.zeros(3), 0.0, tick=0)
    assert own.process is not None and own.process.pid is not None
    os.kill(own.process.pid, signal.SIGKILL)
    with pytest.raises(OwnshipFault) as info:
        for k in range(1, 2000):
            own.advance_to(12 * k)
    assert info.value.kind in (OwnshipFaultKind.PROCESS_EXITED, OwnshipFaultKind.LINK_LOST)
    assert own.adapter is None and not own.process.running()  # closed by the fault


class _ParamRecorderDouble:
    """Test double of the adapter: records PARAM_SETs."""

    def __init__(self) -> None:
        self.sets: list[tuple[str, float]] = []

    def set_param(self, name: str, value: float) -> None:
        self.sets.append((name, value))


def test_slow_loop_halves_sitl_speedup_down_to_one(tmp_path) -> None:
    from aircraft.geodesy import Site
    from sitl.ardupilot.ownship import (
        SLOW_DOWN_EVERY_S,
        SLOW_DOWN_LAG_S,
        ArduPilotOwnship,
        ArduPilotOwnshipConfig,
    )

    binary = tmp_path / "arducopter"
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    params = tmp_path / "params"
    params.mkdir()
    for name in ("copter.parm", "copter-hexa.parm"):
        (params / name).write_text("")
    own = ArduPilotOwnship(ArduPilotOwnshipConfig(
        site=Site("s", 40.0, -80.0, 300.0), binary=binary, params_dir=params, speedup=8.0))
    own.adapter = _ParamRecorderDouble()  # type: ignore[assignment]
    own._slow_down_if_behind(SLOW_DOWN_LAG_S / 2, 10.0)  # keeping up: nothing
    assert own.adapter.sets == [] and own.speedup == 8.0
    t = 10.0
    for _ in range(6):
        own._slow_down_if_behind(2 * SLOW_DOWN_LAG_S, t)
        own._slow_down_if_behind(2 * SLOW_DOWN_LAG_S, t + 0.1)  # within the hold-off: ignored
        t += SLOW_DOWN_EVERY_S
    assert own.adapter.sets == [("SIM_SPEEDUP", 4.0), ("SIM_SPEEDUP", 2.0), ("SIM_SPEEDUP", 1.0)]
    assert own.speedup == 1.0 and own.slow_downs == 3
    own.adapter = None
    own.close()
