"""The ownship interface every autopilot implements (embedded model, ArduPilot SITL, lockstep).

Time is the encounter's integer tick at :data:`TICK_HZ` (600 Hz). The loop calls, in order,
``reset`` once, then repeatedly ``send_setpoint`` (at the control rate) and ``advance_to``
(at the physics rate), reading ``odometry`` whenever it needs the ownship's state.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

TICK_HZ = 600
"""The encounter clock: every rate of the simulation divides it."""


@dataclass(frozen=True)
class VelocitySetpoint:
    """A GUIDED-mode velocity + yaw-rate setpoint (SET_POSITION_TARGET_LOCAL_NED, type_mask 1479).

    Attributes:
        v_ned: (3,) commanded velocity in the site's NED frame, m/s.
        yaw_rate_rad_s: commanded yaw rate about the body z axis (positive N->E), rad/s.
    """

    v_ned: np.ndarray
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class OwnshipOdometry:
    """What the autopilot reports of the ownship (its estimate; truth on the embedded model).

    Attributes:
        time_s: autopilot time of the sample, s.
        p_ned: (3,) position in the site's NED frame, m.
        v_ned: (3,) velocity in NED, m/s.
        euler_rad: (3,) roll, pitch, yaw, rad.
        omega_body: (3,) body rates p, q, r, rad/s.
    """

    time_s: float
    p_ned: np.ndarray
    v_ned: np.ndarray
    euler_rad: np.ndarray
    omega_body: np.ndarray


class OwnshipFaultKind(enum.Enum):
    """Why an autopilot stopped answering; the loop maps it to an AUTOPILOT_FAULT outcome."""

    LINK_LOST = "link_lost"
    PROCESS_EXITED = "process_exited"
    NOT_ARMABLE = "not_armable"
    MODE_REFUSED = "mode_refused"
    ARM_REFUSED = "arm_refused"
    STALE_STATE = "stale_state"


class OwnshipFault(RuntimeError):
    """Raised by an ownship when the autopilot behind it fails; the run ends with an outcome."""

    def __init__(self, kind: OwnshipFaultKind, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@runtime_checkable
class Ownship(Protocol):
    """The small protocol between the encounter loop and an autopilot."""

    @property
    def autopilot_version(self) -> str:
        """Name and version of the autopilot behind this ownship (recorded in results)."""
        ...

    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float, tick: int) -> None:
        """Place the ownship at p_ned (3,) m flying v_ned (3,) m/s with heading yaw_rad at tick."""
        ...

    def send_setpoint(self, setpoint: VelocitySetpoint, tick: int) -> None:
        """Hand the autopilot a new setpoint at tick; it holds until the next one."""
        ...

    def advance_to(self, tick: int) -> None:
        """Fly until the encounter clock reaches tick (600 Hz ticks)."""
        ...

    def odometry(self) -> OwnshipOdometry:
        """The ownship's latest state."""
        ...

    def close(self) -> None:
        """Release everything the ownship started (processes, sockets)."""
        ...
