"""The embedded ownship replays the ArduCopter SITL GUIDED reference profiles.

Each profile's command columns (cmd_vn, cmd_ve, cmd_yaw_rate) are re-sent at 50 Hz, the
ownship starts in the reference's initial state (hover or 10 m/s north at 30 m), and the
summary figures (tests/data/arducopter-sitl-guided/summary.txt) are asserted within the
tolerances stated at each test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from aircraft.base import AircraftError
from aircraft.geodesy import Site
from sitl.embedded import EmbeddedOwnship
from sitl.ownship import TICK_HZ, Ownship, VelocitySetpoint

REF_DIR = Path(__file__).resolve().parents[1] / "data" / "arducopter-sitl-guided"
SITE = Site("arducopter-sitl-home", 40.583401, -79.899775, 300.0)
SETPOINT_PERIOD_TICKS = 12  # 50 Hz


@dataclass(frozen=True)
class Trace:
    """Replayed response sampled at every physics step."""

    t: np.ndarray  # (n,) s from the profile's t = 0
    v_ned: np.ndarray  # (n, 3) m/s
    euler: np.ndarray  # (n, 3) rad
    omega: np.ndarray  # (n, 3) rad/s
    p_ned: np.ndarray  # (n, 3) m


def load_profile(name: str) -> dict[str, np.ndarray]:
    data = np.genfromtxt(REF_DIR / f"{name}.csv", delimiter=",", names=True)
    return {k: np.asarray(data[k]) for k in data.dtype.names}


def replay(name: str, t_end: float | None = None) -> Trace:
    """Fly one reference profile's commands against a fresh embedded ownship."""
    ref = load_profile(name)
    t_ref = ref["t_s"]
    v0 = np.array([ref["cmd_vn"][0], ref["cmd_ve"][0], 0.0])
    own = EmbeddedOwnship(SITE)
    t0 = float(t_ref[0])
    own.reset(np.array([0.0, 0.0, -30.0]), v0, 0.0, tick=0)
    n_ticks = int(round(((t_end if t_end is not None else t_ref[-1]) - t0) * TICK_HZ))
    ts, vs, es, ws, ps = [], [], [], [], []
    period = own.physics_period_ticks
    for tick in range(0, n_ticks + 1):
        if tick % SETPOINT_PERIOD_TICKS == 0:
            t = t0 + tick / TICK_HZ
            i = max(0, int(np.searchsorted(t_ref, t + 1e-9, side="right")) - 1)
            sp = VelocitySetpoint(
                v_ned=np.array([ref["cmd_vn"][i], ref["cmd_ve"][i], 0.0]),
                yaw_rate_rad_s=math.radians(ref["cmd_yaw_rate"][i]),
            )
            own.send_setpoint(sp, tick)
        if tick % period == 0 and tick > 0:
            own.advance_to(tick)
            od = own.odometry()
            ts.append(t0 + tick / TICK_HZ)
            vs.append(od.v_ned)
            es.append(od.euler_rad)
            ws.append(od.omega_body)
            ps.append(od.p_ned)
    return Trace(np.array(ts), np.array(vs), np.array(es), np.array(ws), np.array(ps))


def crossing_time(t: np.ndarray, y: np.ndarray, level: float, t_from: float = 0.0) -> float:
    """First time after t_from where y crosses level (linear interpolation), s."""
    m = t >= t_from
    tt, yy = t[m], y[m]
    above = yy >= level if yy[0] < level else yy <= level
    i = int(np.argmax(above))
    if not above[i]:
        return math.inf
    if i == 0:
        return float(tt[0])
    return float(tt[i - 1] + (level - yy[i - 1]) * (tt[i] - tt[i - 1]) / (yy[i] - yy[i - 1]))


def mean_between(t: np.ndarray, y: np.ndarray, a: float, b: float) -> float:
    m = (t >= a) & (t <= b)
    return float(np.mean(y[m]))


def course_deg(tr: Trace) -> np.ndarray:
    return np.degrees(np.unwrap(np.arctan2(tr.v_ned[:, 1], tr.v_ned[:, 0])))


def course_rate_fit(tr: Trace, change_deg: float = 90.0) -> float:
    """Course rate, deg/s: linear fit over 20-80 % of the change (as the summary does)."""
    c = course_deg(tr)
    m = (tr.t >= 0.0) & (c >= 0.2 * change_deg) & (c <= 0.8 * change_deg)
    return float(np.polyfit(tr.t[m], c[m], 1)[0])


@pytest.fixture(scope="module")
def p1() -> Trace:
    return replay("p1_speed_step")


def test_embedded_is_an_ownship() -> None:
    own = EmbeddedOwnship(SITE)
    assert isinstance(own, Ownship)
    assert own.autopilot_version.startswith("embedded-arducopter-guided-model")


def test_speed_step_times(p1: Trace) -> None:
    vn = p1.v_ned[:, 0]
    # reference 0.77 / 2.38 / 4.57 s (DESIGN.md section 5: about 4.6 s to 90 %),
    # tolerance 0.5 s
    for frac, ref in ((0.1, 0.77), (0.5, 2.38), (0.9, 4.57)):
        t = crossing_time(p1.t, vn, 10.0 * frac)
        assert abs(t - ref) < 0.5, f"t{int(frac * 100)} = {t:.2f} s, reference {ref} s"


def test_speed_step_holds_and_stops(p1: Trace) -> None:
    vn = p1.v_ned[:, 0]
    steady = mean_between(p1.t, vn, 13.0, 15.0)
    assert abs(steady - 10.03) < 0.1, f"steady {steady:.3f} m/s, reference 10.03"
    speed = np.hypot(p1.v_ned[:, 0], p1.v_ned[:, 1])
    t_stop = crossing_time(p1.t, speed, 1.0, t_from=15.0) - 15.0
    assert abs(t_stop - 3.87) < 0.5, f"below 1 m/s after {t_stop:.2f} s, reference 3.87 s"
    alt_err = np.max(np.abs(p1.p_ned[:, 2] + 30.0))
    assert alt_err < 0.5, f"altitude deviation {alt_err:.2f} m"


def test_top_speed_lean_limited() -> None:
    tr = replay("p4_speed_5_15")
    speed = np.hypot(tr.v_ned[:, 0], tr.v_ned[:, 1])
    level5 = mean_between(tr.t, speed, 8.0, 10.0)
    assert abs(level5 - 4.954) < 0.3, f"5 m/s leg level {level5:.3f}"
    top = mean_between(tr.t, speed, 18.0, 20.0)
    assert abs(top - 10.137) < 0.3, f"top speed {top:.3f} m/s, reference 10.14 (cmd 15)"
    pitch = np.degrees(tr.euler[:, 1])
    assert np.min(pitch) > -30.5, "lean limit ANGLE_MAX 30 deg exceeded"


@pytest.mark.parametrize(
    ("name", "ref_rate", "ref_dip", "ref_yaw"),
    [("p2_turn_20dps", 16.22, 0.083, 103.47), ("p3_turn_45dps", 17.07, 0.222, 101.83)],
)
def test_turn_rate_accel_limited(
    name: str, ref_rate: float, ref_dip: float, ref_yaw: float
) -> None:
    tr = replay(name)
    rate = course_rate_fit(tr)
    assert abs(rate - ref_rate) < 2.0, f"course rate {rate:.2f} deg/s, reference {ref_rate}"
    final_course = course_deg(tr)[-1]
    assert abs(final_course - 90.0) < 2.0
    speed = np.hypot(tr.v_ned[:, 0], tr.v_ned[:, 1])
    dip = 1.0 - float(np.min(speed[tr.t > 0.0])) / 10.0
    assert abs(dip - ref_dip) < 0.05, f"speed dip {dip:.3f}, reference {ref_dip}"
    # the yaw-rate command acts about body z: pitched ~29 deg, the nose turns past 90 deg
    yaw = np.unwrap((tr.euler[:, 2] + np.pi) % (2.0 * np.pi) - np.pi)
    final_yaw = float(np.degrees(yaw)[-1])
    assert abs(final_yaw - ref_yaw) < 5.0, f"final yaw {final_yaw:.1f} deg, reference {ref_yaw}"


def test_yaw_rate_step() -> None:
    tr = replay("p5_yaw_rate_step")
    r = np.degrees(tr.omega[:, 2])
    t10 = crossing_time(tr.t, r, 3.0)
    t90 = crossing_time(tr.t, r, 27.0)
    rise = t90 - t10
    assert abs(rise - 0.24) < 0.1, f"10-90 % rise {rise:.3f} s, reference 0.24 s"
    steady = mean_between(tr.t, r, 3.0, 6.0)
    assert abs(steady - 30.0) < 1.0
    peak = float(np.max(r))
    assert abs(peak - 36.67) < 3.0, f"peak {peak:.2f} deg/s, reference 36.67"
    t_down = crossing_time(tr.t, r, 15.0, t_from=6.0) - 6.0
    assert abs(t_down - 0.23) < 0.1, f"stop: 50 % after {t_down:.3f} s, reference 0.23 s"


def test_guid_timeout_stops() -> None:
    own = EmbeddedOwnship(SITE)
    own.reset(np.array([0.0, 0.0, -30.0]), np.array([8.0, 0.0, 0.0]), 0.0, tick=0)
    own.send_setpoint(VelocitySetpoint(np.array([8.0, 0.0, 0.0]), 0.0), 0)
    own.advance_to(int(2.9 * TICK_HZ))
    assert not own.timed_out
    assert own.odometry().v_ned[0] > 7.5
    own.advance_to(int(3.1 * TICK_HZ))
    assert own.timed_out
    own.advance_to(int(10.0 * TICK_HZ))
    assert np.hypot(*own.odometry().v_ned[:2]) < 0.3
    own.send_setpoint(VelocitySetpoint(np.array([0.0, 3.0, 0.0]), 0.0), int(10.0 * TICK_HZ))
    assert not own.timed_out
    own.advance_to(int(12.9 * TICK_HZ))
    assert own.odometry().v_ned[1] > 2.5
    assert not own.timed_out
    own.advance_to(int(18.0 * TICK_HZ))  # that setpoint, too, times out after 3 s
    assert own.timed_out
    assert np.hypot(*own.odometry().v_ned[:2]) < 0.3


def test_setpoint_beyond_envelope_is_clipped() -> None:
    own = EmbeddedOwnship(SITE)
    own.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0, tick=0)
    own.send_setpoint(VelocitySetpoint(np.array([30.0, 0.0, 0.0]), math.radians(400.0)), 0)
    res = own.last_command_result
    assert res is not None and res.clipped
    assert "horizontal speed" in res.message and "yaw rate" in res.message


def test_physics_period_must_divide_600() -> None:
    for bad in (7, 0, 20):
        with pytest.raises(AircraftError, match="physics_period_ticks"):
            EmbeddedOwnship(SITE, physics_period_ticks=bad)
