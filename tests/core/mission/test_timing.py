"""In-flight mission-time correction: a ratio shrunk toward 1, holds excluded, replay uses it."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.mission.legs import plan_legs
from app.core.mission.profile import velocity_profile
from app.core.mission.timing import (
    DEFAULT_PRIOR_SIGMA,
    LEG_NOISE_S2,
    MissionTiming,
    prior_strength_s,
)
from app.core.online import OnlineEstimator
from app.core.replay import MissionAhead, ReplaySettings, replay_flight
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, Simulator
from app.sim.survey import corner_mission
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings

# Items 1..4: 10 s moving each; item 3 also holds 5 s.
ITEMS = np.array([1, 2, 3, 3, 4])
DUR = np.array([10.0, 10.0, 10.0, 5.0, 10.0])
MOVING = np.array([True, True, True, False, True])


def _timing(tau: float = 20.0, memory: float = np.inf) -> MissionTiming:
    return MissionTiming(ITEMS, DUR, MOVING, prior_strength_s=tau, memory_s=memory)


def test_no_evidence_no_correction() -> None:
    t = _timing()
    assert t.ratio == 1.0
    t.observe(0.0, 1)
    assert t.ratio == 1.0  # nothing completed yet
    assert np.allclose(t.scale([0, -1.0], [0, 2.0], [5.0, 10.0]), [5.0, 10.0])


def test_ratio_is_the_shrunk_estimate() -> None:
    t = _timing(tau=20.0)
    t.begin(0.0, 1)
    t.observe(15.0, 2)  # item 1: 15 s flown for 10 s predicted
    assert t.ratio == pytest.approx((20 + 15) / (20 + 10))
    t.observe(30.0, 3)
    assert t.ratio == pytest.approx((20 + 30) / (20 + 20))
    # item 3 took 20 s of which its 5 s hold is as planned: 15 s moving for 10 predicted
    t.observe(50.0, 4)
    assert t.ratio == pytest.approx((20 + 45) / (20 + 30))
    st = t.state()
    assert st.flown_s == pytest.approx(45.0) and st.predicted_s == pytest.approx(30.0)
    # moving segments scale, holds (v = 0) do not
    assert np.allclose(t.scale([0.0, 0.0], [3.0, 0.0], [10.0, 5.0]), [10.0 * t.ratio, 5.0])
    assert st.ratio_std < DEFAULT_PRIOR_SIGMA


def test_more_evidence_moves_it_further() -> None:
    weak, strong = _timing(tau=10.0), _timing(tau=300.0)
    for t in (weak, strong):
        t.begin(0.0, 1)
        t.observe(13.0, 2)
        t.observe(26.0, 3)
    assert strong.ratio < weak.ratio < 1.3
    assert weak.ratio == pytest.approx((10 + 26) / (10 + 20))


def test_skipped_items_and_restarts() -> None:
    t = _timing(tau=20.0)
    t.begin(0.0, 1)
    t.observe(24.0, 3)  # items 1 and 2 together: 24 s for 20 s
    assert t.ratio == pytest.approx(44 / 40)
    t.observe(30.0, 1)  # backwards (a DO_JUMP pass): its start is unknown, no evidence
    t.observe(40.0, 2)
    assert t.ratio == pytest.approx(44 / 40)
    t.observe(50.0, 3)  # item 2 was seen from its start: 10 s for 10 s
    assert t.ratio == pytest.approx((20 + 24 + 10) / (20 + 20 + 10))


def test_the_first_item_seen_mid_flight_is_not_evidence() -> None:
    t = _timing(tau=20.0)
    t.observe(100.0, 2)  # a monitor connecting while item 2 is flown
    t.observe(101.0, 3)  # 1 s "for" 10 s would say the vehicle is ten times too fast
    assert t.ratio == 1.0
    t.observe(121.0, 4)  # item 3 from its start: 20 s flown, 5 s of it the hold
    assert t.ratio == pytest.approx((20 + 15) / (20 + 10))


def test_memory_fades_old_evidence() -> None:
    t = _timing(tau=10.0, memory=10.0)
    t.begin(0.0, 1)
    t.observe(30.0, 2)  # slow item (ratio 3) ...
    t.observe(40.0, 3)  # ... then one on plan
    keep = np.exp(-1.0)
    assert t.ratio == pytest.approx((10 + 30 * keep + 10) / (10 + 10 * keep + 10))


def test_prior_strength_from_the_prior_error() -> None:
    assert prior_strength_s(DEFAULT_PRIOR_SIGMA) == pytest.approx(LEG_NOISE_S2 / 0.15**2)
    assert prior_strength_s(0.03) == pytest.approx(LEG_NOISE_S2 / 0.03**2)
    assert prior_strength_s(0.001) == 600.0  # held in range
    with pytest.raises(ValueError, match="shape"):
        MissionTiming([1, 2], [1.0], [True], prior_strength_s=10.0)


def test_online_estimator_predicts_the_rest_at_the_pace_flown() -> None:
    vehicle = load_vehicle("paper-hexarotor")
    plain = OnlineEstimator(vehicle, sample_period_s=0.1, soc0=1.0)
    timed = OnlineEstimator(vehicle, sample_period_s=0.1, soc0=1.0, timing=_timing(tau=20.0))
    assert timed.timing is not None
    timed.timing.begin(0.0, 1)
    timed.observe_mission_item(20.0, 2)  # twice as slow as planned
    v_v, v_h, dur = [0.0, 0.0], [5.0, 0.0], [10.0, 5.0]
    a, b = plain.predict(v_v, v_h, dur), timed.predict(v_v, v_h, dur)
    p_fly = float(vehicle.power_model.power_ahead_w([0.0], [5.0], 0.0)[0])
    ratio = (20 + 20) / (20 + 10)
    assert b.energy_required_j - a.energy_required_j == pytest.approx(p_fly * 10 * (ratio - 1))


@pytest.fixture(scope="module")
def ardupilot_flight():
    vehicle = load_vehicle("paper-hexarotor")
    mission = corner_mission(np.random.default_rng(7))
    res = Simulator(
        mission, vehicle=TruthVehicle(), nav=vehicle.navigation,
        wind=WindSettings(mean_kmh=3.0, gust_kmh=8.0), rng=np.random.default_rng(1),
        config=SimConfig(compute_margin=False), navigator="ardupilot",
    ).run()  # fmt: skip
    nav = vehicle.navigation
    prof = velocity_profile(plan_legs(mission, nav), nav)
    ahead = MissionAhead(prof.v_v_mps, prof.v_h_mps, prof.duration_s, prof.item_index)
    return res.record, vehicle, ahead


def test_replay_on_another_navigator_is_corrected(ardupilot_flight) -> None:
    record, vehicle, ahead = ardupilot_flight
    before = replay_flight(
        record, vehicle, settings=ReplaySettings(correct_time=False), mission=ahead
    )
    after = replay_flight(record, vehicle, mission=ahead)
    # The PX4-like plan is short for this vehicle: the correction learns a ratio > 1 ...
    assert after.timeline.time_ratio[-1] > 1.05
    assert np.all(before.timeline.time_ratio == 1.0)
    # ... and the energy still needed is predicted better on average (the first waypoint,
    # before any item is complete, is the same).
    assert after.mean_abs_error_s < 0.9 * before.mean_abs_error_s
    assert after.timeline.error_s[0] == pytest.approx(before.timeline.error_s[0])
