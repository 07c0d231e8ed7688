"""SetpointConverter: u_safe -> velocity + yaw-rate setpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visafe.control import ActuationLimits, ControlError, SetpointConverter
from visafe.types import Odometry


def odo(
    v: float,
    chi: float,
    yaw: float | None = None,
    pitch: float = 0.0,
    roll: float = 0.0,
    z: float = -30.0,
) -> Odometry:
    return Odometry(
        time_s=0.0,
        p_ned=np.array([0.0, 0.0, z]),
        v_ned=np.array([v * math.cos(chi), v * math.sin(chi), 0.0]),
        euler_rad=np.array([roll, pitch, chi if yaw is None else yaw]),
        omega_body=np.zeros(3),
    )


def test_odometry_basis_steps_from_measured_state():
    conv = SetpointConverter(0.02, basis="odometry", compensate_pitch=False, k_yaw_per_s=0.0)
    sp = conv.convert(np.array([-2.0, 0.25]), odo(8.0, 0.5))
    assert sp.v_cmd_mps == pytest.approx(8.0 - 0.04)
    assert sp.chi_cmd_rad == pytest.approx(0.5 + 0.005)
    np.testing.assert_allclose(
        sp.v_ned, [7.96 * math.cos(0.505), 7.96 * math.sin(0.505), 0.0], atol=1e-12
    )
    assert sp.yaw_rate_rad_s == pytest.approx(0.25)
    # basis odometry ignores the previous command
    sp2 = conv.convert(np.array([-2.0, 0.25]), odo(8.0, 0.5))
    assert sp2.v_cmd_mps == pytest.approx(sp.v_cmd_mps)


def test_command_basis_integrates_u():
    conv = SetpointConverter(0.02, basis="command")
    o = odo(8.0, 0.0)
    for _ in range(50):  # 1 s at -1 m/s^2 and 0.2 rad/s, odometry frozen
        sp = conv.convert(np.array([-1.0, 0.2]), o)
    assert sp.v_cmd_mps == pytest.approx(7.0)
    assert sp.chi_cmd_rad == pytest.approx(0.2)
    conv.reset()
    assert conv.convert(np.zeros(2), o).v_cmd_mps == pytest.approx(8.0)
    conv.reset(5.0, 1.0)
    assert conv.convert(np.zeros(2), o).chi_cmd_rad == pytest.approx(1.0)


def test_command_basis_does_not_wind_up_beyond_limits():
    lim = ActuationLimits()
    conv = SetpointConverter(0.02, basis="command", limits=lim)
    for _ in range(500):
        sp = conv.convert(np.array([2.5, 0.0]), odo(10.0, 0.0))
    assert sp.v_cmd_mps == pytest.approx(lim.v_max_mps)


def test_yaw_rate_compensates_body_z_application():
    conv = SetpointConverter(0.02, k_yaw_per_s=0.0)
    pitch, roll = math.radians(-29.6), math.radians(-3.9)
    sp = conv.convert(np.array([0.0, 0.28]), odo(10.0, 0.0, pitch=pitch, roll=roll))
    r = sp.yaw_rate_rad_s
    assert r == pytest.approx(0.28 * math.cos(pitch) / math.cos(roll))
    # the Euler heading rate of a rotation about body z at rate r is r cos(phi)/cos(theta)
    assert r * math.cos(roll) / math.cos(pitch) == pytest.approx(0.28)


def test_euler_kinematics_of_body_z_rotation():
    """Independent check of the factor: rotate R about its own z axis, measure d(yaw)/dt."""
    from scipy.spatial.transform import Rotation

    pitch, roll, yaw, r, dt = math.radians(-29.0), math.radians(-4.0), 0.3, 0.25, 1e-6
    rot = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    rot2 = rot * Rotation.from_rotvec([0.0, 0.0, r * dt])  # body-frame rotation
    yaw2 = rot2.as_euler("ZYX")[0]
    assert (yaw2 - yaw) / dt == pytest.approx(r * math.cos(roll) / math.cos(pitch), rel=1e-5)


def test_heading_follows_course():
    conv = SetpointConverter(0.02, k_yaw_per_s=1.0, compensate_pitch=False)
    sp = conv.convert(np.zeros(2), odo(10.0, 0.0, yaw=-0.2))
    assert sp.yaw_rate_rad_s == pytest.approx(0.2)  # turns the nose back onto the course


def test_altitude_hold():
    conv = SetpointConverter(0.02, z_ref_m=-30.0, k_alt_per_s=0.5, vz_max_mps=1.0)
    assert conv.convert(np.zeros(2), odo(10.0, 0.0, z=-29.0)).v_ned[2] == pytest.approx(-0.5)
    assert conv.convert(np.zeros(2), odo(10.0, 0.0, z=-40.0)).v_ned[2] == pytest.approx(1.0)
    assert SetpointConverter(0.02).convert(np.zeros(2), odo(10.0, 0.0)).v_ned[2] == 0.0


def test_bad_input():
    with pytest.raises(ControlError, match="basis"):
        SetpointConverter(0.02, basis="measured")  # type: ignore[arg-type]
    with pytest.raises(ControlError, match="period_s"):
        SetpointConverter(0.0)
    with pytest.raises(ControlError, match="u_safe"):
        SetpointConverter(0.02).convert(np.array([np.nan, 0.0]), odo(1.0, 0.0))


def test_lead_basis_steps_over_the_response_time():
    conv = SetpointConverter(0.02, basis="lead", tau_v_s=1.5, tau_chi_s=0.8)
    sp = conv.convert(np.array([-1.0, 0.1]), odo(8.0, 0.3))
    assert sp.v_cmd_mps == pytest.approx(8.0 - 1.5)
    assert sp.chi_cmd_rad == pytest.approx(0.3 + 0.08)
    # measured basis: the previous command does not accumulate
    assert conv.convert(np.array([-1.0, 0.1]), odo(8.0, 0.3)).v_cmd_mps == pytest.approx(6.5)
    # first-order velocity loop v_dot = (v_cmd - v) / tau: achieved rate = u1
    assert (sp.v_cmd_mps - 8.0) / 1.5 == pytest.approx(-1.0)
    with pytest.raises(ControlError, match="tau_v_s"):
        SetpointConverter(0.02, basis="lead", tau_v_s=-1.0)


@pytest.mark.parametrize(
    ("name", "ramp_s"), [("p2_turn_20dps.csv", 4.5), ("p3_turn_45dps.csv", 2.0)]
)
def test_body_z_factor_against_arducopter_sitl(arducopter_reference_dir, name, ramp_s):
    """Real ArduCopter SITL turns: the heading advances at r cos(phi)/cos(theta) for the
    commanded yaw rate r (second half of the ramp), which the compensation inverts."""
    d = np.genfromtxt(arducopter_reference_dir / name, delimiter=",", names=True)
    t = d["t_s"]
    sel = (t > 0.5 * ramp_s) & (t < ramp_s)
    yaw_rate = np.gradient(d["yaw"], t)[sel].mean()  # deg/s
    roll, pitch = np.radians(d["roll"][sel]), np.radians(d["pitch"][sel])
    cmd = d["cmd_yaw_rate"][sel]
    predicted = (cmd * np.cos(roll) / np.cos(pitch)).mean()
    assert yaw_rate == pytest.approx(predicted, rel=0.03)
    assert abs(yaw_rate - cmd.mean()) > 0.05 * cmd.mean()  # uncompensated: > 5 % off
    # the converter's command for the wanted heading rate cmd gives back cmd
    conv = SetpointConverter(0.02, k_yaw_per_s=0.0)
    i = int(np.flatnonzero(sel)[len(np.flatnonzero(sel)) // 2])
    o = Odometry(
        time_s=0.0,
        p_ned=np.zeros(3),
        v_ned=np.array([d["vn"][i], d["ve"][i], 0.0]),
        euler_rad=np.radians([d["roll"][i], d["pitch"][i], d["yaw"][i]]),
        omega_body=np.zeros(3),
    )
    want = math.radians(cmd.mean())
    r = conv.convert(np.array([0.0, want]), o).yaw_rate_rad_s
    assert r * math.cos(o.euler_rad[0]) / math.cos(o.euler_rad[1]) == pytest.approx(want)


@pytest.mark.parametrize("basis", ["odometry", "command", "lead"])
@pytest.mark.parametrize(
    "field, index, value",
    [("v_ned", 0, math.nan), ("v_ned", 1, math.inf), ("v_ned", 2, -math.inf),
     ("euler_rad", 0, math.nan), ("euler_rad", 1, math.nan), ("euler_rad", 2, math.inf),
     ("p_ned", 2, math.nan)],
)
def test_nonfinite_odometry_commands_a_hover(basis, field, index, value):
    conv = SetpointConverter(0.02, basis=basis, z_ref_m=-30.0)
    good = conv.convert(np.array([0.5, 0.1]), odo(8.0, 0.5))
    assert not good.fail_safe
    bad = odo(8.0, 0.5)
    getattr(bad, field)[index] = value
    sp = conv.convert(np.array([0.5, 0.1]), bad)
    assert sp.fail_safe
    assert sp.v_ned.tolist() == [0.0, 0.0, 0.0] and sp.yaw_rate_rad_s == 0.0 and sp.v_cmd_mps == 0.0
    assert sp.chi_cmd_rad == good.chi_cmd_rad  # the last good course, for the log
    # the next good odometry restarts the command basis from the measured state
    again = conv.convert(np.array([0.0, 0.0]), odo(8.0, 0.5))
    assert not again.fail_safe and again.v_cmd_mps == pytest.approx(8.0)


def test_nonfinite_position_is_ignored_without_an_altitude_to_hold():
    conv = SetpointConverter(0.02, z_ref_m=None)
    bad = odo(8.0, 0.5)
    bad.p_ned[2] = math.nan
    sp = conv.convert(np.array([0.0, 0.0]), bad)
    assert not sp.fail_safe and math.isfinite(sp.v_cmd_mps) and sp.v_ned[2] == 0.0
