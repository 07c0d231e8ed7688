"""Unit tests of the JSBSim hexarotors, their rotors, mixer and command clipping."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from aircraft import registry
from aircraft.base import AircraftError, Airframe, VelocityControlled
from aircraft.geodesy import Site
from aircraft.multirotor import AIRFRAME_INERTIA_KGM2, M600Intruder, X6Ownship, systems_files
from aircraft.multirotor_control import (
    command_for_thrust,
    limit_accel_corner_xy,
    limit_accel_xy,
    mixer_matrix,
    sqrt_controller,
    thrust_fraction,
)
from aircraft.wind import CALM, Wind

SITE = Site("test", 40.583401, -79.899775, 300.0)
DT = 1.0 / 120.0


@pytest.fixture(params=[M600Intruder, X6Ownship], ids=["m600", "x6"])
def hexa(request: pytest.FixtureRequest) -> M600Intruder | X6Ownship:
    ac = request.param(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -50.0]), np.zeros(3), 0.0)
    return ac


def test_protocols_and_registry() -> None:
    for platform, cls in (("multirotor", M600Intruder), ("x6", X6Ownship)):
        ac = registry.load(platform, SITE)
        assert isinstance(ac, cls)
        assert isinstance(ac, Airframe) and isinstance(ac, VelocityControlled)
        dims = registry.dimensions(platform)
        assert dims.rotor_positions_body_m.shape == (6, 3)
        assert dims.rotor_spin_dir.shape == (6,)
        assert set(dims.rotor_spin_dir) == {1.0, -1.0}
    assert registry.dimensions("multirotor").frontal_diagonal_m == pytest.approx(1.76)
    assert registry.dimensions("multirotor").reliable_detection_range_m == pytest.approx(
        287.2, 0.01
    )


def test_hover_holds_and_reports_rotor_speeds(hexa: M600Intruder | X6Ownship) -> None:
    for _ in range(240):
        hexa.step()
    s = hexa.state()
    assert abs(s.altitude_m - 50.0) < 0.05
    assert np.linalg.norm(s.v_ned) < 0.05
    assert s.rotor_speed_rad_s.shape == (6,)
    assert np.all(s.rotor_speed_rad_s > 100.0)
    assert np.ptp(s.rotor_speed_rad_s) < 5.0
    assert s.time_s == pytest.approx(2.0, abs=1e-6)
    gyro, accel = hexa.imu()
    assert np.allclose(gyro, s.omega_body)
    assert accel == pytest.approx([0.0, 0.0, -9.80], abs=0.05)


def test_trimmed_reset_at_speed_holds_velocity() -> None:
    ac = X6Ownship(SITE, Wind(from_deg=90.0, speed_mps=4.0), DT)
    ac.reset(np.array([0.0, 0.0, -30.0]), np.array([8.0, 0.0, 0.0]), 0.0)
    s0 = ac.state()
    assert s0.euler_rad[1] < -0.2, "trimmed pitch should lean into the drag"
    for _ in range(240):
        ac.step()
    s = ac.state()
    assert abs(s.v_ned[0] - 8.0) < 0.1 and abs(s.v_ned[1]) < 0.1
    assert abs(s.altitude_m - 30.0) < 0.1


_NUMBER = re.compile(r"[-+]?\d+\.\d+(?:e[-+]\d+)?")


def _split_numbers(text: str) -> tuple[list[str], list[float]]:
    return _NUMBER.split(text), [float(v) for v in _NUMBER.findall(text)]


def test_generated_systems_files_are_current() -> None:
    # The words must match exactly and the printed numbers to their printing precision (10
    # significant digits): a stale file fails, a last-digit flip of a generator's rounding does not.
    for path, text in systems_files().items():
        hint = f"{path} is stale: python3 -m aircraft.multirotor write-systems"
        words_file, numbers_file = _split_numbers(path.read_text())
        words_gen, numbers_gen = _split_numbers(text)
        assert words_file == words_gen, hint
        assert len(numbers_file) == len(numbers_gen), hint
        for got, want in zip(numbers_file, numbers_gen, strict=True):
            assert got == pytest.approx(want, rel=2e-9, abs=0.0), hint
            assert (got == 0.0) == (want == 0.0), hint  # exact zeros stay exact


def test_mixer_is_exact_and_matches_the_pseudo_inverse() -> None:
    for cls in (M600Intruder, X6Ownship):
        mix = mixer_matrix(cls.ROTORS)
        rows = np.array([
            [1.0] * 6,
            [-p[1] for p in cls.ROTORS.positions_body_m],
            [p[0] for p in cls.ROTORS.positions_body_m],
            [-s * cls.ROTORS.torque_per_thrust_m for s in cls.ROTORS.spin_dir],
        ])
        np.testing.assert_allclose(mix, np.linalg.pinv(rows), rtol=1e-12, atol=1e-14)
        # rotors 1 and 2 sit on the pitch axis (90 and -90 deg): no pitch share, exactly
        assert mix[0, 2] == 0.0 and mix[1, 2] == 0.0
        assert not np.signbit(mix[mix == 0.0]).any()
        assert cls.ROTORS.positions_body_m[0][0] == 0.0


def test_generated_systems_text_has_no_rounding_noise() -> None:
    for path, text in systems_files().items():
        _, numbers = _split_numbers(text)
        tiny = [v for v in numbers if v != 0.0 and abs(v) < 1e-9]
        assert not tiny, f"{path.name}: coefficients that are rounding noise of a zero: {tiny[:4]}"


def test_design_inertia_matches_model(hexa: M600Intruder | X6Ownship) -> None:
    assert hexa.inertia_kgm2 == pytest.approx(AIRFRAME_INERTIA_KGM2[hexa.MODEL], rel=1e-4)
    assert hexa.mass_kg == pytest.approx(hexa.DIMENSIONS.mass_kg, rel=1e-4)


def test_rotor_spin_up_is_first_order() -> None:
    ac = X6Ownship(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0)
    rp = X6Ownship.ROTORS
    w0 = ac.rotor_speeds_rad_s()[0]
    u_hi = command_for_thrust(25.0, rp)
    w_ss = rp.omega_max_rad_s * math.sqrt(thrust_fraction(u_hi, rp.thrust_expo))
    steps = int(round(rp.tau_s / DT))
    for _ in range(steps):
        ac.step_motors([u_hi] * 6)
    frac = (ac.rotor_speeds_rad_s()[0] - w0) / (w_ss - w0)
    # JSBSim lag_filter (Tustin): the first-order response within a half-step delay
    assert frac == pytest.approx(1.0 - math.exp(-steps * DT / rp.tau_s), abs=0.05)
    assert ac.motor_commands() == pytest.approx([u_hi] * 6)
    for _ in range(60):
        ac.step_motors([u_hi] * 6)
    w = ac.rotor_speeds_rad_s()
    assert w == pytest.approx([w_ss] * 6, rel=1e-3)
    k_t = rp.thrust_max_n / rp.omega_max_rad_s**2
    assert 6 * k_t * w[0] ** 2 == pytest.approx(150.0, rel=2e-3)
    assert ac.state().v_ned[2] < -0.5, "150 N on 10 kg climbs"


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rate_loops_mixer_signs(axis: int) -> None:
    ac = X6Ownship(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0)
    rates = [0.0, 0.0, 0.0]
    rates[axis] = 0.3
    hover = ac.mass_kg * 9.80665
    for _ in range(30 if axis < 2 else 90):  # yaw rate loop is slow (fitted to ArduCopter)
        ac._command_fcs(hover, *rates)
        ac.run()
    omega = ac.state().omega_body
    assert omega[axis] == pytest.approx(0.3, abs=0.06)
    if axis == 2:
        w = np.array(ac.rotor_speeds_rad_s())
        spin = X6Ownship.DIMENSIONS.rotor_spin_dir
        assert w[spin < 0].mean() > w[spin > 0].mean() + 1.0, (
            "CCW rotors must speed up to yaw right"
        )


def test_yaw_rate_acts_about_body_z() -> None:
    ac = X6Ownship(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0)
    ac.command_velocity(np.zeros(3), math.radians(30.0))
    for _ in range(360):
        ac.step()
    s = ac.state()
    assert math.degrees(s.omega_body[2]) == pytest.approx(30.0, abs=1.0)


def test_clipping_is_reported() -> None:
    ac = X6Ownship(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0)
    res = ac.command_velocity(np.array([20.0, 0.0, -5.0]), math.radians(300.0))
    assert res.clipped
    assert "horizontal speed 20.00 m/s clipped to 15.00" in res.message
    assert "vertical speed" in res.message and "yaw rate" in res.message
    assert ac.controller.cmd_vn == pytest.approx(15.0)
    assert ac.controller.cmd_yaw_rate == pytest.approx(X6Ownship.GUIDED.max_yaw_rate_rad_s)
    ok = ac.command_velocity(np.array([5.0, 0.0, 0.0]), 0.1)
    assert not ok.clipped and ok.message == ""
    m6 = M600Intruder(SITE, CALM, DT)
    m6.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0)
    res = m6.command_course(0.0, 25.0, 30.0)
    assert res.clipped and "18.00" in res.message


def test_bad_input_raises() -> None:
    with pytest.raises(AircraftError, match="dt_s"):
        X6Ownship(SITE, CALM, 1.0 / 30.0)
    ac = X6Ownship(SITE, CALM, DT)
    with pytest.raises(AircraftError, match="reset"):
        ac.step()
    ac.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0)
    with pytest.raises(AircraftError, match="v_ned"):
        ac.command_velocity(np.array([math.nan, 0.0, 0.0]), 0.0)
    with pytest.raises(AircraftError, match="6 motor commands"):
        ac.step_motors([0.5] * 4)


def test_step_motors_direct() -> None:
    ac = X6Ownship(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -30.0]), np.zeros(3), 0.0)
    u = ac.motor_command_for_thrust(ac.mass_kg * 9.80665 / 6.0)
    for _ in range(60):
        ac.step_motors([u] * 6)
    s = ac.state()
    assert abs(s.v_ned[2]) < 0.05 and abs(s.altitude_m - 30.0) < 0.05
    for _ in range(60):
        ac.step_motors([u + 0.05] * 6)
    assert ac.state().v_ned[2] < -0.3, "more thrust must climb"


def test_shaping_helpers() -> None:
    assert sqrt_controller(0.1, 2.0, 5.0, 0.01) == pytest.approx(0.2)
    assert sqrt_controller(10.0, 2.0, 5.0, 0.01) == pytest.approx(math.sqrt(2 * 5 * (10 - 0.625)))
    an, ae, lim = limit_accel_xy(10.0, 0.0, 3.0, 4.0, 2.5)
    assert lim and an == 0.0 and ae == pytest.approx(2.5)
    an, ae, lim = limit_accel_xy(10.0, 0.0, 1.0, 1.0, 2.5)
    assert not lim and (an, ae) == (1.0, 1.0)
    # corner limit: cross-track dominant -> plain length limit
    an, ae = limit_accel_corner_xy(10.0, 0.0, 3.0, 4.0, 2.5)
    assert (an, ae) == pytest.approx((1.5, 2.0))
    # along-track dominant -> cross-track capped at accel_max / sqrt(2), along gets the rest
    an, ae = limit_accel_corner_xy(10.0, 0.0, 8.0, 4.0, 2.5)
    assert ae == pytest.approx(2.5 / math.sqrt(2.0)) and math.hypot(an, ae) == pytest.approx(2.5)


def test_deterministic_fresh_and_reused() -> None:
    wind = Wind(from_deg=200.0, speed_mps=6.0, turbulence_mps=1.5)

    def fly(ac: X6Ownship) -> np.ndarray:
        ac.reset(np.array([0.0, 0.0, -60.0]), np.array([10.0, 0.0, 0.0]), 0.0)
        ac.command_velocity(np.array([8.0, 4.0, 0.0]), 0.2)
        for _ in range(240):
            ac.step()
        return np.concatenate([ac.state().p_ned, ac.state().rotor_speed_rad_s])

    fresh = fly(X6Ownship(SITE, wind, DT, turbulence_seed=7))
    assert np.array_equal(fly(X6Ownship(SITE, wind, DT, turbulence_seed=7)), fresh)
    reused = X6Ownship(SITE, wind, DT, turbulence_seed=7)
    fly(reused)
    # a re-used instance (reset after a flight) repeats it bit for bit
    assert np.array_equal(fly(reused), fresh)
    other = fly(X6Ownship(SITE, wind, DT, turbulence_seed=8))
    assert not np.array_equal(other, fresh), "the turbulence seed must matter"


def test_vertical_velocity_and_altitude_change() -> None:
    ac = X6Ownship(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -30.0]), np.array([5.0, 0.0, 0.0]), 0.0)
    ac.command_velocity(np.array([5.0, 0.0, -2.0]), 0.0)
    for _ in range(600):
        ac.step()
    assert ac.state().v_ned[2] == pytest.approx(-2.0, abs=0.1)
    ac.command_velocity(np.array([5.0, 0.0, 0.0]), 0.0)
    alts = []
    for _ in range(600):
        ac.step()
        alts.append(ac.state().altitude_m)
    assert max(alts) - alts[-1] < 0.5, "climb stop overshoots"
    m6 = M600Intruder(SITE, CALM, DT)
    m6.reset(np.array([0.0, 0.0, -30.0]), np.array([5.0, 0.0, 0.0]), 0.0)
    m6.command_course(0.0, 5.0, 50.0)
    alts = []
    for _ in range(1800):
        m6.step()
        alts.append(m6.state().altitude_m)
    assert max(alts) < 50.5 and abs(alts[-1] - 50.0) < 0.1


def test_wind_reaches_jsbsim_and_ground_is_at_site_altitude() -> None:
    wind = Wind(from_deg=0.0, speed_mps=8.0)  # blows towards the south
    ac = M600Intruder(SITE, wind, DT)
    ac.reset(np.array([0.0, 0.0, -60.0]), np.array([5.0, 0.0, 0.0]), 0.0)
    ac.step()
    assert ac._get("velocities/vt-fps") * 0.3048 == pytest.approx(13.0, abs=0.05)
    assert ac._get("position/h-agl-ft") * 0.3048 == pytest.approx(60.0, abs=0.05)
    # trimmed into the 13 m/s air velocity: it holds the ground speed from the first step
    for _ in range(240):
        ac.step()
    assert ac.state().ground_speed_mps == pytest.approx(5.0, abs=0.05)
