"""Test doubles for the encounter loop (named as such; never used by the product)."""

from __future__ import annotations

import math

import numpy as np

from sitl.ownship import (
    TICK_HZ,
    OwnshipFault,
    OwnshipFaultKind,
    OwnshipOdometry,
    VelocitySetpoint,
)


class KinematicOwnshipDouble:
    """A first-order velocity follower standing in for an autopilot (time constant tau_s)."""

    autopilot_version = "kinematic-test-double"

    def __init__(self, tau_s: float = 1.0, fail_at_tick: int | None = None) -> None:
        self.tau_s = tau_s
        self.fail_at_tick = fail_at_tick
        self.setpoints: list[tuple[int, VelocitySetpoint]] = []
        self.closed = False

    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float, tick: int) -> None:
        self.p = np.array(p_ned, float)
        self.v = np.array(v_ned, float)
        self.yaw = float(yaw_rad)
        self.tick = tick
        self.cmd = VelocitySetpoint(self.v.copy(), 0.0)

    def send_setpoint(self, setpoint: VelocitySetpoint, tick: int) -> None:
        self.setpoints.append((tick, setpoint))
        self.cmd = setpoint

    def advance_to(self, tick: int) -> None:
        if self.fail_at_tick is not None and tick >= self.fail_at_tick:
            raise OwnshipFault(OwnshipFaultKind.LINK_LOST, "test double lost its link")
        dt = (tick - self.tick) / TICK_HZ
        alpha = 1.0 - math.exp(-dt / self.tau_s)
        self.v = self.v + alpha * (self.cmd.v_ned - self.v)
        self.p = self.p + self.v * dt
        self.yaw += self.cmd.yaw_rate_rad_s * dt
        self.tick = tick

    def odometry(self) -> OwnshipOdometry:
        return OwnshipOdometry(self.tick / TICK_HZ, self.p.copy(), self.v.copy(),
                               np.array([0.0, 0.0, self.yaw]), np.zeros(3))

    def close(self) -> None:
        self.closed = True
