"""Routes read from tracks: RDP, the climb, the corners, the descent steps (synthetic flights
whose route is known exactly), and the plan read back by the project's parser."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from app.core.mission.from_track import (
    rdp,
    rdp_profile,
    route_from_track,
    route_to_qgc_plan,
)
from app.core.mission.legs import EARTH_RADIUS_M, plan_legs
from app.core.mission.parse import parse_mission_text
from app.core.vehicle import NavigationLimits

HOME = (40.0, -79.0)


def test_rdp_keeps_the_corners_of_a_noisy_square() -> None:
    rng = np.random.default_rng(1)
    corners = np.array([[0, 0], [100, 0], [100, 100], [0, 100], [0, 0]], dtype=float)
    pts = np.vstack([np.linspace(a, b, 50, endpoint=False) for a, b in itertools.pairwise(corners)])
    pts = np.vstack([pts, corners[-1]]) + rng.normal(0, 0.5, (201, 2))
    kept = rdp(pts, 5.0)
    assert len(kept) == 5  # the four corners and the end: noise of 0.5 m is not a corner
    np.testing.assert_allclose(pts[kept], corners, atol=2.5)
    assert len(rdp(pts, 0.01)) > 50  # a tolerance below the noise keeps the noise


def test_rdp_profile_measures_altitude_not_distance() -> None:
    t = np.linspace(0, 100, 1001)
    alt = np.where(t < 25, 100 - 3 * t, 25 - (t - 25) * 25 / 75)  # 3 m/s then 0.33 m/s
    kept = rdp_profile(t, alt, 1.0)
    assert len(kept) == 3 and t[kept[1]] == pytest.approx(25.0, abs=0.2)


def _flight(speed: float = 6.0, alt: float = 30.0, climb: float = 3.0, dwell_s: float = 2.0):
    """Take off, climb at ``climb``, fly a 200 m x 150 m right triangle at ``speed`` with a
    stop of ``dwell_s`` at each corner, come back, descend at 2 m/s to 10 m then 1 m/s."""
    dt = 0.1
    t_list, n_list, e_list, a_list, v_list = [], [], [], [], []
    t = 0.0

    def hold(n, e, a, secs, v=0.0):
        nonlocal t
        for _ in range(round(secs / dt)):
            t_list.append(t), n_list.append(n), e_list.append(e), a_list.append(a)
            v_list.append(v)
            t += dt

    def vertical(n, e, a0, a1, rate):
        nonlocal t
        steps = round(abs(a1 - a0) / rate / dt)
        for k in range(steps):
            t_list.append(t), n_list.append(n), e_list.append(e)
            a_list.append(a0 + (a1 - a0) * k / steps), v_list.append(0.0)
            t += dt

    def leg(p, q, a):
        nonlocal t
        dist = float(np.hypot(q[0] - p[0], q[1] - p[1]))
        steps = round(dist / speed / dt)
        for k in range(steps):
            f = k / steps
            t_list.append(t), n_list.append(p[0] + f * (q[0] - p[0]))
            e_list.append(p[1] + f * (q[1] - p[1])), a_list.append(a), v_list.append(speed)
            t += dt

    vertical(0, 0, 0, alt, climb)
    hold(0, 0, alt, 1.0)
    pts = [(0.0, 0.0), (200.0, 0.0), (200.0, 150.0), (0.0, 0.0)]
    for p, q in itertools.pairwise(pts):
        leg(p, q, alt)
        hold(q[0], q[1], alt, dwell_s)
    vertical(0, 0, alt, 10.0, 2.0)
    vertical(0, 0, 10.0, 0.0, 1.0)
    n, e = np.array(n_list), np.array(e_list)
    lat = HOME[0] + np.degrees(n / EARTH_RADIUS_M)
    lon = HOME[1] + np.degrees(e / (EARTH_RADIUS_M * np.cos(np.radians(HOME[0]))))
    # on the ground 5 s before and after, not airborne
    pad = 50
    ts = np.concatenate([np.arange(pad) * dt, pad * dt + np.array(t_list),
                         pad * dt + t + np.arange(pad) * dt])  # fmt: skip
    lat = np.concatenate([np.full(pad, lat[0]), lat, np.full(pad, lat[-1])])
    lon = np.concatenate([np.full(pad, lon[0]), lon, np.full(pad, lon[-1])])
    altitude = np.concatenate([np.zeros(pad), a_list, np.zeros(pad)])
    vh = np.concatenate([np.zeros(pad), v_list, np.zeros(pad)])
    air = np.concatenate([np.zeros(pad, bool), np.ones(len(t_list), bool), np.zeros(pad, bool)])
    return ts, lat, lon, altitude, vh, air


def test_route_of_a_known_flight() -> None:
    route = route_from_track(*_flight())
    assert route.takeoff_alt_m == pytest.approx(30.0, abs=0.5)
    assert route.climb_rate_mps == pytest.approx(3.0, rel=0.05)
    assert len(route.waypoints) == 3  # two corners and the arrival above the touchdown
    assert [w.alt_rel_m for w in route.waypoints] == pytest.approx([30.0] * 3, abs=0.1)
    assert [w.speed_mps for w in route.waypoints] == pytest.approx([6.0] * 3)
    assert [w.hold_s for w in route.waypoints[:2]] == pytest.approx([2.0, 2.0], abs=0.25)
    assert route.cruise_speed_mps == pytest.approx(6.0)
    rates = [(s.alt_rel_m, s.rate_mps) for s in route.descent]
    assert rates == [pytest.approx((10.0, 2.0), rel=0.05), pytest.approx((0.0, 1.0), abs=0.15)]


def test_the_plan_reads_back_with_the_route_s_geometry_and_speeds() -> None:
    route = route_from_track(*_flight())
    plan = route_to_qgc_plan(route)
    mission = parse_mission_text(json.dumps(plan), "route.plan")
    legs = plan_legs(mission, NavigationLimits())
    horizontal = sum(lg.horizontal_m for lg in legs)
    assert horizontal == pytest.approx(200 + 150 + 250, rel=0.03)
    takeoff = legs[0]
    assert takeoff.kind == "takeoff" and takeoff.climb_speed_mps == pytest.approx(3.0, rel=0.05)
    flying = [lg for lg in legs if lg.horizontal_m > 50]
    assert [lg.horizontal_speed_mps for lg in flying] == pytest.approx([6.0] * 3)
    # the programmed speed replaces the measured one
    fast = parse_mission_text(json.dumps(route_to_qgc_plan(route, speed_mps=9.0)), "f.plan")
    assert {lg.horizontal_speed_mps for lg in plan_legs(fast, NavigationLimits())
            if lg.horizontal_m > 50} == {9.0}  # fmt: skip


def test_a_flight_that_never_leaves_its_spot_has_no_route() -> None:
    t = np.arange(100) * 0.1
    z = np.zeros(100)
    air = np.ones(100, bool)
    with pytest.raises(ValueError, match="never went farther than 5 m"):
        route_from_track(t, z + 40, z - 79, np.linspace(0, 10, 100), z, air)
    with pytest.raises(ValueError, match="no airborne samples"):
        route_from_track(t, z + 40, z - 79, z, z, ~air)
    with pytest.raises(ValueError, match="tolerance_m must be a positive"):
        route_from_track(t, z + 40, z - 79, z, z, air, tolerance_m=0.0)
