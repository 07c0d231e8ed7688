"""The lockstep physics' per-frame fast path gives the same bytes as the general path."""

from __future__ import annotations

import numpy as np

from aircraft.geodesy import Site
from aircraft.wind import CALM
from sitl.lockstep import json_protocol as jp
from sitl.lockstep.json_protocol import FrameKind, build_servo_packet, parse_servo_packet
from sitl.lockstep.physics import LockstepPhysics

NARDO = Site("Nardo Airfield", 40.583400556, -79.899774722, 300.0)


class GeneralPathPhysicsTestDouble:
    """A LockstepPhysics answering every frame through the general path (dataclass parse,
    ServoFrame.motor_commands, a fresh state read for the reply, str formatting): the
    reference the fast path must reproduce byte for byte. It wraps the physics rather than
    subclassing it: the compiled build's LockstepPhysics is a native class."""

    def __init__(self, physics: LockstepPhysics) -> None:
        self.physics = physics

    def handle_datagram(self, data: bytes) -> bytes | None:
        p = self.physics
        try:
            frame = parse_servo_packet(data)
        except jp.LockstepProtocolError:
            p.bad_packets += 1
            return None
        kind = p.tracker.classify(frame.frame_count)
        if kind is FrameKind.REPEATED:
            return None
        if kind is FrameKind.RESTART:
            p._reset_vehicle()
        p.frame_rate_hz = frame.frame_rate_hz
        p.pwm_us = frame.pwm_us
        p._step(frame.motor_commands())
        p._ts = jp.next_timestamp(p._ts, p.step_us)
        p._airborne_state = None  # the reply reads the state again
        values = p._reply_values()
        assert all(np.isfinite(values))
        return (jp._REPLY_FORMAT % values).encode("ascii")


def _frames() -> list[bytes]:
    """Ground, spool-up, liftoff, a climb with varied PWM (some out of range), a repeated, a
    lost and a 32-channel frame, a SITL restart, then flight again."""
    rng = np.random.default_rng(7)
    out, count = [], 0
    for i in range(1500):
        count += 1
        if i < 200:
            pwm = [1000 + 4 * i] * 6
        else:
            pwm = [int(v) for v in rng.integers(1550, 1800, 6)]
            if i % 97 == 0:
                pwm[2] = 900 if i % 2 else 2100
        out.append(build_servo_packet(count, pwm))
        if i == 400:
            out.append(build_servo_packet(count, pwm))  # repeated
        if i == 500:
            count += 3  # lost
        if i == 600:
            count += 1
            out.append(build_servo_packet(count, pwm, channels=32))
        if i == 900:
            count = 0  # restart
    out.append(b"\x00" * 40)  # a bad magic of the fast path's length
    return out


def test_fast_path_matches_general_path_byte_for_byte() -> None:
    fast = LockstepPhysics(NARDO, CALM, np.array([100.0, -50.0, 0.0]), 0.5)
    ref = GeneralPathPhysicsTestDouble(
        LockstepPhysics(NARDO, CALM, np.array([100.0, -50.0, 0.0]), 0.5))
    replies = 0
    for data in _frames():
        a, b = fast.handle_datagram(data), ref.handle_datagram(data)
        assert a == b
        replies += a is not None
    assert fast.liftoffs >= 1 and not fast.grounded
    assert fast.stats() == ref.physics.stats()
    assert fast.tracker.repeated == 1 and fast.tracker.lost == 3 and fast.tracker.restarts == 1
    assert fast.bad_packets == 1 and replies > 1400
    assert fast.sample() == ref.physics.sample()
    assert fast.pwm_us == ref.physics.pwm_us
    assert fast.frame_rate_hz == ref.physics.frame_rate_hz


def test_bytes_template_formats_like_the_str_template() -> None:
    rng = np.random.default_rng(3)
    for _ in range(2000):
        v = tuple(float(x) for x in rng.standard_normal(16) * 10.0 ** rng.integers(-12, 12, 16))
        assert jp.format_reply(v) == (jp._REPLY_FORMAT % v).encode("ascii")
