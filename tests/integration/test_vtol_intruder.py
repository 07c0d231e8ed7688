"""The VTOL quadplane intruder holds ground speed, course and altitude for 120 s.

Tolerances: ground speed 0.5 m/s, course over ground 2 deg, altitude 2 m, checked at every
physics step (120 Hz) from SETTLE_S after a trimmed start to 120 s. Speeds 18, 25, 30 m/s (the
cards' VTOL speeds), in still air and in a 5 m/s crosswind. The whole matrix runs in a few
seconds (about 300x real time), so none of it is marked slow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import aircraft
from aircraft.geodesy import Site
from aircraft.wind import CALM, Wind

NARDO = Site("Nardo Airfield", 40.583400, -79.899775, 360.0)
DT = 1.0 / 120.0
DURATION_S = 120.0
SETTLE_S = 2.0
"""Settling window after the trimmed start, s: errors are not checked before it."""
ALTITUDE_M = 60.0


def _fly(speed: float, course_deg: float, wind: Wind) -> np.ndarray:
    """Fly DURATION_S; return (n, 4) rows of time s, ground-speed error m/s, course error deg,
    altitude error m."""
    ac = aircraft.load("vtol", NARDO, wind, DT)
    chi = math.radians(course_deg)
    ac.reset(
        np.array([0.0, 0.0, -ALTITUDE_M]),
        np.array([speed * math.cos(chi), speed * math.sin(chi), 0.0]),
        chi,
    )
    res = ac.command_course(chi, speed, ALTITUDE_M)
    assert not res.clipped, res.message
    rows = []
    for _ in range(round(DURATION_S / DT)):
        ac.step()
        s = ac.state()
        e_chi = (s.course_rad - chi + math.pi) % (2 * math.pi) - math.pi
        rows.append(
            (s.time_s, s.ground_speed_mps - speed, math.degrees(e_chi), s.altitude_m - ALTITUDE_M)
        )
    return np.array(rows)


def _check(rows: np.ndarray) -> None:
    assert rows[-1, 0] == pytest.approx(DURATION_S, abs=DT)
    m = rows[:, 0] >= SETTLE_S
    gs, chi, alt = (np.abs(rows[m, i]).max() for i in (1, 2, 3))
    assert gs < 0.5, f"ground speed error {gs:.3f} m/s"
    assert chi < 2.0, f"course error {chi:.3f} deg"
    assert alt < 2.0, f"altitude error {alt:.3f} m"


CROSSWIND = Wind(from_deg=270.0, speed_mps=5.0)  # from the West, across a northbound course


@pytest.mark.parametrize("speed", [18.0, 25.0, 30.0])
@pytest.mark.parametrize("wind", [CALM, CROSSWIND], ids=["calm", "crosswind5"])
def test_holds_speed_course_altitude_120s(speed, wind):
    _check(_fly(speed, 0.0, wind))


@pytest.mark.parametrize(
    ("speed", "course_deg", "wind"),
    [
        (30.0, 90.0, Wind(from_deg=90.0, speed_mps=5.0)),  # head wind: 35 m/s airspeed
        (25.0, 225.0, Wind(from_deg=135.0, speed_mps=5.0)),  # crosswind from the left, SW course
        (18.0, 0.0, Wind(from_deg=45.0, speed_mps=5.0)),  # quartering head wind
    ],
    ids=["head30", "cross-left25", "quarter18"],
)
def test_holds_in_other_winds(speed, course_deg, wind):
    _check(_fly(speed, course_deg, wind))


def test_light_turbulence_stays_controlled():
    """Not an issue tolerance: in 1 m/s rms turbulence the loops stay stable and close."""
    wind = Wind(from_deg=270.0, speed_mps=5.0, turbulence_mps=1.0)
    ac = aircraft.load("vtol", NARDO, wind, DT, turbulence_seed=3)
    ac.reset(np.array([0.0, 0.0, -ALTITUDE_M]), np.array([25.0, 0.0, 0.0]), 0.0)
    ac.command_course(0.0, 25.0, ALTITUDE_M)
    worst = np.zeros(3)
    for k in range(round(60.0 / DT)):
        ac.step()
        if k * DT >= SETTLE_S:
            s = ac.state()
            e_chi = math.degrees((s.course_rad + math.pi) % (2 * math.pi) - math.pi)
            worst = np.maximum(
                worst, [abs(s.ground_speed_mps - 25.0), abs(e_chi), abs(s.altitude_m - ALTITUDE_M)]
            )
    assert worst[0] < 1.5 and worst[1] < 3.0 and worst[2] < 3.0, worst
    assert worst.max() > 0.0  # turbulence did act
