"""The lockstep JSON physics protocol against a test double of ArduPilot SITL's JSON backend.

``SitlJsonTestDouble`` (a test double, defined here) plays SITL's side of
libraries/SITL/SIM_JSON.cpp: it sends 16- or 32-channel servo packets over loopback UDP and
reads the replies the way SITL does (newlines to NULs, the text between the last two NULs,
``strstr`` key look-up, ``sscanf("[%f, %f, %f]")`` vectors, the required fields, attitude or
quaternion, timestamps going backwards = physics reset, the integer-microsecond clock advanced
by the truncated ``(timestamp - last) * 1e6``, the frame counter advanced per accepted reply).
"""

from __future__ import annotations

import math
import re
import socket
import threading
from dataclasses import dataclass, field

import numpy as np
import pytest

from aircraft.geodesy import Site
from aircraft.multirotor_control import G_MSS
from aircraft.wind import CALM
from sitl.lockstep.json_protocol import (
    MAGIC_16,
    MAGIC_32,
    PACKET_SIZES,
    FrameKind,
    FrameTracker,
    LockstepProtocolError,
    PhysicsSample,
    build_physics_reply,
    build_servo_packet,
    next_timestamp,
    parse_servo_packet,
)
from sitl.lockstep.physics import PHYSICS_RATE_HZ, LockstepPhysics, open_physics_socket
from sitl.ownship import TICK_HZ

NARDO = Site("Nardo Airfield", 40.583400556, -79.899774722, 300.0)

# --------------------------------------------------------------------------- the test double

_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_VEC3 = re.compile(rf"\[\s*({_FLOAT}),\s*({_FLOAT}),\s*({_FLOAT})")
_QUAT = re.compile(rf"\[\s*({_FLOAT}),\s*({_FLOAT}),\s*({_FLOAT}),\s*({_FLOAT})")
_STRTOD = re.compile(rf"\s*({_FLOAT})")

# SIM_JSON.h keytable: section, key, type, required
_KEYTABLE = (
    ("", "timestamp", "double", True),
    ("imu", "gyro", "vec3", True),
    ("imu", "accel_body", "vec3", True),
    ("", "position", "vec3", True),
    ("", "attitude", "vec3", False),
    ("", "quaternion", "quat", False),
    ("", "velocity", "vec3", True),
)


def sitl_parse_sensors(text: str) -> dict[str, object] | None:
    """SITL's JSON::parse_sensors: the fields found, or None when a required one is missing.

    Stricter than SITL in one place: a vector that does not scan rejects the frame (SITL
    would go on with the fields before it).
    """
    out: dict[str, object] = {}
    for section, key, kind, required in _KEYTABLE:
        p = text.find(section)
        if p < 0:
            if required:
                return None
            continue
        p += len(section) + 1
        q = text.find(key, p)
        if q < 0:
            if required:
                return None
            continue
        rest = text[q + len(key) + 2:]
        if kind == "double":
            m = _STRTOD.match(rest)
            out[key] = float(m.group(1)) if m else 0.0
        else:
            m = (_VEC3 if kind == "vec3" else _QUAT).match(rest)
            if m is None:
                return None
            out[key] = tuple(float(g) for g in m.groups())
    if "attitude" not in out and "quaternion" not in out:
        return None
    return out


@dataclass
class SitlJsonTestDouble:
    """A test double of ArduPilot SITL's JSON backend (the SITL end of the link).

    Attributes:
        port: the physics' UDP port on 127.0.0.1.
        channels: 16 or 32 (servo packet layout).
        frame_counter: SITL's frame counter (advanced per accepted reply).
        time_now_us: SITL's clock, us.
        last_timestamp_s: the last physics timestamp accepted, s.
        resets: physics resets seen (timestamp went backwards).
        accepted: the parsed replies, in order.
    """

    port: int
    channels: int = 16
    frame_counter: int = 0
    time_now_us: int = 0
    last_timestamp_s: float = 0.0
    resets: int = 0
    accepted: list[dict[str, object]] = field(default_factory=list)
    _buffer: bytes = b""

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)

    def send_frame(self, pwm: list[int], frame_count: int | None = None) -> None:
        """Send a servo packet (frame_count: default the double's own counter)."""
        count = self.frame_counter if frame_count is None else frame_count
        packet = build_servo_packet(count, pwm, PHYSICS_RATE_HZ, self.channels)
        self.sock.sendto(packet, ("127.0.0.1", self.port))

    def feed(self, data: bytes) -> bool:
        """SITL's recv_fdm on one datagram: True when a frame was accepted."""
        self._buffer += data.replace(b"\n", b"\0")
        buf = self._buffer
        p2 = buf.rfind(b"\0")
        if p2 <= 0:
            return False
        p1 = buf.rfind(b"\0", 0, p2)
        if p1 < 0:
            return False
        fields = sitl_parse_sensors(buf[p1 + 1:p2].decode("ascii"))
        self._buffer = buf[p2:]
        if fields is None:
            return False
        ts = float(fields["timestamp"])  # type: ignore[arg-type]
        if ts < self.last_timestamp_s:
            self.resets += 1
            deltat = 0.0
        else:
            deltat = ts - self.last_timestamp_s
        self.time_now_us = int(float(self.time_now_us) + deltat * 1.0e6)  # uint64 += double
        self.last_timestamp_s = ts
        self.frame_counter += 1
        self.accepted.append(fields)
        return True

    def receive(self, timeout_s: float = 2.0) -> bool:
        """Wait for one reply; True if it was accepted, False on a timeout."""
        self.sock.settimeout(timeout_s)
        try:
            data, _ = self.sock.recvfrom(65536)
        except TimeoutError:
            return False
        return self.feed(data)

    def close(self) -> None:
        self.sock.close()


# --------------------------------------------------------------------------- wire format


def test_both_servo_layouts_parse() -> None:
    pwm = [1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800]
    for channels, magic in ((16, MAGIC_16), (32, MAGIC_32)):
        data = build_servo_packet(77, pwm, 800, channels)
        assert len(data) == PACKET_SIZES[magic] == 8 + 2 * channels
        frame = parse_servo_packet(data)
        assert frame.magic == magic
        assert frame.frame_rate_hz == 800 and frame.frame_count == 77
        assert len(frame.pwm_us) == channels
        assert list(frame.pwm_us[:8]) == pwm and set(frame.pwm_us[8:]) == {0}
        u = frame.motor_commands()
        assert u == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])


def test_servo_packet_checks() -> None:
    good = build_servo_packet(1, [1500] * 6)
    with pytest.raises(LockstepProtocolError, match="magic 1234"):
        parse_servo_packet(b"\xd2\x04" + good[2:])
    with pytest.raises(LockstepProtocolError, match="expected 40"):
        parse_servo_packet(good[:-2])
    with pytest.raises(LockstepProtocolError, match="too short"):
        parse_servo_packet(b"\x1a")
    with pytest.raises(LockstepProtocolError, match="allowed 16 or 32"):
        build_servo_packet(1, [1500], channels=8)
    # PWM outside 1000..2000 (or a channel at 0 before outputs start) clips to 0..1
    assert parse_servo_packet(build_servo_packet(1, [0, 900, 2100, 1000, 2000, 1500])
                              ).motor_commands() == [0.0, 0.0, 1.0, 0.0, 1.0, 0.5]


def _sample(**kw: object) -> PhysicsSample:
    base = dict(timestamp_s=12.345678901234567, gyro_body=(0.01, -0.02, 0.03),
                accel_body=(0.1, -0.2, -9.80665), p_ned=(1234.5678901, -2.5, -30.0),
                v_ned=(10.0, 0.5, -0.25), euler_rad=(0.05, -0.3, 3.1))
    base.update(kw)
    return PhysicsSample(**base)  # type: ignore[arg-type]


def test_reply_passes_sitl_field_checks() -> None:
    reply = build_physics_reply(_sample())
    assert reply.startswith(b"\n") and reply.endswith(b"\n")  # SITL needs both NULs
    fields = sitl_parse_sensors(reply.decode().strip())
    assert fields is not None
    assert fields["timestamp"] == 12.345678901234567  # exact double: SITL differences it
    assert fields["gyro"] == pytest.approx((0.01, -0.02, 0.03))
    assert fields["accel_body"] == pytest.approx((0.1, -0.2, -9.80665))
    assert fields["position"] == pytest.approx((1234.5678901, -2.5, -30.0), abs=1e-9)
    assert fields["velocity"] == pytest.approx((10.0, 0.5, -0.25))
    assert fields["attitude"] == pytest.approx((0.05, -0.3, 3.1))
    with pytest.raises(LockstepProtocolError, match="non-finite"):
        build_physics_reply(_sample(p_ned=(math.nan, 0.0, 0.0)))


def test_double_rejects_what_sitl_rejects() -> None:
    text = build_physics_reply(_sample()).decode().strip()
    assert sitl_parse_sensors(text) is not None
    for key in ("timestamp", "gyro", "accel_body", "position", "velocity"):
        assert sitl_parse_sensors(text.replace(f'"{key}"', '"x"')) is None, key
    assert sitl_parse_sensors(text.replace('"attitude"', '"x"')) is None  # nor quaternion
    quat = text.replace('"attitude":[0.05,-0.3,3.1]', '"quaternion":[1,0,0,0]')
    assert sitl_parse_sensors(quat) is not None
    # a blank between colon and bracket breaks SITL's sscanf("[%f, ...")
    assert sitl_parse_sensors(text.replace('"gyro":[', '"gyro": [')) is None
    # one newline-framed reply alone (no leading newline) is not parsed by SITL's framing
    double = SitlJsonTestDouble(port=9)
    try:
        assert not double.feed(build_physics_reply(_sample()).lstrip(b"\n"))
        assert double.feed(build_physics_reply(_sample()))
    finally:
        double.close()


def test_next_timestamp_keeps_sitl_clock_exact() -> None:
    step_us = 1_000_000 // PHYSICS_RATE_HZ
    ts, clock_us, naive_us, naive_last = 0.0, 0, 0, 0.0
    naive_short = 0
    for n in range(1, 120_001):  # 150 s of physics
        new = next_timestamp(ts, step_us)
        clock_us = int(float(clock_us) + (new - ts) * 1.0e6)
        ts = new
        naive = n * step_us * 1e-6
        inc = int(float(naive_us) + (naive - naive_last) * 1.0e6) - naive_us
        naive_short += inc < step_us
        naive_us += inc
        naive_last = naive
        if n % 1000 == 0:
            assert clock_us == n * step_us
    assert 0.0 <= ts - 120_000 * step_us * 1e-6 < 1e-8
    assert naive_short > 0  # n * dt timestamps would lose microseconds


def test_frame_tracker_classifies_counts() -> None:
    t = FrameTracker()
    kinds = [t.classify(c) for c in (0, 1, 2, 2, 3, 6, 7, 0, 1)]
    assert kinds == [FrameKind.NEW, FrameKind.NEW, FrameKind.NEW, FrameKind.REPEATED,
                     FrameKind.NEW, FrameKind.LOST, FrameKind.NEW, FrameKind.RESTART,
                     FrameKind.NEW]
    assert (t.repeated, t.lost, t.restarts, t.last_count) == (1, 2, 1, 1)


# --------------------------------------------------------------------------- the server


@pytest.fixture
def link() -> tuple[LockstepPhysics, SitlJsonTestDouble]:
    physics = LockstepPhysics(NARDO, CALM, np.array([100.0, -50.0, 0.0]), 0.5)
    physics.attach(open_physics_socket(0))
    port = physics._sock.getsockname()[1]  # type: ignore[union-attr]
    double = SitlJsonTestDouble(port=port)
    yield physics, double
    double.close()
    physics.close()


def _exchange(physics: LockstepPhysics, double: SitlJsonTestDouble, pwm: list[int],
              frames: int, **send: int) -> int:
    """Run frames round trips (double sends, physics answers); accepted replies."""
    ok = 0
    for _ in range(frames):
        double.send_frame(pwm, **send)
        physics.serve_one()
        ok += double.receive(1.0)
    return ok


@pytest.mark.parametrize("channels", [16, 32])
def test_ground_then_liftoff_over_udp(link: tuple[LockstepPhysics, SitlJsonTestDouble],
                                      channels: int) -> None:
    physics, double = link
    double.channels = channels
    assert _exchange(physics, double, [1000] * 6, 80) == 80
    rest = double.accepted[-1]
    assert rest["accel_body"] == pytest.approx((0.0, 0.0, -G_MSS))
    assert rest["position"] == (0.0, 0.0, 0.0) and rest["velocity"] == (0.0, 0.0, 0.0)
    assert rest["attitude"] == pytest.approx((0.0, 0.0, 0.5))
    assert physics.grounded and physics.truth()[:3] == (100.0, -50.0, 0.0)
    # SITL's clock advanced exactly one frame per accepted reply
    assert double.time_now_us == 80 * (1_000_000 // PHYSICS_RATE_HZ)
    # full throttle: thrust beats weight after the spin-up, the X6 climbs
    assert _exchange(physics, double, [1900] * 6, 400) == 400
    assert not physics.grounded and physics.stats().liftoffs == 1
    up = double.accepted[-1]
    assert up["position"][2] < -1.0 and up["velocity"][2] < -2.0  # type: ignore[index]
    assert up["accel_body"][2] < -G_MSS  # type: ignore[index]
    assert physics.frames == 480 and double.frame_counter == 480


def test_repeated_lost_and_restart(link: tuple[LockstepPhysics, SitlJsonTestDouble]) -> None:
    physics, double = link
    assert _exchange(physics, double, [1900] * 6, 300) == 300
    assert not physics.grounded
    # SITL re-sends a frame it already has the answer to: not answered twice, not stepped
    double.send_frame([1900] * 6, frame_count=double.frame_counter - 1)
    assert not physics.serve_one()
    assert not double.receive(0.2)
    assert physics.stats().repeated == 1 and physics.frames == 300
    # a gap in the counts: counted as lost, the frame is still stepped and answered
    double.frame_counter += 3
    assert _exchange(physics, double, [1900] * 6, 1) == 1
    assert physics.stats().lost == 3 and physics.frames == 301
    # SITL restarts (count 0): vehicle back home on the ground, clock back to 0
    double.frame_counter = 0
    assert _exchange(physics, double, [1000] * 6, 1) == 1
    assert physics.stats().restarts == 1 and physics.grounded and physics.frames == 1
    assert double.resets == 1  # the timestamp went backwards: SITL's "physics reset"
    assert double.accepted[-1]["position"] == (0.0, 0.0, 0.0)
    # garbage is counted and ignored
    double.sock.sendto(b"\x00" * 12, ("127.0.0.1", double.port))
    assert not physics.serve_one()
    assert physics.stats().bad_packets == 1


def test_run_until_reaches_the_tick(link: tuple[LockstepPhysics, SitlJsonTestDouble]) -> None:
    physics, double = link
    stop = threading.Event()

    def sitl() -> None:  # the double as a free-running SITL
        while not stop.is_set():
            double.send_frame([1000] * 6)
            while not double.receive(0.05) and not stop.is_set():
                double.send_frame([1000] * 6)  # SITL re-sends when no reply came

    thread = threading.Thread(target=sitl, daemon=True)
    thread.start()
    try:
        for tick in (5, 10, 15, 600):
            physics.run_until(tick / TICK_HZ, wall_timeout_s=5.0)
            lead = physics.time_s - tick / TICK_HZ
            assert -1e-12 < lead < physics.dt_s - 1e-12, (tick, lead)
        assert physics.frames == 800  # 1 s at 800 Hz, exactly
    finally:
        stop.set()
        thread.join(timeout=2.0)


def test_reply_tells_sitl_not_to_pace_itself() -> None:
    """``no_time_sync``: SITL runs at --speedup 1 without sleeping (see LockstepOwnshipConfig).

    SITL's parser finds ``no_time_sync`` with strstr and reads the value after ``":``.
    """
    text = build_physics_reply(_sample()).decode("ascii")
    at = text.index("no_time_sync") + len("no_time_sync") + 2
    assert text[at - 2:at] == '":' and int(re.match(r"\d+", text[at:]).group()) == 1  # type: ignore[union-attr]
    assert sitl_parse_sensors(text.strip()) is not None  # the other fields still parse


def test_free_run_holds_sitl_at_the_cap_then_moves_on(
        link: tuple[LockstepPhysics, SitlJsonTestDouble]) -> None:
    """The free run ends at the same frame however fast SITL ran against the caller's waits."""
    import time

    physics, double = link
    stop = threading.Event()

    def sitl() -> None:  # a free-running SITL: re-sends its frame while no reply comes
        while not stop.is_set():
            double.send_frame([1000] * 6)
            while not double.receive(0.02) and not stop.is_set():
                double.send_frame([1000] * 6)

    thread = threading.Thread(target=sitl, daemon=True)
    thread.start()
    try:
        physics.start_free_run(cap_frame=400, extend_frames=400, hold_wall_s=0.6)
        deadline = time.monotonic() + 5.0
        while physics.frames < 400:
            assert time.monotonic() < deadline
            time.sleep(0.005)
        time.sleep(0.3)
        assert physics.frames == 400  # held there, SITL's re-sends not answered
        deadline = time.monotonic() + 5.0
        while physics.frames < 800:  # still running after the hold: on to the next step
            assert time.monotonic() < deadline
            time.sleep(0.005)
        time.sleep(0.1)
        physics.stop_free_run()
        assert physics.frames == 800 and physics.free_run_cap == 800
        assert physics.stats().repeated > 0 and physics.stats().lost == 0
    finally:
        stop.set()
        thread.join(timeout=2.0)


def test_a_resent_frame_does_not_count_as_sitl_waiting(
        link: tuple[LockstepPhysics, SitlJsonTestDouble]) -> None:
    """SITL re-sends a frame after 1 s without a reply; that copy may still be queued when
    SITL, answered, runs its loop (reading its serial ports): it is no sign SITL waits."""
    physics, double = link
    assert _exchange(physics, double, [1000] * 6, 5) == 5
    double.send_frame([1000] * 6, frame_count=double.frame_counter - 1)  # the late copy
    assert not physics.wait_sitl_waiting(0.3)  # consumed; no new frame came
    assert physics.stats().repeated == 1
    double.send_frame([1000] * 6)  # SITL now waits on the next frame
    assert physics.wait_sitl_waiting(1.0)
    assert physics.serve_one() and physics.frames == 6


def test_frame_timing_answers_the_same_and_counts_cpu() -> None:
    """serve_one with frame_timing (the benchmarks' per-frame split) answers every frame as
    without it, and its three thread-CPU counters grow with the frames it served."""
    accepted = []
    for timing in (False, True):
        physics = LockstepPhysics(NARDO, CALM, np.array([100.0, -50.0, 0.0]), 0.5)
        physics.attach(open_physics_socket(0))
        physics.frame_timing = timing
        double = SitlJsonTestDouble(port=physics._sock.getsockname()[1])  # type: ignore[union-attr]
        try:
            assert _exchange(physics, double, [1900] * 6, 600) == 600
            accepted.append(double.accepted)
            counters = (physics.recv_cpu_ns, physics.frame_cpu_ns, physics.send_cpu_ns)
            if timing:
                assert all(c > 0 for c in counters)
                assert physics.frame_cpu_ns / 600 < 1e6  # per frame: microseconds, not more
            else:
                assert counters == (0, 0, 0)
        finally:
            double.close()
            physics.close()
    assert accepted[0] == accepted[1] and not physics.grounded


@pytest.mark.parametrize("timing", [False, True])
def test_before_reply_runs_once_after_the_next_frame_before_its_answer(
        link: tuple[LockstepPhysics, SitlJsonTestDouble], timing: bool) -> None:
    """The deliveries' hook: called once, after a frame was stepped and before SITL has its
    answer; not for a datagram that steps nothing (a repeated count), then cleared."""
    physics, double = link
    physics.frame_timing = timing
    assert _exchange(physics, double, [1000] * 6, 5) == 5
    calls: list[tuple[int, bool]] = []

    def hook() -> None:
        double.sock.setblocking(False)
        try:
            answered = bool(double.sock.recv(65536, socket.MSG_PEEK))
        except BlockingIOError:
            answered = False
        finally:
            double.sock.setblocking(True)
        calls.append((physics.frames, answered))

    physics.before_reply = hook
    double.send_frame([1000] * 6, frame_count=double.frame_counter - 1)  # a repeat: no step
    assert not physics.serve_one() and calls == [] and physics.before_reply is hook
    assert _exchange(physics, double, [1000] * 6, 3) == 3
    assert calls == [(6, False)]  # the first frame stepped, its answer not yet sent
    assert physics.before_reply is None and physics.stats().repeated == 1
