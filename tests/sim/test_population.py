"""The vehicle population (app/sim/population.py) and the population bench's bookkeeping."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from app.core.mission.legs import plan_legs
from app.sim.population import (
    MAX_HOVER_DUTY_AT_CUTOFF,
    PopulationRanges,
    airborne_energy_j,
    draw_population,
    draw_vehicle,
    make_simulator,
    plausibility,
    random_waypoint_mission,
    true_hover_margin,
)
from app.sim.vehicle import TruthBatteryParams, TruthVehicle

ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location(
        "bench_population", ROOT / "bench" / "bench_population.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_population"] = module
    spec.loader.exec_module(module)
    return module


def test_draws_are_reproducible_and_differ_between_seeds() -> None:
    a = draw_population(5, np.random.default_rng(11))
    b = draw_population(5, np.random.default_rng(11))
    c = draw_population(5, np.random.default_rng(12))
    assert [v.summary() for v in a] == [v.summary() for v in b]
    assert [v.summary() for v in a] != [v.summary() for v in c]
    assert len({v.truth.mass_kg for v in a}) == 5
    # Navigators are flown in turn, and do not change the rest of the draw.
    two = draw_population(4, np.random.default_rng(11), PopulationRanges(navigators=("x", "y")))
    assert [v.navigator for v in two] == ["x", "y", "x", "y"]
    assert [v.truth for v in two] == [v.truth for v in a[:4]]


def test_draws_stay_inside_the_ranges_and_are_plausible() -> None:
    r = PopulationRanges()
    pop = draw_population(40, np.random.default_rng(3), r)
    for v in pop:
        t, b, nav = v.truth, v.truth.battery, v.nav
        assert b.cells_series in (3, 4)
        cap_lo = r.capacity_ah[0] * (r.aged_capacity_fraction[0] if v.aged else 1.0)
        assert cap_lo <= b.capacity_ah <= r.capacity_ah[1]
        assert r.payload_kg[0] <= v.payload_kg <= r.payload_kg[1]
        assert t.mass_kg > v.payload_kg + r.airframe_mass_kg[0]
        assert r.drag_area_xy_m2[0] <= t.drag_area_xy_m2 <= r.drag_area_xy_m2[1]
        assert r.rotor_radius_m[0] <= t.rotor.radius_m <= r.rotor_radius_m[1]
        assert r.esc_efficiency[0] <= t.motor.esc_efficiency <= r.esc_efficiency[1]
        assert r.home_alt_amsl_m[0] <= t.home_alt_amsl_m <= r.home_alt_amsl_m[1]
        assert t.v_b_s_v == pytest.approx(3.2 * b.cells_series)
        assert nav.cruise_speed_mps <= nav.max_horizontal_speed_mps
        assert r.climb_speed_mps[0] <= nav.climb_speed_mps <= r.climb_speed_mps[1]
        p = v.plausibility
        assert p.ok and p == plausibility(t)
        assert p.hover_duty_at_cutoff <= MAX_HOVER_DUTY_AT_CUTOFF
        assert 300.0 <= p.hover_endurance_s <= 2400.0
    # The population does vary what it says it varies.
    assert {v.cells_series for v in pop} == {3, 4}
    assert any(v.aged for v in pop) and not all(v.aged for v in pop)
    masses = [v.truth.mass_kg for v in pop]
    assert max(masses) - min(masses) > 0.5


def test_an_implausible_vehicle_is_refused() -> None:
    # Twice the paper hexarotor's mass on its own pack: no thrust margin at V_b,s.
    heavy = TruthVehicle(mass_kg=4.0)
    assert not plausibility(heavy).ok
    assert any("thrust command" in r for r in plausibility(heavy).reasons)
    weak = TruthVehicle(battery=TruthBatteryParams(r0_ohm=0.06))
    assert any("sags" in r for r in plausibility(weak).reasons)
    assert plausibility(TruthVehicle()).ok
    narrow = dataclasses.replace(PopulationRanges(), airframe_mass_kg=(5.0, 5.5))
    with pytest.raises(RuntimeError, match="no plausible vehicle"):
        draw_vehicle(np.random.default_rng(0), ranges=narrow, max_draws=5)


def test_random_mission_flies_and_the_true_margin_is_a_hover_to_a_limit() -> None:
    rng = np.random.default_rng(5)
    v = draw_vehicle(rng)
    mission = random_waypoint_mission(rng, v.home)
    assert len(plan_legs(mission, v.nav)) >= 4
    sim = make_simulator(v, mission, rng, soc0=1.0)
    res = sim.run()
    assert res.end_reason == "mission_complete"
    e = airborne_energy_j(res.record)
    assert 0.5 * res.energy_j < e <= res.energy_j
    hm = true_hover_margin(sim, v_b_s_v=v.truth.v_b_s_v, soc_s=0.1, delta_t_max=0.78)
    assert hm.limit in ("v_b_s", "soc_s", "delta_t_max")
    assert 0.0 < hm.margin_s
    # Looser limits can only give more time; the simulator's own end (V_b,s, delta_T = 1,
    # 2 s persistence) is looser than SoC_s = 0.1 and delta_T,max = 0.78.
    loose = true_hover_margin(sim, v_b_s_v=v.truth.v_b_s_v, soc_s=0.0, delta_t_max=1.0)
    assert loose.margin_s >= hm.margin_s
    assert res.true_margin_s is not None
    assert loose.margin_s == pytest.approx(res.true_margin_s, abs=3.0)


def test_bench_bookkeeping_on_a_tiny_population(tmp_path: Path) -> None:
    bench = _bench()
    settings = bench.BenchSettings(
        vehicles=1, flights=2, validation=2, particles=3, iterations=2, seed=7,
        train_duration_s=120.0, keep_dir=str(tmp_path),
    )  # fmt: skip
    result = bench.run(settings, progress=False)
    cases = [c for r in result["vehicles"] for c in r["cases"]]
    assert len(cases) == 2
    assert cases[0]["mission"] == "validation-42wp" and cases[0]["soc0"] == 1.0
    assert 0.4 <= cases[1]["soc0"] <= 1.0
    # The user's files were all written by the commands.
    work = tmp_path / "vehicle-000"
    for name in ("cell-hppc.csv", "battery.json", "model.json", "vehicle.json", "val-1.csv"):
        assert (work / name).is_file()
    for c in cases:
        assert c["truth"]["energy_j"] > 0
        if c["completed"]:
            assert math.isfinite(c["truth"]["t_m_s"])
        for m in bench.METHODS:
            assert math.isfinite(c[m]["energy_j"]) and math.isfinite(c[m]["t_m_s"])
            lo, hi = c[m]["energy_band_j"]
            assert lo <= c[m]["energy_j"] <= hi
            tlo, thi = c[m]["t_m_band_s"]
            assert tlo <= c[m]["t_m_s"] <= thi
            assert math.isfinite(c[m]["inflight_max_s"]) and c[m]["inflight_max_s"] >= 0
        assert c["soc"]["n_points"] >= 1 and math.isfinite(c["soc"]["ekf_rmse"])
    # Baselines differ from each other and from FlightMargin (each is its own model).
    assert len({round(cases[0][m]["energy_j"]) for m in bench.METHODS}) == 3
    s = result["summary"]
    assert s["cases"] == 2 and s["completed"] + s["not_completed"] == 2
    for m in bench.METHODS:
        ms = s["methods"][m]
        for key in ("coverage_energy", "coverage_t_m", "coverage_t_m_low_edge"):
            assert math.isnan(ms[key]) if s["completed"] == 0 else 0.0 <= ms[key] <= 1.0
        assert ms["false_go"] + ms["false_nogo"] <= 2
    table = bench.format_table(s)
    assert "coverage of the t_m band" in table and "constant" in table and "linear" in table


def test_baseline_fit_recovers_a_known_law() -> None:
    bench = _bench()
    rng = np.random.default_rng(1)
    v = draw_vehicle(rng)
    from app.sim.training import training_mission

    records = [
        make_simulator(
            v, training_mission(rng, p, duration_s=120.0, home=v.home), rng, compute_margin=False
        )
        .run()
        .record
        for p in ("horizontal", "vertical", "mixed")
    ]
    lin = bench.fit_baseline("linear", records)
    const = bench.fit_baseline("constant", records)
    assert lin.band_w[0] <= 0.0 <= lin.band_w[1]
    # Climbing (v_v < 0, NED) costs power; the constant baseline is the mean.
    assert lin.coef[1] < 0
    from app.logs.training import power_samples

    samples, _ = power_samples(records)
    assert const.coef[0] == pytest.approx(float(np.mean(samples.power_w)))
