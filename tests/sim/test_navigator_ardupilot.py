"""The ArduPilot-like navigator slows at corners by the turn angle and flies whole missions."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from app.core.mission import commands as cmd
from app.core.mission.legs import plan_legs
from app.core.mission.parse import mission_from_items
from app.core.vehicle import NavigationLimits
from app.sim.navigator_ardupilot import ArduPilotNavigator, corner_speed_mps, stopping_distance_m
from app.sim.simulator import SimConfig, Simulator
from app.sim.survey import corner_mission
from app.sim.training import PAPER_SITE, _Builder
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings


def _corner(turn_deg: float, speed: float = 8.0):
    b = _Builder(PAPER_SITE)
    b.add(cmd.NAV_TAKEOFF, alt=10.0)
    b.speed(1, speed)
    b.add(cmd.NAV_WAYPOINT, 80.0, 0.0, 10.0)
    t = math.radians(turn_deg)
    b.add(cmd.NAV_WAYPOINT, 80.0 + 80.0 * math.cos(t), 80.0 * math.sin(t), 10.0)
    b.add(cmd.NAV_LAND, 80.0 + 80.0 * math.cos(t), 80.0 * math.sin(t), 0.0)
    return mission_from_items(b.items, PAPER_SITE, source=f"corner {turn_deg}")


def _min_speed_at_corner(turn_deg: float) -> tuple[float, float]:
    nav = NavigationLimits()
    mission = _corner(turn_deg)
    legs = plan_legs(mission, nav)
    nv = ArduPilotNavigator(legs, nav, 0.05)
    out = nv.run(3000)
    corner = np.array([legs[1].north_m, legs[1].east_m])
    near = np.hypot(*(out.pos_ned_m[:, :2] - corner).T) < 3.0
    speed = np.hypot(out.vel_ned_mps[:, 0], out.vel_ned_mps[:, 1])
    return float(speed[near].min()), float(speed[out.pos_ned_m[:, 0] < 70].max())


def test_corner_speed_law() -> None:
    # a R / tan(theta/2) with WPNAV_ACCEL 2.5 m/s^2 and a 2 m radius
    assert corner_speed_mps(math.radians(90), 8, 8, 2.0, 2.5) == pytest.approx(math.sqrt(5.0))
    assert corner_speed_mps(math.radians(30), 8, 8, 2.0, 2.5) == pytest.approx(
        math.sqrt(5.0 / math.tan(math.radians(15)))
    )
    assert corner_speed_mps(0.0, 8, 6, 2.0, 2.5) == 6
    assert corner_speed_mps(math.pi, 8, 8, 2.0, 2.5) < 1e-2


def test_stopping_distance_beyond_constant_deceleration() -> None:
    # An S-curve needs more room than v^2 / 2a; at infinite jerk it tends to v^2 / 2a.
    assert stopping_distance_m(8.0, 0.0, 0.0, 2.0, 1.0) > 16.0
    assert stopping_distance_m(8.0, 0.0, 0.0, 2.0, 1e6) == pytest.approx(16.0, rel=1e-3)


@pytest.mark.parametrize("turn_deg", [30.0, 60.0, 90.0])
def test_slows_at_corners_by_turn_angle(turn_deg: float) -> None:
    v_min, v_cruise = _min_speed_at_corner(turn_deg)
    assert v_cruise == pytest.approx(8.0, abs=0.15)  # the commanded speed on the straight
    want = corner_speed_mps(math.radians(turn_deg), 8.0, 8.0, 2.0, 2.5)
    assert v_min == pytest.approx(want, rel=0.15)
    assert v_min < 0.8 * v_cruise


def test_sharper_corners_are_slower_and_a_reversal_stops() -> None:
    speeds = [_min_speed_at_corner(a)[0] for a in (20.0, 45.0, 90.0, 135.0)]
    assert all(b < a for a, b in itertools.pairwise(speeds))
    assert _min_speed_at_corner(179.0)[0] < 0.3  # sqrt(5 tan(0.5 deg)) = 0.21 m/s


def test_flies_a_mission_smoothly_and_slower_than_px4() -> None:
    mission = corner_mission(np.random.default_rng(4))
    times = {}
    for kind in ("px4", "ardupilot"):
        sim = Simulator(
            mission,
            vehicle=TruthVehicle(),
            nav=NavigationLimits(),
            wind=WindSettings(mean_kmh=0.0, gust_kmh=0.0),
            rng=np.random.default_rng(0),
            config=SimConfig(compute_margin=False),
            navigator=kind,
        )
        res = sim.run()
        assert res.end_reason == "mission_complete"
        assert res.metadata["navigator"] == kind
        times[kind] = res.mission_complete_time_s
        if kind == "ardupilot":
            acc = np.linalg.norm(sim.trace()["acc_ned_mps2"], axis=1)
            # S-curves: accelerations stay near WPNAV_ACCEL; only stop snaps exceed 3 m/s^2
            assert np.mean(acc > 3.0) < 0.002
            assert np.percentile(acc, 99) < 2.7
    assert times["ardupilot"] > 1.05 * times["px4"]


def test_unknown_navigator_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown navigator"):
        Simulator(
            corner_mission(np.random.default_rng(0)),
            vehicle=TruthVehicle(),
            nav=NavigationLimits(),
            wind=WindSettings(),
            rng=np.random.default_rng(0),
            navigator="inav",
        )
