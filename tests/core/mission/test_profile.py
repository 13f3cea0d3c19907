"""Legs and velocity profile against hand-computed kinematics."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from app.core.mission.legs import plan_legs
from app.core.mission.model import Mission
from app.core.mission.parse import parse_mission_text
from app.core.mission.profile import velocity_profile
from app.core.vehicle import NavigationLimits
from tests.core.mission.helpers import offset, wpl

NAV = NavigationLimits()  # takeoff 1.5, climb 3, descent 1.5, land 0.7, a_h 3, a_up 4, a_down 3


def _mission(rows: Sequence[Sequence[float]]) -> Mission:
    return parse_mission_text(wpl(rows), "hand.waypoints")


def test_vertical_takeoff_then_straight_leg_by_hand() -> None:
    lat, lon = offset(100.0, 0.0)
    m = _mission([(22, 3, 0, 0, 0, 0, 0, 0, 10), (16, 3, 0, 0, 0, 0, lat, lon, 10)])
    legs = plan_legs(m, NAV)
    assert [lg.kind for lg in legs] == ["takeoff", "waypoint"]
    assert legs[0].down_m == -10.0 and legs[0].climb_speed_mps == NAV.takeoff_speed_mps
    assert legs[1].north_m == pytest.approx(100.0, abs=1e-3)
    assert legs[1].east_m == pytest.approx(0.0, abs=1e-3)
    p = velocity_profile(legs, NAV)
    # takeoff: accel 1.5/4 s over 1.5^2/8 m, cruise (10 - 2*0.28125)/1.5 s, decel
    t_a = 1.5 / 4
    np.testing.assert_allclose(p.duration_s[:3], [t_a, (10 - 2 * 1.5**2 / 8) / 1.5, t_a], rtol=1e-9)
    np.testing.assert_allclose(p.v_v_mps[:3], [-0.75, -1.5, -0.75])
    np.testing.assert_allclose(p.v_h_mps[:3], 0.0)
    # 100 m at 5 m/s with 3 m/s^2: 5/3 s accelerating over 25/6 m, each end
    t_h = 5 / 3
    np.testing.assert_allclose(p.duration_s[3:], [t_h, (100 - 2 * 25 / 6) / 5, t_h], rtol=1e-6)
    np.testing.assert_allclose(p.v_h_mps[3:], [2.5, 5.0, 2.5], rtol=1e-9)
    assert list(p.phase) == ["accel", "cruise", "decel"] * 2
    assert p.distance_m.sum() == pytest.approx(110.0, rel=1e-6)
    assert list(p.item_index) == [1, 1, 1, 2, 2, 2]


def test_climbing_leg_components_arrive_together_within_limits() -> None:
    lat, lon = offset(0.0, 40.0)
    m = _mission([(22, 3, 0, 0, 0, 0, 0, 0, 10), (16, 3, 0, 0, 0, 0, lat, lon, 40)])
    p = velocity_profile(plan_legs(m, NAV), NAV)
    cruise = (p.leg_index == 1) & (p.phase == "cruise")
    # H = 40, V = -30: path 50 m; v = min(5/0.8, 3/0.6) = 5 m/s -> 4 m/s horizontal, 3 m/s up
    assert p.v_h_mps[cruise][0] == pytest.approx(4.0, rel=1e-6)
    assert p.v_v_mps[cruise][0] == pytest.approx(-3.0, rel=1e-6)
    leg1 = p.leg_index == 1
    assert np.sum(p.v_h_mps[leg1] * p.duration_s[leg1]) == pytest.approx(40.0, rel=1e-6)
    assert np.sum(p.v_v_mps[leg1] * p.duration_s[leg1]) == pytest.approx(-30.0, rel=1e-6)
    # path acceleration min(3/0.8, 4/0.6) = 3.75: 5/3.75 s of accel
    accel = leg1 & (p.phase == "accel")
    assert p.duration_s[accel][0] == pytest.approx(5 / 3.75, rel=1e-6)
    assert np.all(np.abs(p.v_v_mps) <= NAV.climb_speed_mps + 1e-9)


def test_short_leg_is_a_triangle() -> None:
    lat, lon = offset(4.0, 0.0)
    m = _mission([(22, 3, 0, 0, 0, 0, 0, 0, 10), (16, 3, 0, 0, 0, 0, lat, lon, 10)])
    p = velocity_profile(plan_legs(m, NAV), NAV)
    leg = p.leg_index == 1
    v_peak = math.sqrt(3.0 * 4.0)  # a L with zero entry and exit speed
    assert list(p.phase[leg]) == ["accel", "decel"]
    np.testing.assert_allclose(p.duration_s[leg], [v_peak / 3, v_peak / 3], rtol=1e-6)
    np.testing.assert_allclose(p.v_h_mps[leg], [v_peak / 2, v_peak / 2], rtol=1e-6)


def test_straight_line_flows_and_corner_stops() -> None:
    a, b, c = offset(100, 0), offset(200, 0), offset(200, 100)
    m = _mission(
        [(22, 3, 0, 0, 0, 0, 0, 0, 10)] + [(16, 3, 0, 0, 0, 0, *pt, 10) for pt in (a, b, c)]
    )
    p = velocity_profile(plan_legs(m, NAV), NAV)
    # leg 1 -> 2 is straight: no decel at a, no accel after it; corner at b: full stop
    assert list(p.phase[p.leg_index == 1]) == ["accel", "cruise"]
    assert list(p.phase[p.leg_index == 2]) == ["cruise", "decel"]
    assert p.duration_s[p.leg_index == 2][0] == pytest.approx((100 - 25 / 6) / 5, rel=1e-4)
    assert list(p.phase[p.leg_index == 3]) == ["accel", "cruise", "decel"]


def test_hold_speed_change_loiter_delay_and_rtl() -> None:
    a, b = offset(100, 0), offset(300, 0)
    m = _mission(
        [
            (22, 3, 0, 0, 0, 0, 0, 0, 20),
            (16, 3, 7, 0, 0, 0, *a, 20),  # hold 7 s
            (178, 2, 1, 8, -1, 0, 0, 0, 0),  # 8 m/s ground speed
            (19, 3, 12, 0, 0, 0, *b, 20),  # loiter 12 s
            (93, 3, 4, -1, -1, -1, 0, 0, 0),  # delay 4 s
            (20, 3, 0, 0, 0, 0, 0, 0, 0),
        ]
    )
    legs = plan_legs(m, NAV)
    assert [lg.kind for lg in legs] == [
        "takeoff",
        "waypoint",
        "loiter",
        "hold",
        "rtl-return",
        "rtl-return",
        "land",
        "land",
    ]
    assert [lg.hold_s for lg in legs[:4]] == [0.0, 7.0, 12.0, 4.0]
    assert legs[1].horizontal_speed_mps == 5.0 and legs[2].horizontal_speed_mps == 8.0
    # RTL: climb 20 -> 60 m, fly 300 m home at the vehicle cruise speed, land 60 -> 5 -> 0 m
    assert legs[4].vertical_m == pytest.approx(-40.0) and legs[4].horizontal_m == pytest.approx(0.0)
    assert legs[5].horizontal_m == pytest.approx(300.0, rel=1e-6)
    assert legs[5].horizontal_speed_mps == NAV.cruise_speed_mps
    assert legs[6].down_m == -5.0 and legs[7].down_m == 0.0
    assert legs[7].descent_speed_mps == NAV.land_speed_mps
    p = velocity_profile(legs, NAV)
    holds = p.phase == "hold"
    np.testing.assert_allclose(p.duration_s[holds], [7.0, 12.0, 4.0])
    assert np.all(p.v_h_mps[holds] == 0) and np.all(p.v_v_mps[holds] == 0)
    cruise2 = (p.leg_index == 2) & (p.phase == "cruise")
    assert p.v_h_mps[cruise2][0] == pytest.approx(8.0)
    # last leg: 5 m at 0.7 m/s with 3 m/s^2
    last = p.leg_index == 7
    t_a = 0.7 / 3
    np.testing.assert_allclose(p.duration_s[last], [t_a, (5 - 0.7**2 / 3) / 0.7, t_a], rtol=1e-9)
    assert p.v_v_mps[last][1] == pytest.approx(0.7)


def test_implicit_takeoff_and_do_jump_legs() -> None:
    a, b = offset(50, 0), offset(50, 50)
    m = _mission(
        [
            (16, 3, 0, 0, 0, 0, *a, 30),
            (16, 3, 0, 0, 0, 0, *b, 30),
            (177, 3, 1, 2, 0, 0, 0, 0, 0),
            (21, 3, 0, 0, 0, 0, 0, 0, 0),
        ]
    )
    legs = plan_legs(m, NAV)
    assert (
        legs[0].kind == "takeoff" and legs[0].down_m == -30.0
    )  # climbs to the first waypoint's altitude
    assert [lg.item_index for lg in legs if lg.kind == "waypoint"] == [1, 2, 1, 2, 1, 2]
    assert m.jumps_unrolled == 2


def _fly_jerk_schedule(v_peak: float, a_max: float, jerk: float, cruise_s: float) -> tuple:
    """Rest to ``v_peak``, cruise, rest again, flown by integrating the jerk phase by phase.

    An independent check of the S-curve formulas: the textbook schedule (jerk +J, 0, -J
    to reach the peak, the mirror image to stop; the constant-acceleration part only when
    ``a_max`` is reached), integrated with fine steps. Returns (time s, distance m).
    """
    if v_peak >= a_max**2 / jerk:
        t_j, t_a = a_max / jerk, (v_peak - a_max**2 / jerk) / a_max
    else:
        t_j, t_a = math.sqrt(v_peak / jerk), 0.0
    phases = [(jerk, t_j), (0.0, t_a), (-jerk, t_j), (0.0, cruise_s),
              (-jerk, t_j), (0.0, t_a), (jerk, t_j)]  # fmt: skip
    x = v = a = t = 0.0
    dt = 1e-4
    for j, duration in phases:
        n = round(duration / dt)
        for _ in range(n):
            a_next = a + j * dt
            v_next = v + (a + a_next) / 2 * dt
            x += (v + v_next) / 2 * dt
            a, v, t = a_next, v_next, t + dt
    return t, x


@pytest.mark.parametrize(("length_m", "v_max"), [(30.0, 10.0), (30.0, 4.0), (120.0, 8.0)])
def test_jerk_limited_leg_time_against_integration(length_m: float, v_max: float) -> None:
    from app.core.mission.profile import trapezoid

    a_max, jerk = 2.5, 1.0  # ArduCopter's WPNAV_ACCEL and WPNAV_JERK
    z = np.zeros(1)
    v_p, t, ln = trapezoid(np.array([length_m]), np.array([v_max]), np.array([a_max]), z, z, jerk)
    assert float(ln.sum()) == pytest.approx(length_m, rel=1e-9)
    assert v_p[0] <= v_max + 1e-9
    # the S-curve with this peak and cruise, integrated: the same time and the leg's length
    t_int, x_int = _fly_jerk_schedule(float(v_p[0]), a_max, jerk, float(t[0, 1]))
    assert t_int == pytest.approx(float(t.sum()), abs=1e-3)
    assert x_int == pytest.approx(length_m, rel=1e-3)
    # longer than the constant-acceleration trapezoid, which it tends to for a large jerk
    _, t0, _ = trapezoid(np.array([length_m]), np.array([v_max]), np.array([a_max]), z, z)
    _, t_big, _ = trapezoid(np.array([length_m]), np.array([v_max]), np.array([a_max]), z, z, 1e4)
    assert float(t.sum()) > float(t0.sum()) + 0.5
    assert float(t_big.sum()) == pytest.approx(float(t0.sum()), rel=1e-3)
