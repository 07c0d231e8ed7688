"""Fast tests of the VTOL quadplane intruder (model loads, dimensions, clipping, short flight)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import aircraft
from aircraft.base import AircraftError, Airframe
from aircraft.geodesy import Site
from aircraft.jsbsim_base import MODELS_ROOT
from aircraft.vtol import VtolQuadplane
from aircraft.wind import CALM, Wind

NARDO = Site("Nardo Airfield", 40.583400, -79.899775, 360.0)
DT = 1.0 / 120.0
WEST_5 = Wind(from_deg=270.0, speed_mps=5.0)  # blows towards East


def _cruise(wind: Wind = CALM, v_ned: tuple[float, ...] = (30.0, 0.0, 0.0)) -> VtolQuadplane:
    ac = VtolQuadplane(NARDO, wind, DT)
    ac.reset(np.array([0.0, 0.0, -100.0]), np.array(v_ned), 0.0)
    return ac


def test_model_files_are_in_the_package():
    root = MODELS_ROOT
    assert (root / "aircraft" / "vtol_quadplane" / "vtol_quadplane.xml").is_file()
    assert (root / "systems" / "vtol_rotors.xml").is_file()
    assert (root / "systems" / "vtol_autopilot.xml").is_file()


def test_registry_loads_vtol_as_an_airframe():
    ac = aircraft.load("vtol", NARDO, CALM, DT)
    assert isinstance(ac, VtolQuadplane)
    assert isinstance(ac, Airframe)
    assert ac.name == "vtol"
    assert ac.dt_s == pytest.approx(DT)
    assert aircraft.dimensions("vtol") is VtolQuadplane.DIMENSIONS


def test_dimensions_frontal_diagonal_and_rotors():
    d = VtolQuadplane.DIMENSIONS
    assert d.frontal_diagonal_m == pytest.approx(3.22, abs=0.005)
    # the frontal silhouette is span x height
    assert math.hypot(d.span_m, d.height_m) == pytest.approx(d.frontal_diagonal_m, abs=0.001)
    assert d.reliable_detection_range_m == pytest.approx(525.5, abs=1.0)
    assert d.rotor_positions_body_m.shape == (4, 3)
    assert d.rotor_spin_dir.shape == (4,)
    assert sorted(d.rotor_spin_dir.tolist()) == [-1, -1, 1, 1]
    assert 15.0 <= d.mass_kg <= 25.0
    # rotor discs fit inside the span and do not overlap each other
    assert np.abs(d.rotor_positions_body_m[:, 1]).max() + d.rotor_radius_m < d.span_m / 2
    p = d.rotor_positions_body_m[:, :2]
    gaps = [np.linalg.norm(p[i] - p[j]) for i in range(4) for j in range(i + 1, 4)]
    assert min(gaps) > 2 * d.rotor_radius_m


def test_jsbsim_mass_matches_dimensions():
    ac = VtolQuadplane(NARDO, CALM, DT)
    mass_kg = ac._jsb.fdm["inertia/weight-lbs"] * 0.45359237
    assert mass_kg == pytest.approx(VtolQuadplane.DIMENSIONS.mass_kg, rel=1e-3)


def test_step_before_reset_raises():
    ac = VtolQuadplane(NARDO, CALM, DT)
    with pytest.raises(AircraftError, match="reset"):
        ac.step()


def test_reset_outside_cruise_and_hover_envelopes_raises():
    ac = VtolQuadplane(NARDO, CALM, DT)
    with pytest.raises(AircraftError, match="airspeed 12.00 m/s"):
        ac.reset(np.zeros(3), np.array([12.0, 0.0, 0.0]), 0.0)
    with pytest.raises(AircraftError, match="airspeed"):
        ac.reset(np.zeros(3), np.array([40.0, 0.0, 0.0]), 0.0)
    with pytest.raises(AircraftError, match="finite"):
        ac.reset(np.zeros(3), np.array([np.nan, 0.0, 0.0]), 0.0)


def test_command_inside_envelope_is_not_clipped():
    ac = _cruise()
    res = ac.command_course(0.3, 25.0, 120.0)
    assert not res.clipped
    assert res.message == ""


@pytest.mark.parametrize(("speed", "expected"), [(40.0, 30.0), (10.0, 18.0), (0.0, 18.0)])
def test_ground_speed_outside_envelope_is_clipped_and_flown_clipped(speed, expected):
    ac = _cruise(v_ned=(25.0, 0.0, 0.0))
    res = ac.command_course(0.0, speed, 100.0)
    assert res.clipped
    assert f"{speed:.1f} m/s clipped to {expected:.1f} m/s" in res.message
    for _ in range(int(25.0 / DT)):
        ac.step()
    s = ac.state()
    assert s.ground_speed_mps == pytest.approx(expected, abs=0.5)


def test_tailwind_command_clipped_at_minimum_airspeed():
    # 18 m/s over ground with a 5 m/s tailwind needs 13 m/s airspeed: below the stall margin.
    ac = _cruise(WEST_5, v_ned=(0.0, 25.0, 0.0))
    res = ac.command_course(math.pi / 2, 18.0, 100.0)
    assert res.clipped
    assert "airspeed" in res.message
    assert "21.0 m/s" in res.message  # 16 m/s airspeed + 5 m/s tailwind


def test_altitude_outside_envelope_is_clipped():
    ac = _cruise()
    res = ac.command_course(0.0, 25.0, -50.0)
    assert res.clipped
    assert "altitude -50.0 m clipped to 10.0 m" in res.message


def test_non_finite_command_raises():
    ac = _cruise()
    with pytest.raises(AircraftError, match="finite"):
        ac.command_course(float("nan"), 25.0, 100.0)


def test_reset_is_trimmed_and_crabs_into_crosswind():
    ac = _cruise(WEST_5, v_ned=(30.0, 0.0, 0.0))
    s0 = ac.state()
    # heading into the wind: air velocity (30, -5) -> psi = atan2(-5, 30)
    psi = (s0.euler_rad[2] + math.pi) % (2 * math.pi) - math.pi
    assert psi == pytest.approx(math.atan2(-5.0, 30.0), abs=1e-6)
    assert s0.ground_speed_mps == pytest.approx(30.0, abs=1e-6)
    ac.step()
    # the wind is applied (airspeed from the wind triangle) and the aircraft does not slip
    assert ac._jsb.fdm["velocities/vt-fps"] * 0.3048 == pytest.approx(math.hypot(30, 5), abs=0.05)
    assert ac._jsb.fdm["aero/beta-deg"] == pytest.approx(0.0, abs=0.1)
    for _ in range(int(1.0 / DT)):
        ac.step()
    s = ac.state()
    # trimmed: nothing moves much in the first second
    assert abs(s.ground_speed_mps - 30.0) < 0.3
    assert abs(s.altitude_m - 100.0) < 0.3
    assert abs(s.course_rad) < math.radians(0.5)
    assert np.abs(s.omega_body).max() < math.radians(3.0)


def test_state_matches_the_base_read_out():
    ac = _cruise(WEST_5)
    for _ in range(50):
        ac.step()
    mine, base = ac.state(), ac._jsb.state()
    assert mine.time_s == pytest.approx(base.time_s)
    np.testing.assert_allclose(mine.p_ned, base.p_ned, atol=1e-6)
    np.testing.assert_allclose(mine.v_ned, base.v_ned, atol=1e-9)
    np.testing.assert_allclose(mine.euler_rad, base.euler_rad, atol=1e-12)
    np.testing.assert_allclose(mine.omega_body, base.omega_body, atol=1e-12)
    assert mine.rotor_speed_rad_s.shape == (4,)
    assert mine.time_s == pytest.approx(50 * DT)


def test_short_flight_turns_onto_commanded_course():
    ac = _cruise(WEST_5, v_ned=(25.0, 0.0, 0.0))
    ac.command_course(math.radians(60.0), 25.0, 110.0)
    for _ in range(int(25.0 / DT)):
        ac.step()
    s = ac.state()
    assert math.degrees(s.course_rad) == pytest.approx(60.0, abs=1.0)
    assert s.ground_speed_mps == pytest.approx(25.0, abs=0.5)
    assert s.altitude_m == pytest.approx(110.0, abs=1.0)
    assert abs(s.euler_rad[0]) < math.radians(3.0)


def test_lift_rotor_spin_up_is_first_order():
    ac = _cruise()
    fdm = ac._jsb.fdm
    fdm["fcs/rotor1/cmd-norm"] = 0.5
    tau = 0.06
    omega_ss = 0.5 * 575.0
    for _ in range(round(tau / DT)):
        fdm.run()
    omega = fdm["fcs/rotor1/omega-rad_sec"]
    assert omega == pytest.approx(omega_ss * (1.0 - math.exp(-1.0)), rel=0.08)
    for _ in range(round(10 * tau / DT)):
        fdm.run()
    omega = fdm["fcs/rotor1/omega-rad_sec"]
    assert omega == pytest.approx(omega_ss, rel=1e-3)
    rho = fdm["fcs/vtol/rho-kg_m3"]
    thrust_n = fdm["fcs/rotor1/thrust-lbs"] / 0.2248089
    assert thrust_n == pytest.approx(rho * omega**2 * 2.4910e-4, rel=1e-6)
    # rotor 1 spins counter-clockwise seen from above: its drag torque yaws the airframe right
    assert fdm["fcs/rotor1/yaw-moment-lbsft"] > 0.0
    assert ac.state().rotor_speed_rad_s[0] == pytest.approx(omega)


def test_lift_rotors_can_hold_a_hover_at_motor_level():
    """The four lift rotors hold the 20 kg aircraft in a hover (test-side PD on the motors)."""
    ac = VtolQuadplane(NARDO, CALM, DT)
    jsb = ac._jsb
    jsb.initialise(np.array([0.0, 0.0, -50.0]), np.zeros(3), 0.0)
    fdm = jsb.fdm
    fdm["fcs/pusher/cmd-norm"] = 0.0
    rho = fdm["fcs/vtol/rho-kg_m3"]
    hover_cmd = math.sqrt(20.0 * 9.80665 / 4.0 / (rho * 2.4910e-4)) / 575.0
    assert 0.3 < hover_cmd < 0.75  # hover well inside the motors' range
    # motor mixing, ArduPilot Quad X: (roll, pitch, yaw) factors per motor 1..4
    mix = [(-1, 1, 1), (1, -1, 1), (1, 1, -1), (-1, -1, -1)]
    h0 = fdm["position/h-sl-ft"]
    for _ in range(int(10.0 / DT)):
        phi, theta = fdm["attitude/phi-rad"], fdm["attitude/theta-rad"]
        p, q = fdm["velocities/p-rad_sec"], fdm["velocities/q-rad_sec"]
        r = fdm["velocities/r-rad_sec"]
        dh = (fdm["position/h-sl-ft"] - h0) * 0.3048
        vz = -fdm["velocities/v-down-fps"] * 0.3048
        u_roll = -0.3 * phi - 0.08 * p
        u_pitch = -0.3 * theta - 0.08 * q
        u_yaw = -0.2 * r
        u_thr = hover_cmd - 0.05 * dh - 0.08 * vz
        for i, (kr, kp, ky) in enumerate(mix, start=1):
            fdm[f"fcs/rotor{i}/cmd-norm"] = u_thr + kr * u_roll + kp * u_pitch + ky * u_yaw
        fdm.run()
    assert abs((fdm["position/h-sl-ft"] - h0) * 0.3048) < 0.5
    assert math.hypot(fdm["velocities/v-north-fps"], fdm["velocities/v-east-fps"]) * 0.3048 < 0.2
    assert abs(fdm["attitude/phi-rad"]) < 0.02 and abs(fdm["attitude/theta-rad"]) < 0.02


def test_hover_start_holds_position_and_altitude():
    ac = VtolQuadplane(NARDO, CALM, DT)
    ac.reset(np.array([10.0, -5.0, -40.0]), np.zeros(3), 0.5)
    assert ac.flight_mode == "hover"
    s0 = ac.state()
    assert np.all(s0.rotor_speed_rad_s > 300.0)  # rotors already at hover speed
    for _ in range(int(5.0 / DT)):
        ac.step()
    s = ac.state()
    assert ac.flight_mode == "hover"
    assert np.linalg.norm(s.p_ned - np.array([10.0, -5.0, -40.0])) < 0.3
    assert np.linalg.norm(s.v_ned) < 0.1
    assert s.euler_rad[2] == pytest.approx(0.5, abs=0.02)


def test_hover_command_between_envelopes_is_clipped():
    ac = VtolQuadplane(NARDO, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -40.0]), np.zeros(3), 0.0)
    res = ac.command_course(0.0, 11.0, 40.0)
    assert res.clipped
    assert "clipped to 8.0 m/s (hover envelope" in res.message
    assert ac.flight_mode == "hover"
    res = ac.command_course(0.0, 16.0, 40.0)  # nearer the cruise envelope: transition
    assert res.clipped
    assert "clipped to 18.0 m/s" in res.message
    assert ac.flight_mode == "transition"


def test_transition_from_hover_to_cruise():
    ac = VtolQuadplane(NARDO, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -40.0]), np.zeros(3), 0.0)
    assert ac.flight_mode == "hover"
    res = ac.command_course(0.0, 25.0, 40.0)
    assert not res.clipped
    assert ac.flight_mode == "transition"
    h_min = h_max = 40.0
    t_cruise = None
    for k in range(int(30.0 / DT)):
        ac.step()
        s = ac.state()
        h_min, h_max = min(h_min, s.altitude_m), max(h_max, s.altitude_m)
        if t_cruise is None and ac.flight_mode == "cruise":
            t_cruise = (k + 1) * DT
    s = ac.state()
    assert t_cruise is not None and t_cruise < 12.0
    assert h_max - h_min < 3.0  # altitude held through the transition
    assert s.ground_speed_mps == pytest.approx(25.0, abs=0.5)
    assert math.degrees(s.course_rad) == pytest.approx(0.0, abs=1.0)
    assert s.altitude_m == pytest.approx(40.0, abs=1.0)
    assert np.all(s.rotor_speed_rad_s < 1.0)  # lift rotors stopped in cruise


def _flight(ac: VtolQuadplane, steps: int = 600) -> np.ndarray:
    ac.reset(np.array([0.0, 0.0, -60.0]), np.array([28.0, 3.0, 0.0]), 0.0)
    ac.command_course(0.4, 25.0, 65.0)
    for _ in range(steps):
        ac.step()
    s = ac.state()
    return np.concatenate([s.p_ned, s.v_ned, s.euler_rad, s.omega_body])


def test_reused_instance_flies_bit_for_bit_like_a_fresh_one():
    wind = Wind(from_deg=250.0, speed_mps=4.0, turbulence_mps=1.0)
    fresh = _flight(VtolQuadplane(NARDO, wind, DT, turbulence_seed=11))
    reused = VtolQuadplane(NARDO, wind, DT, turbulence_seed=11)
    reused.reset(np.array([0.0, 0.0, -40.0]), np.zeros(3), 1.0)  # some other history first
    for _ in range(300):
        reused.step()
    assert np.array_equal(_flight(reused), fresh)
    other_seed = _flight(VtolQuadplane(NARDO, wind, DT, turbulence_seed=12))
    assert not np.array_equal(other_seed, fresh)


def test_back_transition_from_cruise_to_hover():
    ac = _cruise(v_ned=(25.0, 0.0, 0.0))
    res = ac.command_hover()
    assert not res.clipped
    assert ac.flight_mode == "transition"
    h_dev = 0.0
    for _ in range(int(30.0 / DT)):
        ac.step()
        h_dev = max(h_dev, abs(ac.state().altitude_m - 100.0))
    s = ac.state()
    assert ac.flight_mode == "hover"
    assert s.ground_speed_mps < 0.3
    assert h_dev < 3.0
    assert abs(s.p_ned[1]) < 1.0  # stopped on the track it was flying
    assert np.all(s.rotor_speed_rad_s > 300.0)


def test_command_hover_before_reset_raises():
    ac = VtolQuadplane(NARDO, CALM, DT)
    with pytest.raises(AircraftError, match="reset"):
        ac.command_hover()


def test_cruise_command_during_back_transition_resumes_cruise():
    ac = _cruise(v_ned=(25.0, 0.0, 0.0))
    ac.command_hover()
    for _ in range(int(3.0 / DT)):
        ac.step()
    assert ac.flight_mode == "transition"
    assert ac.state().ground_speed_mps < 23.0  # slowing down, pusher off
    ac.command_course(0.0, 25.0, 100.0)
    assert ac.flight_mode == "cruise"
    for _ in range(int(20.0 / DT)):
        ac.step()
    assert ac.state().ground_speed_mps == pytest.approx(25.0, abs=0.5)
