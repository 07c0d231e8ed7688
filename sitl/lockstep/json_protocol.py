"""ArduPilot SITL's JSON physics protocol (``--model JSON:127.0.0.1``), both directions.

SITL -> physics (UDP, to port 9002 + 10 * instance), little-endian binary
(libraries/SITL/SIM_JSON.h)::

    uint16 magic        18458 (16 channels) or 29569 (32 channels, SERVO_32_ENABLE = 1)
    uint16 frame_rate   SITL's frame rate, Hz (informative: the physics chooses its step)
    uint32 frame_count  +1 per frame SITL accepted a reply to; 0 again after a SITL restart
    uint16 pwm[16|32]   servo outputs, us

Physics -> SITL: one JSON object per datagram, preceded and followed by a newline. SITL's
parser (``JSON::parse_sensors``) is no real JSON parser: it finds ``"<key>":`` with ``strstr``
(no blank between key, quote and colon), reads vectors with ``sscanf("[%f, %f, %f]")`` and
needs timestamp (s, absolute physics time), imu.gyro (rad/s, body FRD), imu.accel_body
(specific force, m/s^2, body FRD), position (m, NED from home), velocity (m/s, NED) and one of
attitude (roll, pitch, yaw, rad) or quaternion; the optional ``no_time_sync`` (1) stops SITL
pacing its frames against the wall clock. A reply without one of them is ignored (SITL
waits for the next), a timestamp that goes backwards is a "physics reset".

SITL's clock is an integer microsecond count advanced by ``(timestamp - last) * 1e6``,
truncated: :func:`next_timestamp` picks timestamps whose difference never truncates below the
physics step, so SITL's clock advances by exactly the step every frame.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

from sitl.lockstep.errors import LockstepProtocolError

MAGIC_16 = 18458
"""Magic of the 16-channel servo packet."""
MAGIC_32 = 29569
"""Magic of the 32-channel servo packet (SERVO_32_ENABLE = 1)."""

_HEADER = struct.Struct("<HHI")
_LAYOUTS = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}
PACKET_SIZES = {magic: layout.size for magic, layout in _LAYOUTS.items()}
"""Bytes per servo packet by magic: 40 (16 channels) and 72 (32 channels)."""
SERVO_16_SIZE = PACKET_SIZES[MAGIC_16]
"""Bytes of the 16-channel servo packet (40), the one ArduCopter sends by default."""
unpack_servo_16 = _LAYOUTS[MAGIC_16].unpack
"""Precompiled decoder of a 40-byte packet: (magic, frame_rate_hz, frame_count, pwm_us x 16).

For the per-frame fast path (:meth:`sitl.lockstep.physics.LockstepPhysics.handle_datagram`):
the caller checks the length and the magic, and falls back to :func:`parse_servo_packet`."""


@dataclass(frozen=True)
class ServoFrame:
    """One servo packet from SITL.

    Attributes:
        magic: MAGIC_16 or MAGIC_32.
        frame_rate_hz: SITL's frame rate field, Hz.
        frame_count: SITL's frame counter.
        pwm_us: (16,) or (32,) servo outputs, us (channel 1 first).
    """

    magic: int
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]

    def motor_commands(self, n_motors: int = 6, pwm_min_us: float = 1000.0,
                       pwm_max_us: float = 2000.0) -> list[float]:
        """Motor commands u = (PWM - min) / (max - min) of channels 1..n_motors, clipped to [0, 1].

        A channel at 0 (no output configured, SITL before the first output) reads as 0.
        """
        span = pwm_max_us - pwm_min_us
        out = []
        for pwm in self.pwm_us[:n_motors]:
            u = (pwm - pwm_min_us) / span
            out.append(0.0 if u < 0.0 else (1.0 if u > 1.0 else u))
        return out


def parse_servo_packet(data: bytes) -> ServoFrame:
    """Decode one servo datagram (either layout).

    Raises:
        LockstepProtocolError: wrong length for its magic, or an unknown magic.
    """
    if len(data) < _HEADER.size:
        raise LockstepProtocolError(f"servo packet of {len(data)} bytes: too short for a header")
    magic = _HEADER.unpack_from(data)[0]
    layout = _LAYOUTS.get(magic)
    if layout is None:
        raise LockstepProtocolError(
            f"servo packet magic {magic}: allowed {MAGIC_16} (16 channels) or {MAGIC_32} (32)")
    if len(data) != layout.size:
        raise LockstepProtocolError(
            f"servo packet with magic {magic} has {len(data)} bytes; expected {layout.size}")
    fields = layout.unpack(data)
    return ServoFrame(magic=magic, frame_rate_hz=fields[1], frame_count=fields[2],
                      pwm_us=tuple(fields[3:]))


def build_servo_packet(frame_count: int, pwm_us: tuple[int, ...] | list[int],
                       frame_rate_hz: int = 800, channels: int = 16) -> bytes:
    """Encode a servo packet as SITL sends it (for test doubles and benchmarks).

    Raises:
        LockstepProtocolError: channels is not 16 or 32, or too many PWM values.
    """
    magic = {16: MAGIC_16, 32: MAGIC_32}.get(channels)
    if magic is None:
        raise LockstepProtocolError(f"channels {channels}: allowed 16 or 32")
    if len(pwm_us) > channels:
        raise LockstepProtocolError(f"{len(pwm_us)} PWM values for {channels} channels")
    values = list(pwm_us) + [0] * (channels - len(pwm_us))
    return _LAYOUTS[magic].pack(magic, frame_rate_hz, frame_count, *values)


@dataclass(frozen=True)
class PhysicsSample:
    """What the physics answers to one servo frame.

    Attributes:
        timestamp_s: absolute physics time, s.
        gyro_body: (3,) body rates p, q, r (FRD), rad/s.
        accel_body: (3,) specific force at the IMU, body FRD, m/s^2 (level at rest: (0, 0, -g)).
        p_ned: (3,) position, NED from SITL's home, m.
        v_ned: (3,) velocity, NED, m/s.
        euler_rad: (3,) roll, pitch, yaw (ZYX), rad.
    """

    timestamp_s: float
    gyro_body: tuple[float, float, float]
    accel_body: tuple[float, float, float]
    p_ned: tuple[float, float, float]
    v_ned: tuple[float, float, float]
    euler_rad: tuple[float, float, float]


_REPLY_FORMAT = (
    '\n{"timestamp":%.17g,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
    '"position":[%.12g,%.12g,%.12g],"attitude":[%.9g,%.9g,%.9g],"velocity":[%.9g,%.9g,%.9g],'
    '"no_time_sync":1}\n'
)
"""Timestamp as an exact double (SITL differences it); position to 1e-12 relative (SITL reads
doubles); the rest to 9 digits, exact for the single-precision floats SITL reads them into.
``no_time_sync``: SITL does not sleep to hold its ``--speedup`` against the wall clock (the
physics sets the pace), so the lockstep SITL can run at ``--speedup 1`` flat out (see
:class:`sitl.lockstep.ownship.LockstepOwnshipConfig`)."""


REPLY_ORDER = ("timestamp", "gyro x", "gyro y", "gyro z", "accel_body x", "accel_body y",
               "accel_body z", "position n", "position e", "position d", "roll", "pitch", "yaw",
               "velocity n", "velocity e", "velocity d")
"""Order of the 16 values of :func:`format_reply`."""


_REPLY_BYTES = _REPLY_FORMAT.encode("ascii")
"""``_REPLY_FORMAT`` as a bytes template: ``bytes % floats`` formats with the same C routine as
``str %`` (the same text, bit for bit) without the str object and its encoding."""


def format_reply(values: tuple[float, ...]) -> bytes:
    """Encode the JSON reply from 16 floats in REPLY_ORDER (framed by newlines).

    Raises:
        LockstepProtocolError: a value is not finite (SITL would read garbage).
    """
    if not math.isfinite(sum(values)):
        raise LockstepProtocolError(f"non-finite value in the physics reply: {values}")
    return _REPLY_BYTES % values


def build_physics_reply(sample: PhysicsSample) -> bytes:
    """Encode the JSON reply of a sample, framed by newlines (precision: ``_REPLY_FORMAT``).

    Raises:
        LockstepProtocolError: a value is not finite (SITL would read garbage).
    """
    return format_reply(tuple(map(float, (sample.timestamp_s, *sample.gyro_body,
                                          *sample.accel_body, *sample.p_ned, *sample.euler_rad,
                                          *sample.v_ned))))


def next_timestamp(last_timestamp_s: float, step_us: int) -> float:
    """The timestamp one step after the last one, as SITL's clock will count it.

    SITL advances its integer-microsecond clock by ``(timestamp - last) * 1e6``, truncated; a
    difference one ulp short of the step (0.0025 is not a binary fraction) would lose 1 us.
    Starting from ``last + step``, the result is raised by ulps (in IEEE doubles, as SITL
    computes) until the difference counts as the full step: SITL's clock then moves by
    exactly step_us, while the timestamps run ahead of n * step by a few ulps per frame
    (measured: 1.3e-9 s after 150 s at 800 Hz).
    """
    step_s = step_us * 1e-6
    ts = last_timestamp_s + step_s
    while (ts - last_timestamp_s) * 1.0e6 < step_us:
        ts = math.nextafter(ts, math.inf)
    return ts


class FrameKind(enum.Enum):
    """What a frame count says about the link."""

    NEW = "new"
    """The next frame (or the first one): step the physics and answer."""
    REPEATED = "repeated"
    """The same count again: SITL re-sent it (it waited > 1 s wall); already answered."""
    LOST = "lost"
    """The count jumped ahead: frames were lost; step and answer this one."""
    RESTART = "restart"
    """The count went backwards: SITL restarted; reset the vehicle, then step and answer."""


@dataclass
class FrameTracker:
    """Classifies SITL's frame counts and counts the irregular ones.

    Attributes:
        last_count: the last frame count answered (None before the first).
        repeated: frames seen twice (not answered again).
        lost: frames missing from the sequence.
        restarts: SITL restarts seen (count went backwards).
    """

    last_count: int | None = None
    repeated: int = 0
    lost: int = 0
    restarts: int = 0

    def classify(self, frame_count: int) -> FrameKind:
        """Classify frame_count against the last one and update the counters."""
        last = self.last_count
        if last is None:
            kind = FrameKind.NEW
        elif frame_count == last + 1:
            kind = FrameKind.NEW
        elif frame_count == last:
            self.repeated += 1
            return FrameKind.REPEATED
        elif frame_count > last:
            self.lost += frame_count - last - 1
            kind = FrameKind.LOST
        else:
            self.restarts += 1
            kind = FrameKind.RESTART
        self.last_count = frame_count
        return kind
