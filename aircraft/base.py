"""The small interface every airframe offers (intruders and the ownship hexarotor)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from aircraft.state import AircraftState, AirframeDimensions


class AircraftError(ValueError):
    """Bad airframe input (unknown platform, impossible initial state); message names it."""


@dataclass(frozen=True)
class CommandResult:
    """What an airframe did with a command.

    Attributes:
        clipped: True when the command lay outside the envelope and was clipped to it.
        message: which limits were applied, e.g. "ground speed 40.0 m/s clipped to 30.0 m/s".
    """

    clipped: bool = False
    message: str = ""


@runtime_checkable
class Airframe(Protocol):
    """A JSBSim-flown aircraft with its own flight control on top.

    ``dt_s`` is fixed at construction (the physics rate); ``step`` advances exactly one dt_s.
    """

    name: str
    dimensions: AirframeDimensions
    dt_s: float

    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float) -> None:
        """Place the aircraft at p_ned (3,) m, flying v_ned (3,) m/s, heading yaw_rad, trimmed."""
        ...

    def command_course(
        self, course_rad: float, ground_speed_mps: float, altitude_m: float
    ) -> CommandResult:
        """Hold a course over ground (rad from North), ground speed (m/s) and altitude (m)."""
        ...

    def step(self) -> None:
        """Advance the aircraft by one dt_s."""
        ...

    def state(self) -> AircraftState:
        """Current truth state."""
        ...

    def read_state_floats(self) -> tuple[float, ...]:
        """Return the truth state as a 12-tuple of floats (cheap; used every physics tick).

        p_ned m, v_ned m/s, roll/pitch/yaw rad, body rates p, q, r rad/s.
        """
        ...


@runtime_checkable
class VelocityControlled(Protocol):
    """Multirotors also take NED velocity + yaw-rate setpoints."""

    def command_velocity(self, v_ned: np.ndarray, yaw_rate_rad_s: float) -> CommandResult:
        """Fly v_ned (3,) m/s with yaw rate yaw_rate_rad_s (body z, positive N->E)."""
        ...
