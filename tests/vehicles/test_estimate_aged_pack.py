"""Issue 18, "a pack weaker than its profile is seen in flight": an aged pack the profile does
not know (the simulator's 85 % capacity, 1.5x resistance) flown through the live estimator as a
recorded flight's session feeds it, beside the same flight on the fresh pack."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from app.core.mission.parse import read_mission_file
from app.core.online import OnlineSettings
from app.profiles import load_vehicle
from app.sim.population import true_hover_margin
from app.sim.simulator import SimConfig, Simulator
from app.sim.vehicle import truth_vehicle
from app.sim.wind import WindSettings
from app.vehicles.estimate import LiveEstimator
from app.vehicles.session import record_samples

VEHICLE = load_vehicle("paper-hexarotor")
QGC = Path(__file__).parents[1] / "data" / "missions" / "MAVSDK__qgroundcontrol_sample.plan"
EVERY = 20  # an estimate every 2 s of the 10 Hz record


def _fly(aged: bool, soc0: float = 1.0, seed: int = 0):
    mission = read_mission_file(QGC)
    truth = truth_vehicle(VEHICLE.name)
    if aged:
        truth = dataclasses.replace(truth, battery=truth.battery.aged())
    sim = Simulator(
        mission, vehicle=truth, nav=VEHICLE.navigation,
        wind=WindSettings(mean_kmh=5.0, gust_kmh=22.0, from_deg=270.0),
        rng=np.random.default_rng(seed), config=SimConfig(soc0=soc0),
    )  # fmt: skip
    res = sim.run()
    assert res.mission_complete_time_s is not None
    m = VEHICLE.margin
    truth_s = true_hover_margin(
        sim, v_b_s_v=m.v_b_s_v, soc_s=m.soc_s, delta_t_max=m.delta_t_max
    ).margin_s
    return mission, res, float(truth_s)


def _estimates(mission, res, settings=None):
    """Every EVERY-th estimate, and the last one at or before the mission's end."""
    est = LiveEstimator(VEHICLE, settings=settings)
    est.set_mission(mission, len(mission.items))
    out, at_end = [], None
    for k, s in enumerate(record_samples(res.record)):
        est.feed(s)
        if s.time_s <= res.mission_complete_time_s:
            if k % EVERY == 0:
                out.append(est.estimate())
            at_end = k
        elif at_end is not None:
            out.append(est.estimate())
            at_end = None
    return out


@pytest.fixture(scope="module")
def aged():
    mission, res, truth_s = _fly(aged=True)
    return (
        res,
        truth_s,
        _estimates(mission, res),
        _estimates(mission, res, OnlineSettings(pack_health=False)),
    )


@pytest.fixture(scope="module")
def fresh():
    mission, res, truth_s = _fly(aged=False)
    return (
        res,
        truth_s,
        _estimates(mission, res),
        _estimates(mission, res, OnlineSettings(pack_health=False)),
    )


def test_an_aged_pack_is_seen_weaker_and_its_pessimistic_edge_stays_below_the_truth(aged):
    _res, truth_s, est, _ = aged
    # the margin the profile's pack gives at landing was optimistic by minutes (issue 18:
    # 435 s against a true 224 s)
    airborne = [e for e in est if e["phase"] == "in flight"]
    assert airborne and all(e["pack_weaker"] for e in airborne)
    assert all(e["voltage_deficit_v"] > 0.1 for e in airborne)
    assert all(e["verdict"] != "GO" for e in airborne)
    assert est[-1]["flight_time_margin_band_s"][0] <= truth_s  # at touchdown
    assert all(e["flight_time_margin_band_s"][0] <= truth_s for e in airborne[-20:])
    assert "voltage deficit" in airborne[-1]["reason"]


def test_the_deficit_brings_the_aged_margin_down_to_the_truth(aged):
    _res, truth_s, est, without = aged
    with_, base = est[-1]["flight_time_margin_s"], without[-1]["flight_time_margin_s"]
    # without the pack's deficit the central margin was far above the truth
    assert base > truth_s + 100.0
    assert abs(with_ - truth_s) < abs(base - truth_s) / 2
    # never above what the profile's pack gives, at any estimate
    for a, b in zip(est, without, strict=True):
        if a["flight_time_margin_s"] is not None and b["flight_time_margin_s"] is not None:
            assert a["flight_time_margin_s"] <= b["flight_time_margin_s"] + 1e-6
            assert a["flight_time_margin_band_s"][0] <= b["flight_time_margin_band_s"][0] + 1e-6


def test_a_fresh_pack_keeps_its_verdicts_and_figures(fresh):
    _res, truth_s, est, without = fresh
    assert not any(e.get("pack_weaker") for e in est)
    for a, b in zip(est, without, strict=True):
        assert a["verdict"] == b["verdict"]
        assert a["flight_time_margin_s"] == b["flight_time_margin_s"]
        assert a["flight_time_margin_band_s"] == b["flight_time_margin_band_s"]
    # the fresh pack sags less than the paper's circuit: a deficit below 0, not acted on
    last = [e for e in est if e["phase"] == "in flight"][-1]
    assert last["voltage_deficit_v"] < 0
    assert last["verdict"] == "GO" and 0 < last["flight_time_margin_band_s"][0] <= truth_s
