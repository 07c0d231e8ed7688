"""The embedded ownship: the JSBSim X6 hexarotor flown the way ArduCopter's GUIDED mode flies.

No ArduPilot needed. It answers SET_POSITION_TARGET_LOCAL_NED-like velocity + yaw-rate
setpoints (type_mask 1479) with :class:`aircraft.multirotor.X6Ownship`'s GUIDED-like cascade
(velocity shaping WPNAV_ACCEL 2.5 m/s^2 / PSC_JERK_XY 5 m/s^3, position-stabilised velocity
PID, ANGLE_MAX 30 deg, body-z yaw rate), fitted to a real ArduCopter SITL's responses
(tests/data/arducopter-sitl-guided/). Like ArduCopter it honours GUID_TIMEOUT: when no setpoint
has arrived for ``guid_timeout_s`` (3 s), it commands zero velocity and zero yaw rate (a
shaped stop, then a hold) until the next setpoint.

Fit (tests/integration/test_embedded_ownship.py replays the reference commands at 50 Hz;
model figures at 120 Hz physics, reference in brackets):

- 0 -> 10 m/s step: 10/50/90 % at 0.76/2.41/4.68 s (0.77/2.38/4.57), steady 10.02 (10.03),
  stop below 1 m/s after 3.89 s (3.87), stopping distance 23.8 m (23.75);
- 10 -> 5 m/s: level 4.97 (4.95); 5 -> 15 m/s: lean-limited top speed 10.12 m/s (10.14);
- turns at 10 m/s: course rate 15.8 / 18.4 deg/s for 20 / 45 deg/s commanded (16.2 / 17.1),
  speed dip 8 / 21 % (8 / 22 %), final heading 103 / 98 deg (103.5 / 101.8: body-z yaw rate);
- 30 deg/s yaw-rate step: 10/50/90 % at 0.13/0.24/0.36 s (0.12/0.24/0.36), peak 37.2 (36.7).

Timing: the encounter clock ticks at 600 Hz; the X6 steps every ``physics_period_ticks`` (5 =
120 Hz). A setpoint sent at tick k takes effect at the first physics step after k.
"""

from __future__ import annotations

import numpy as np

from aircraft.base import AircraftError, CommandResult
from aircraft.geodesy import Site
from aircraft.multirotor import X6Ownship
from aircraft.wind import CALM, Wind
from sitl.ownship import TICK_HZ, OwnshipFault, OwnshipFaultKind, OwnshipOdometry, VelocitySetpoint

AUTOPILOT_VERSION = "embedded-arducopter-guided-model 0.1"


class EmbeddedOwnship:
    """In-process ownship: X6Ownship behind the :class:`sitl.ownship.Ownship` protocol.

    Args:
        site: origin of the NED frame.
        wind: steady wind (and turbulence) of the card.
        physics_period_ticks: physics step in 600 Hz ticks (a divisor of 600, at most 10 =
            60 Hz; default 5 = 120 Hz).
        turbulence_seed: seed of JSBSim's turbulence (from the run's SeedSequence).
        guid_timeout_s: GUID_TIMEOUT, s: stop when no setpoint came for this long.
    """

    def __init__(
        self,
        site: Site,
        wind: Wind = CALM,
        physics_period_ticks: int = 5,
        turbulence_seed: int = 0,
        guid_timeout_s: float = 3.0,
    ) -> None:
        period = int(physics_period_ticks)
        if period <= 0 or TICK_HZ % period != 0 or period > 10:
            raise AircraftError(
                f"physics_period_ticks={physics_period_ticks!r} must be a positive divisor of "
                f"{TICK_HZ} of at most 10 (60 Hz physics or faster; default 5 = 120 Hz)"
            )
        self.physics_period_ticks = period
        self.dt_s = period / TICK_HZ
        self.aircraft = X6Ownship(site, wind, self.dt_s, turbulence_seed)
        self._timeout_ticks = int(round(guid_timeout_s * TICK_HZ))
        self._tick = 0
        self._t0_tick = 0
        self._last_setpoint_tick: int | None = None
        self._timed_out = False
        self._reset_done = False
        self.last_command_result: CommandResult | None = None
        """What the X6 did with the latest setpoint (clipped to the envelope, or not)."""

    @property
    def autopilot_version(self) -> str:
        """Name and version of the model behind this ownship."""
        return AUTOPILOT_VERSION

    @property
    def tick(self) -> int:
        """The encounter tick the ownship has been flown to."""
        return self._tick

    @property
    def timed_out(self) -> bool:
        """True while GUID_TIMEOUT holds the ownship stopped."""
        return self._timed_out

    def reset(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float, tick: int) -> None:
        """Place the ownship at p_ned (3,) m flying v_ned (3,) m/s, heading yaw_rad, at tick.

        It holds v_ned (as if that setpoint had just arrived) until the first setpoint.
        """
        self.aircraft.reset(p_ned, v_ned, yaw_rad)
        self.aircraft.command_velocity(np.asarray(v_ned, dtype=float), 0.0)
        self._tick = int(tick)
        self._t0_tick = int(tick)
        self._last_setpoint_tick = int(tick)
        self._timed_out = False
        self._reset_done = True

    def send_setpoint(self, setpoint: VelocitySetpoint, tick: int) -> None:
        """Hand over a velocity + yaw-rate setpoint at tick; it holds until the next one.

        Setpoints outside the envelope are clipped; the clip is in ``last_command_result``.
        """
        if not self._reset_done:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE, "send_setpoint before reset")
        self.last_command_result = self.aircraft.command_velocity(
            setpoint.v_ned, float(setpoint.yaw_rate_rad_s)
        )
        self._last_setpoint_tick = int(tick)
        self._timed_out = False

    def advance_to(self, tick: int) -> None:
        """Fly physics steps until the next step would pass tick (600 Hz ticks)."""
        if not self._reset_done:
            raise OwnshipFault(OwnshipFaultKind.STALE_STATE, "advance_to before reset")
        period = self.physics_period_ticks
        ac = self.aircraft
        while self._tick + period <= tick:
            if (
                not self._timed_out
                and self._last_setpoint_tick is not None
                and self._tick + period - self._last_setpoint_tick > self._timeout_ticks
            ):
                ac.command_velocity(np.zeros(3), 0.0)
                self._timed_out = True
            ac.step()
            self._tick += period

    def state_floats(self) -> tuple[float, ...]:
        """The truth state as 12 plain floats, the values :meth:`odometry` holds, without arrays.

        p_ned m, v_ned m/s, roll/pitch/yaw rad, body rates p, q, r rad/s (the loop reads it
        every physics step and builds the odometry only where something reads it).
        """
        return self.aircraft.read_state_floats()

    def odometry(self) -> OwnshipOdometry:
        """Truth state of the model; time_s is the encounter clock (tick / 600 Hz), s."""
        a = np.array(self.aircraft.read_state_floats())  # one allocation; fields are views
        a.flags.writeable = False
        return OwnshipOdometry(
            time_s=self._tick / TICK_HZ,
            p_ned=a[0:3],
            v_ned=a[3:6],
            euler_rad=a[6:9],
            omega_body=a[9:12],
        )

    def close(self) -> None:
        """Nothing to release (in-process model)."""
