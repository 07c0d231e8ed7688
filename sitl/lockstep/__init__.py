"""Lockstep SITL: the project as ArduPilot's JSON physics backend, flying the JSBSim X6.

:mod:`sitl.lockstep.json_protocol` (the wire format), :mod:`sitl.lockstep.physics` (the
server stepping the X6 once per SITL frame), :mod:`sitl.lockstep.process` (SITL with
``--model JSON:127.0.0.1``) and :mod:`sitl.lockstep.ownship` (the ``Ownship``).
"""

from sitl.lockstep.json_protocol import (
    MAGIC_16,
    MAGIC_32,
    FrameKind,
    FrameTracker,
    LockstepProtocolError,
    PhysicsSample,
    ServoFrame,
    build_physics_reply,
    build_servo_packet,
    format_reply,
    next_timestamp,
    parse_servo_packet,
)
from sitl.lockstep.ownship import (
    PROJECT_PARAMS,
    ArduPilotLockstepOwnship,
    LockstepOwnshipConfig,
)
from sitl.lockstep.physics import PHYSICS_RATE_HZ, LockstepError, LockstepPhysics, PhysicsStats

__all__ = [
    "MAGIC_16",
    "MAGIC_32",
    "PHYSICS_RATE_HZ",
    "PROJECT_PARAMS",
    "ArduPilotLockstepOwnship",
    "FrameKind",
    "FrameTracker",
    "LockstepError",
    "LockstepOwnshipConfig",
    "LockstepPhysics",
    "LockstepProtocolError",
    "PhysicsSample",
    "PhysicsStats",
    "ServoFrame",
    "build_physics_reply",
    "build_servo_packet",
    "format_reply",
    "next_timestamp",
    "parse_servo_packet",
]
