"""NominalController and ActuationLimits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visafe.control import ActuationLimits, ControlError, NominalController
from visafe.types import Odometry


def odo(t: float, v: float, chi: float, p_ne=(0.0, 0.0), yaw: float | None = None) -> Odometry:
    return Odometry(
        time_s=t,
        p_ned=np.array([p_ne[0], p_ne[1], -30.0]),
        v_ned=np.array([v * math.cos(chi), v * math.sin(chi), 0.0]),
        euler_rad=np.array([0.0, -0.3, chi if yaw is None else yaw]),
        omega_body=np.zeros(3),
    )


def test_on_route_gives_zero():
    ctl = NominalController(chi_ref_rad=0.7, v_ref_mps=8.0)
    np.testing.assert_allclose(ctl.command(odo(0.0, 8.0, 0.7)), [0.0, 0.0], atol=1e-12)


def test_p_terms_signs_and_values():
    ctl = NominalController(0.0, 8.0, kp_v=0.5, kd_v=0.0, kp_chi=0.4, kd_chi=0.0)
    u = ctl.command(odo(0.0, 6.0, 0.1))
    np.testing.assert_allclose(u, [0.5 * 2.0, 0.4 * -0.1], atol=1e-12)


def test_course_error_wraps_the_short_way():
    ctl = NominalController(math.radians(179.0), 8.0, kp_chi=1.0, kd_chi=0.0)
    u = ctl.command(odo(0.0, 8.0, math.radians(-179.0)))
    assert u[1] == pytest.approx(math.radians(-2.0))


def test_d_term_uses_error_rate():
    ctl = NominalController(0.0, 8.0, kp_v=0.0, kd_v=0.5, kp_chi=0.0, kd_chi=0.2)
    assert np.all(ctl.command(odo(0.0, 8.0, 0.0)) == 0.0)
    u = ctl.command(odo(0.1, 7.9, 0.01))  # e_v rose 0.1 in 0.1 s; e_chi fell 0.01 in 0.1 s
    np.testing.assert_allclose(u, [0.5 * 1.0, 0.2 * -0.1], atol=1e-9)
    ctl.reset()
    assert np.all(ctl.command(odo(0.2, 7.9, 0.01))[0] == 0.0)


def test_output_clipped_to_box():
    lim = ActuationLimits()
    ctl = NominalController(math.pi / 2, 10.0, limits=lim, kp_chi=10.0)
    u = ctl.command(odo(0.0, 10.0, 0.0))
    lo, hi = lim.box(10.0)
    assert u[1] == pytest.approx(hi[1])
    ctl2 = NominalController(0.0, 30.0, limits=lim, kp_v=10.0)
    assert ctl2.command(odo(0.0, 10.0, 0.0))[0] == pytest.approx(hi[0])


def test_cross_track_bends_course_towards_route():
    ctl = NominalController(0.0, 10.0, p_route_ne=np.zeros(2), lookahead_m=100.0, kd_chi=0.0)
    # 100 m right (east) of a northbound route: steer 45 deg left
    assert ctl.course_reference(np.array([50.0, 100.0])) == pytest.approx(-math.pi / 4)
    assert ctl.command(odo(0.0, 10.0, 0.0, p_ne=(0.0, 100.0)))[1] < 0.0


def test_box_matches_platform():
    lim = ActuationLimits()
    lo, hi = lim.box(10.0)
    assert lo[0] == pytest.approx(-2.5)
    assert hi[0] == pytest.approx(0.15)  # 10.15 m/s top speed, 1 s horizon
    assert math.degrees(hi[1]) == pytest.approx(16.2, abs=0.05)  # SITL 20 deg/s turn fit
    assert lo[1] == -hi[1]
    assert math.degrees(lim.box(1.0)[1][1]) == pytest.approx(45.0)  # low-speed cap


@pytest.mark.parametrize("v", [0.0, 0.5, 1.0, 5.0, 10.15, 11.0, 40.0])
def test_box_never_empty_and_pulls_speed_back(v):
    lim = ActuationLimits()
    lo, hi = lim.box(v)
    assert np.all(lo <= hi)
    if v > lim.v_max_mps:
        assert hi[0] < 0.0
    if v < lim.v_min_mps:
        assert lo[0] > 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"v_dot_min_mps2": 0.5},
        {"chi_dot_max_rad_s": 0.0},
        {"v_min_mps": 11.0},
        {"tau_v_s": -1.0},
        {"a_lat_max_mps2": 0.0},
    ],
)
def test_limits_reject_bad_values(kwargs):
    with pytest.raises(ControlError, match=next(iter(kwargs))):
        ActuationLimits(**kwargs)


def test_controller_rejects_bad_values():
    with pytest.raises(ControlError, match="v_ref_mps"):
        NominalController(0.0, -1.0)
    with pytest.raises(ControlError, match="kp_chi"):
        NominalController(0.0, 1.0, kp_chi=-1.0)
