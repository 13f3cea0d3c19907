"""The live estimate from the ground to touchdown (issue 18), on simulated flights fed as a
recorded flight's session feeds them (``record_samples`` into ``LiveEstimator``)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from app.core.mission.parse import read_mission_file
from app.core.verdict import HANDOVER_S, preflight_check
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, Simulator
from app.sim.vehicle import truth_vehicle
from app.sim.wind import WindSettings
from app.vehicles.estimate import LiveEstimator
from app.vehicles.session import record_samples

VEHICLE = load_vehicle("paper-hexarotor")
QGC = Path(__file__).parents[1] / "data" / "missions" / "MAVSDK__qgroundcontrol_sample.plan"


def _fly(soc0: float, seed: int = 0):
    mission = read_mission_file(QGC)
    sim = Simulator(
        mission, vehicle=truth_vehicle(VEHICLE.name), nav=VEHICLE.navigation,
        wind=WindSettings(mean_kmh=5.0, gust_kmh=22.0, from_deg=270.0),
        rng=np.random.default_rng(seed), config=SimConfig(soc0=soc0),
    )  # fmt: skip
    res = sim.run()
    est = LiveEstimator(VEHICLE)
    est.set_mission(mission, len(mission.items))
    out = []
    for s in record_samples(res.record):
        est.feed(s)
        out.append(est.estimate())
    return mission, res, out


@pytest.fixture(scope="module")
def low():
    return _fly(0.25)


@pytest.fixture(scope="module")
def mid():
    return _fly(0.6)


def test_on_the_ground_the_verdict_is_the_preflight_check(low):
    mission, res, out = low
    ground = [m for m in out if m["phase"] == "pre-flight"]
    assert ground, "the record starts on the ground"
    rec = res.record
    pre = preflight_check(mission, VEHICLE, float(rec["voltage_v"][0]), float(rec["current_a"][0]))
    assert pre is not None and pre.verdict == "NO-GO"
    for m in ground:
        assert m["verdict"] == "NO-GO"
        assert m["flight_time_margin_s"] == pre.flight_time_margin_s
        assert m["flight_time_margin_band_s"] == list(pre.band_s)
        assert "pre-flight check" in m["reason"]


def test_a_25_percent_pack_is_never_go(low):
    _, _, out = low
    assert all(m["verdict"] != "GO" for m in out)
    assert {m["phase"] for m in out} >= {"pre-flight", "hand-over"}


def test_no_jump_at_take_off(mid):
    """The first airborne estimates are no more optimistic than the pre-flight band."""
    _, _, out = mid
    ground = [m for m in out if m["phase"] == "pre-flight"][-1]
    early = [m for m in out if m["phase"] == "hand-over"]
    assert early and early[-1]["time_s"] - early[0]["time_s"] >= HANDOVER_S - 1.0
    for m in early:
        assert m["flight_time_margin_s"] <= ground["flight_time_margin_s"]
        assert m["flight_time_margin_band_s"][0] <= ground["flight_time_margin_band_s"][0]
        assert m["flight_time_margin_band_s"][1] <= ground["flight_time_margin_band_s"][1]
    # the t_m chart's scale: no estimate of thousands of seconds from a 60 % pack
    assert max(m["flight_time_margin_s"] for m in out) < 1000.0


def test_the_central_margin_lies_inside_its_band(mid):
    _, _, out = mid
    for m in out:
        lo, hi = m["flight_time_margin_band_s"]
        assert lo <= m["flight_time_margin_s"] <= hi, m["reason"]


def test_time_ahead_shrinks_inside_an_item_and_is_zero_once_landed(mid):
    _, _, out = mid
    air = [m for m in out if m["phase"] in ("hand-over", "in flight")]
    first_item = [m for m in air if m["mission_seq"] == air[0]["mission_seq"]]
    ahead = [m["time_ahead_s"] for m in first_item]
    assert len(set(ahead)) > len(ahead) // 2, "time ahead frozen within the take-off"
    assert ahead[-1] < ahead[0]
    landed = [m for m in out if m["phase"] == "landed"]
    assert landed, "the record ends on the ground"
    assert all(m["time_ahead_s"] == 0.0 and m["verdict"] == "LANDED" for m in landed)
    assert landed[-1]["flight_ended"] and not landed[-1]["armed"]
    assert not any(m["flight_ended"] for m in out if m["phase"] != "landed")


def test_a_mission_downloaded_after_take_off_is_still_held_at_its_check():
    """A slow download (two vehicles behind one router) can end after take-off: the pack
    rested for that mission, so the hand-over cap applies; a mission replaced in flight
    has no pre-flight check (the rested pack was checked for another one)."""
    mission = read_mission_file(QGC)
    sim = Simulator(
        mission, vehicle=truth_vehicle(VEHICLE.name), nav=VEHICLE.navigation,
        wind=WindSettings(mean_kmh=5.0, gust_kmh=22.0, from_deg=270.0),
        rng=np.random.default_rng(1), config=SimConfig(soc0=0.6),
    )  # fmt: skip
    samples = list(record_samples(sim.run().record))
    late = LiveEstimator(VEHICLE)
    fed = iter(samples)
    for s in fed:
        late.feed(s)
        if s.in_air:
            break
    late.set_mission(mission, len(mission.items))
    held = []
    for s in fed:
        late.feed(s)
        m = late.estimate()
        if m["phase"] == "hand-over":
            held.append(m)
    assert held, "a late first mission still has its hand-over"
    pre = late.preflight
    assert pre is not None
    assert all(m["flight_time_margin_s"] <= pre.flight_time_margin_s for m in held)

    replaced = LiveEstimator(VEHICLE)
    replaced.set_mission(mission, len(mission.items))
    fed = iter(samples)
    for s in fed:
        replaced.feed(s)
        if s.in_air:
            break
    other = dataclasses.replace(mission, items=mission.items[:-1])  # another mission
    replaced.set_mission(other, len(other.items))
    replaced.feed(next(fed))
    assert replaced.phase == "in flight" and replaced.preflight is None
