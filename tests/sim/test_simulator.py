from pathlib import Path

import numpy as np
import pytest

from app.core.mission.model import HomePosition, MissionItem
from app.core.mission.parse import mission_from_items, read_mission_file
from app.core.record import COLUMNS
from app.core.vehicle import NavigationLimits
from app.sim.battery import cell_ocv_v
from app.sim.faults import parse_fault
from app.sim.simulator import SimConfig, Simulator
from app.sim.training import (
    PATTERNS,
    training_flights,
    training_mission,
    validation_mission,
    validation_plan,
)
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindField, WindSettings

DATA = Path(__file__).resolve().parents[1] / "data" / "sim"
HOME = HomePosition(19.3262, -99.1763, 2245.0)
NAV = NavigationLimits()


def _hover_mission(alt=10.0):
    # Takeoff and a waypoint overhead; the mission ends in the air.
    items = [
        MissionItem(1, 22, 3, (0, 0, 0, 0), HOME.lat_deg, HOME.lon_deg, alt),
        MissionItem(2, 16, 3, (0, 0, 0, 0), HOME.lat_deg, HOME.lon_deg, alt),
    ]
    return mission_from_items(items, HOME, source="hover")


def _sim(mission, **kw):
    cfg = kw.pop("config", SimConfig())
    return Simulator(
        mission,
        vehicle=kw.pop("vehicle", TruthVehicle()),
        nav=NAV,
        wind=kw.pop("wind", WindSettings.calm()),
        rng=np.random.default_rng(kw.pop("seed", 0)),
        config=cfg,
        **kw,
    )


def test_battery_drains_to_cutoff_and_end_is_recorded():
    res = _sim(_hover_mission(), config=SimConfig(hover_after_mission=True)).run()
    assert res.end_reason == "voltage_cutoff"
    rec = res.record
    assert rec["true_voltage_v"][-1] <= 9.6 + 0.05
    assert 400 < res.end_time_s < 700  # 4 Ah 3S at ~260 W
    assert rec["true_soc"][-1] < 0.2
    # The flight continued past mission completion, so the margin is measured directly.
    assert res.true_margin_s == pytest.approx(res.end_time_s - res.mission_complete_time_s)
    assert res.metadata["end_reason"] == "voltage_cutoff"


def test_thrust_saturation_ends_a_heavy_flight():
    res = _sim(
        _hover_mission(),
        faults=[parse_fault("payload=1.9@20")],
        config=SimConfig(hover_after_mission=True),
    ).run()
    assert res.end_reason == "thrust_saturated"
    assert res.record["thrust"][-1] == pytest.approx(1.0)


def test_validation_mission_has_42_waypoints_and_speeds_increase():
    m = validation_mission()
    assert sum(1 for it in m.items if it.command in (16, 21, 22)) == 42
    assert (
        validation_plan()["mission"]["items"]
        == __import__("json").loads(
            __import__("importlib.resources")
            .resources.files("app.sim")
            .joinpath("missions", "validation-42wp.plan")
            .read_text()
        )["mission"]["items"]
    )
    res = _sim(m, wind=WindSettings()).run()
    rec = res.record
    assert res.end_reason == "mission_complete"
    assert 300 < res.mission_complete_time_s < 420
    t, vh = rec["time_s"], rec["v_h_mps"]
    assert vh[t < 60].max() < 2.6 and vh.max() > 7.5
    assert rec["v_v_mps"].min() < -1.0 and rec["v_v_mps"].max() > 1.0  # climbs and descents
    assert res.true_margin_s is not None and 60 < res.true_margin_s < 300
    # The margin from the charge left at completion and the hover power of this run: at
    # the power P of the in-mission hover samples the current solves P = (E - I R) I with
    # the pack OCV E(SoC); the hover lasts int Q / I dSoC down to V_b = 9.6 V. R: the ohmic
    # and the 12 s pair at steady state, the 220 s pair half charged (1 - exp(-170 / 220)),
    # all rising toward empty as the truth pack's do. Estimate 170.0 s, measured 172.45 s;
    # 5 % covers the hover power (mean 260.9 W, median 265.1 W of the samples: 1.6 %) and
    # the polarisation state (the 220 s pair at 0.4 or 0.6 of steady state: +-4 %).
    hover = (rec["in_air"] > 0) & (np.hypot(rec["v_h_mps"], rec["v_v_mps"]) < 0.2)
    assert hover.sum() >= 10
    p_hover = float(np.mean(rec["true_power_w"][hover]))
    k_end = int(np.searchsorted(t, res.mission_complete_time_s))
    b = TruthVehicle().battery
    soc = np.linspace(0.0, float(rec["true_soc"][k_end]), 20001)
    e = b.cells_series * cell_ocv_v(soc)
    r = b.cells_series * (b.r0_ohm + b.r1_ohm + 0.5 * b.r2_ohm)
    r = r * (1 + b.low_soc_rise * np.exp(-soc / b.low_soc_scale))
    disc = e**2 - 4 * r * p_hover
    current = (e - np.sqrt(np.maximum(disc, 0.0))) / (2 * r)
    alive = (disc > 0) & (e - current * r > 9.6)
    first = int(np.flatnonzero(~alive)[-1]) + 1
    expected = np.trapezoid(b.capacity_ah * 3600 / current[first:], soc[first:])
    assert expected == pytest.approx(170.0, abs=1.0)
    assert res.true_margin_s == pytest.approx(expected, rel=0.05)
    seqs = np.unique(rec["mission_seq"])
    assert seqs.min() == 0 and seqs.max() >= 40
    for c in (*COLUMNS, "true_soc", "true_ocv_v", "true_power_w"):
        assert c in rec.data


def test_recorded_power_is_close_to_truth_with_sensor_errors():
    res = _sim(read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan")).run()
    rec = res.record
    air = rec["in_air"] > 0
    rel = rec["power_w"][air] / rec["true_power_w"][air] - 1
    assert abs(np.median(rel)) < 0.03 and 0.001 < np.std(rel) < 0.05
    q = np.diff(np.unique(rec["voltage_v"]))
    assert q.min() > 0.007  # ADC quantisation


def test_faults_change_the_flight():
    m = validation_mission()
    base = _sim(m).run()
    rotor = _sim(m, faults=[parse_fault("rotor-efficiency=0.8@100")]).run()
    cell = _sim(m, faults=[parse_fault("cell-resistance=2.5@100")]).run()
    t = base.record["time_s"]
    late = t > 110
    assert rotor.record["true_power_w"][late].mean() > base.record["true_power_w"][late].mean() + 5
    assert np.allclose(rotor.record["true_power_w"][t < 99], base.record["true_power_w"][t < 99])
    n = min(len(cell.record), len(base.record))
    late_n = late[:n]
    assert (
        cell.record["true_voltage_v"][:n][late_n].mean()
        < base.record["true_voltage_v"][:n][late_n].mean() - 0.1
    )
    drop = _sim(m, faults=[parse_fault("dropout=10@50")]).run().record
    gap = (drop["time_s"] >= 50) & (drop["time_s"] < 60)
    assert not drop.valid["voltage_v"][gap].any() and drop.valid["voltage_v"][~gap].all()
    assert np.ptp(drop["alt_m"][gap]) == 0.0  # held through the gap


def test_wind_gust_statistics_and_stronger_wind_fault():
    ws = WindSettings(mean_kmh=5.0, gust_kmh=22.0, from_deg=0.0)
    w = WindField(ws, 0.05, np.random.default_rng(3)).sample(200_000)
    # From north: the air moves south (negative north component).
    assert w[:, 0].mean() == pytest.approx(-5 / 3.6, abs=0.4)
    assert np.std(w[:, 0]) == pytest.approx(17 / 3 / 3.6, rel=0.2)
    with pytest.raises(ValueError):
        parse_fault("wind=-1@3")
    with pytest.raises(ValueError, match="KIND=VALUE"):
        parse_fault("payload")


def test_training_flights_cover_speed_patterns_quickly():
    rng = np.random.default_rng(5)
    res = training_flights(4, rng, duration_s=120)
    assert [r.end_reason for r in res] == ["mission_complete"] * 4
    vh = [r.record["v_h_mps"].max() for r in res]
    vv = [r.record["v_v_mps"].min() for r in res]
    assert vh[0] > 4.0 and vh[1] < 1.0 and vv[1] < -0.5  # horizontal vs vertical pattern
    assert {m.source for m in [training_mission(rng, p, duration_s=60) for p in PATTERNS]} == {
        f"training-{p}" for p in PATTERNS
    }
    # Paper's conditions drawn per flight.
    winds = [r.metadata["wind_mean_kmh"] for r in res]
    assert all(3 <= w <= 8 for w in winds) and len(set(winds)) == 4


def test_upload_replans_in_flight():
    sim = _sim(validation_mission())
    sim.advance(600)  # 30 s
    assert sim.navigator.in_air
    sim.set_mission(_hover_mission(alt=30.0))
    sim.advance(800)
    assert sim.navigator.p[2] == pytest.approx(-30.0, abs=1.0)
