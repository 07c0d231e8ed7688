"""The M600-class intruder holds course, ground speed and altitude.

Ground speed within 0.5 m/s, course within 2 deg, altitude within 2 m for 120 s at the cards'
speeds (5, 10, 18 m/s), in still air and in a 5 m/s crosswind (ground track held).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from aircraft.geodesy import Site
from aircraft.multirotor import M600Intruder
from aircraft.wind import CALM, Wind

SITE = Site("Nardo Airfield", 40.583401, -79.899775, 300.0)
DT = 1.0 / 120.0


def fly_course(
    speed: float, course_deg: float, wind: Wind, duration_s: float = 120.0
) -> tuple[float, float, float]:
    """Max |ground speed error| m/s, |course error| deg, |altitude error| m after a 2 s settle."""
    ac = M600Intruder(SITE, wind, DT)
    chi = math.radians(course_deg)
    v0 = np.array([speed * math.cos(chi), speed * math.sin(chi), 0.0])
    ac.reset(np.array([0.0, 0.0, -60.0]), v0, chi)
    res = ac.command_course(chi, speed, 60.0)
    assert not res.clipped, res.message
    e_v = e_c = e_h = 0.0
    n = int(round(duration_s / DT))
    for i in range(n):
        ac.step()
        if i % 12 == 0 and i * DT >= 2.0:
            s = ac.state()
            e_v = max(e_v, abs(s.ground_speed_mps - speed))
            dc = (s.course_rad - chi + math.pi) % (2 * math.pi) - math.pi
            e_c = max(e_c, abs(math.degrees(dc)))
            e_h = max(e_h, abs(s.altitude_m - 60.0))
    return e_v, e_c, e_h


def crosswind(course_deg: float) -> Wind:
    """5 m/s wind blowing from the left of the course (perpendicular)."""
    return Wind(from_deg=course_deg - 90.0, speed_mps=5.0)


def test_holds_10mps_in_crosswind_short() -> None:
    e_v, e_c, e_h = fly_course(10.0, 30.0, crosswind(30.0), duration_s=30.0)
    assert e_v < 0.5 and e_c < 2.0 and e_h < 2.0, (e_v, e_c, e_h)


@pytest.mark.parametrize("speed", [5.0, 10.0, 18.0])
@pytest.mark.parametrize("windy", [False, True], ids=["calm", "crosswind5"])
def test_holds_course_speed_altitude_120s(speed: float, windy: bool) -> None:
    course = 75.0
    e_v, e_c, e_h = fly_course(speed, course, crosswind(course) if windy else CALM)
    assert e_v < 0.5, f"ground speed error {e_v:.2f} m/s"
    assert e_c < 2.0, f"course error {e_c:.2f} deg"
    assert e_h < 2.0, f"altitude error {e_h:.2f} m"


def test_course_change_and_speed_change() -> None:
    """From 5 m/s north to 18 m/s east: settles onto the new course and speed."""
    ac = M600Intruder(SITE, CALM, DT)
    ac.reset(np.array([0.0, 0.0, -60.0]), np.array([5.0, 0.0, 0.0]), 0.0)
    ac.command_course(math.pi / 2, 18.0, 70.0)
    for _ in range(int(30 / DT)):
        ac.step()
    s = ac.state()
    assert abs(s.ground_speed_mps - 18.0) < 0.5
    assert abs(math.degrees(s.course_rad) - 90.0) < 2.0
    assert abs(s.altitude_m - 70.0) < 1.0
    assert abs(math.degrees(s.euler_rad[2]) - 90.0) < 5.0, "nose not turned onto the course"


def test_headwind_beyond_airspeed_is_clipped() -> None:
    ac = M600Intruder(SITE, Wind(from_deg=0.0, speed_mps=8.0), DT)
    ac.reset(np.array([0.0, 0.0, -60.0]), np.zeros(3), 0.0)
    res = ac.command_course(0.0, 18.0, 60.0)
    assert res.clipped and "airspeed" in res.message
