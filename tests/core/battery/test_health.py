"""Issue 18: SoC from any start (the OCV table, the filter's invariants) and the pack's health."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.core.battery.ekf import EkfNoise, SocEkf, robust_noise
from app.core.battery.health import DETERMINED_STD, PackEstimate, PackHealth
from app.core.battery.initial import initial_soc
from app.core.battery.ocv import MonotoneOcv
from app.core.margin import MarginSettings, circuit_flight_time_margin
from app.sim.battery import cell_ocv_v


def test_the_table_is_the_model_where_it_increases_and_flat_in_its_dips(paper) -> None:
    table = MonotoneOcv.from_model(paper.ocv_of_soc)
    v = np.asarray(table.ocv_v)
    assert np.all(np.diff(v) >= 0)
    grid = np.linspace(0.0, 1.0, v.size)
    model = np.asarray(paper.ocv_of_soc(grid))
    # Table 3 dips between 0.375 and 0.41 (11.371 -> 11.361 V): the table holds 11.371 there
    dip = (grid > 0.38) & (grid < 0.40)
    assert np.all(model[dip] < v[dip] - 1e-4)
    assert np.all(np.abs(np.diff(v[dip])) < 1e-12)
    rising = np.concatenate([[True], np.diff(model) > 0]) & (model >= np.maximum.accumulate(model))
    np.testing.assert_allclose(v[rising], model[rising], atol=1e-12)
    # the inverse: the lowest SoC that reaches a voltage
    for s in (0.05, 0.3, 0.5, 0.9):
        assert table.soc_at(table.value_and_slope(s)[0]) == pytest.approx(s, abs=1e-9)
    assert table.soc_at(0.0) == 0.0 and table.soc_at(99.0) == 1.0


def test_the_filter_never_uses_a_slope_of_the_wrong_sign(paper) -> None:
    # The consequent slope at SoC 0.375-0.40 is +1.3 to +1.5 V while the curve falls: the
    # cause of the run-away of issue 18. The filter's slope is the curve's, and 0 in the dip.
    ekf = SocEkf(paper, robust_noise(paper), soc0=0.5)
    for s in np.linspace(0.0, 1.0, 401):
        _, slope = ekf._ocv(float(s))
        assert slope >= 0.0
        h = 1e-4
        lo, hi = ekf._ocv(float(s) - h)[0], ekf._ocv(float(s) + h)[0]
        if 0.01 < s < 0.99:
            # the function it linearises increases (to within the table's 0.0025 grid: a peak
            # between two grid points overshoots the running maximum by micro-volts)
            assert hi >= lo - 1e-5
    assert ekf._ocv(0.39)[1] == 0.0


def test_a_rested_start_at_035_does_not_run_away(paper) -> None:
    # Issue 18: a pack at 0.35 (the simulator's OCV chart), rested 30 s on the ground, then
    # 25 A. The paper's tables put its rested voltage in their dip; the EKF rose 0.388 ->
    # 0.484 while the pack fell. Now the SoC falls with the charge drawn.
    q_c = paper.ecm.c_t_f
    soc, dt = 0.35, 0.1
    start = initial_soc(paper, 3 * float(cell_ocv_v(0.35)), 0.0)
    assert start.soc_std < 0.2  # the secant over +-sigma_OCV, not the 0.5 cap of a flat spot
    ekf = SocEkf(paper, robust_noise(paper), soc0=start.soc, p0=start.covariance)
    v_d, est = 0.0, []
    rng = np.random.default_rng(0)
    for k in range(1500):
        i = 0.05 if k < 300 else 25.0 + 3.0 * np.sin(k / 20)
        soc -= i * dt / q_c
        v_d += (0.015 * i - v_d) * dt / 60.0
        v = 3 * float(cell_ocv_v(soc)) - 0.033 * i - v_d + rng.normal(0.0, 0.01)
        est.append(ekf.step(float(i), float(v), dt).soc)
    est_a = np.asarray(est)
    assert np.max(est_a) <= start.soc + 0.005
    assert est_a[-1] < start.soc - 0.8 * (0.35 - soc)


@pytest.mark.parametrize("seed", range(12))
def test_covariance_symmetric_psd_and_soc_in_bounds(paper, seed) -> None:
    # filterpy-style invariants over random starts, packs and load profiles: P symmetric
    # positive semi-definite, SoC in [0, 1], the state finite, at every step.
    rng = np.random.default_rng(seed)
    fitted = dataclasses.replace(paper, fit_stats={"rmse_v": 0.02, "capacity_source": "t"})
    battery = fitted if seed % 2 else paper
    soc0 = float(rng.uniform(0.0, 1.0))
    ekf = SocEkf(battery, robust_noise(battery), soc0=soc0, p0=np.diag([0.3**2, 0.01**2]))
    true_soc = float(rng.uniform(0.05, 1.0))
    offset = float(rng.normal(0.0, 0.1))
    for _ in range(400):
        i = float(rng.choice([0.0, 5.0, 20.0, 40.0]) + rng.normal(0.0, 1.0))
        true_soc = max(true_soc - i * 0.1 / 14400.0, 0.0)
        v = float(paper.ocv_of_soc(true_soc)) - 0.05 * i + offset + rng.normal(0.0, 0.02)
        s = ekf.step(i, v, 0.1)
        p = s.covariance
        np.testing.assert_array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() >= -1e-12
        assert 0.0 <= s.soc <= 1.0
        assert np.isfinite(s.v_d_v)


def test_algorithm_1_as_printed_is_not_clipped(paper) -> None:
    ekf = SocEkf(paper, EkfNoise(), soc0=0.99)
    s = ekf.step(0.0, 13.5, 0.1)  # far above full: the paper's filter goes beyond 1
    assert s.soc > 1.0


def _steps(health: PackHealth, paper, r_factor: float, n: int = 600) -> PackEstimate:
    """A pack with ``r_factor`` times the paper's R_i, current stepping 10 <-> 25 A."""
    rng = np.random.default_rng(1)
    soc, est = 0.9, PackEstimate()
    for k in range(n):
        i = 10.0 if (k // 20) % 2 else 25.0
        soc -= i * 0.1 / paper.ecm.c_t_f
        v = float(paper.ocv_of_soc(soc)) - r_factor * paper.ecm.r_i_ohm * i
        v += rng.normal(0.0, 0.005)
        est = health.update(0.1 * k, i, v, soc=soc, v_d_v=0.0, v_d_var=0.0)
    return est


@pytest.mark.parametrize(("factor", "weaker"), [(1.0, False), (1.5, True)])
def test_the_step_resistance_is_found_with_its_doubt(paper, factor, weaker) -> None:
    health = PackHealth(
        paper, soc0=0.9, soc0_std=0.05, model_voltage_std_v=0.02, resistance_rel_std=0.3,
        error_time_s=600.0,
    )  # fmt: skip
    est = _steps(health, paper, factor)
    assert est.resistance_determined
    assert est.resistance_factor == pytest.approx(factor, abs=3 * est.resistance_factor_std)
    assert est.resistance_factor_std < DETERMINED_STD
    assert est.pack_weaker is weaker


def test_the_margin_never_sees_a_pack_better_than_its_profile(paper) -> None:
    better = PackEstimate(
        capacity_factor=1.2, capacity_factor_std=0.01, capacity_determined=True,
        resistance_factor=0.8, resistance_factor_std=0.01, resistance_determined=True,
    )  # fmt: skip
    assert better.margin_battery(paper) is paper
    worse = dataclasses.replace(better, capacity_factor=0.8, resistance_factor=1.5)
    b = worse.margin_battery(paper)
    assert b.ecm.r_i_ohm == pytest.approx(1.5 * paper.ecm.r_i_ohm)
    assert b.ecm.r_d_ohm == pytest.approx(1.5 * paper.ecm.r_d_ohm)
    assert b.ecm.tau_s == pytest.approx(paper.ecm.tau_s)
    # the capacity is reported, not used (health.CAPACITY_IN_MARGIN: biased by the 1-RC read)
    assert b.capacity_ah == paper.capacity_ah and b.ecm.c_t_f == paper.ecm.c_t_f
    kw = dict(
        settings=MarginSettings(delta_t_max=0.78, v_b_s_v=9.6, soc_s=0.10), soc0=0.6,
        energy_required_j=20e3, mean_power_w=250.0, hover_power_w=240.0, v_b_min_v=9.6,
    )  # fmt: skip
    weak_tm = circuit_flight_time_margin(battery=b, **kw).flight_time_margin_s
    assert weak_tm < circuit_flight_time_margin(battery=paper, **kw).flight_time_margin_s
    undetermined = dataclasses.replace(
        worse, capacity_determined=False, resistance_determined=False
    )
    assert undetermined.margin_battery(paper) is paper


def test_health_state_round_trip(paper) -> None:
    kw = dict(soc0=0.9, soc0_std=0.05, model_voltage_std_v=0.02, resistance_rel_std=0.3,
              error_time_s=600.0)  # fmt: skip
    a = PackHealth(paper, **kw)
    _steps(a, paper, 1.3, n=300)
    b = PackHealth(paper, **kw)
    b.load_state(a.state_dict())
    assert b.estimate == a.estimate
    ea, eb = _steps(a, paper, 1.3, n=100), _steps(b, paper, 1.3, n=100)
    assert ea == eb


def _deficit_flight(battery, *, volts_low_v: float, n: int = 3000, dt: float = 0.1):
    """A pack on the profile's own circuit at 20 A from a rest, its voltage ``volts_low_v``
    below it from take-off, and by as much again for every 0.1 of SoC drawn."""
    e = battery.ecm
    health = PackHealth(
        battery, soc0=0.9, soc0_std=0.02, model_voltage_std_v=0.03,
        resistance_rel_std=0.1, error_time_s=120.0,
    )  # fmt: skip
    soc, v_d = 0.9, 0.0
    health.update(0.0, 0.0, float(battery.ocv_of_soc(soc)), soc=soc, v_d_v=0.0, v_d_var=0.0)
    for k in range(1, n):
        i = 20.0
        a = np.exp(-dt / (e.r_d_ohm * e.c_d_f))
        v_d = v_d * a + e.r_d_ohm * i * (1 - a)
        soc -= i * dt / e.c_t_f
        low = volts_low_v * (1.0 + (0.9 - soc) / 0.1)
        v = float(battery.ocv_of_soc(soc)) - e.r_i_ohm * i - v_d - low
        est = health.update(k * dt, i, v, soc=soc, v_d_v=v_d, v_d_var=0.0)
    return health, est, soc


def test_the_voltage_deficit_is_the_circuit_minus_the_pack_and_grows_as_it_drains(paper) -> None:
    _, est, soc = _deficit_flight(paper, volts_low_v=0.1)
    # after 300 s at 20 A (0.42 of SoC drawn) the pack is 0.1 V x (1 + 4.2) below the circuit
    # (the exponential mean lags the rise by its 30 s: 20 A x 30 s is 0.042 of SoC, 0.04 V)
    assert est.voltage_deficit_determined
    assert est.voltage_deficit_v == pytest.approx(0.1 * (1 + (0.9 - soc) / 0.1) - 0.04, abs=0.02)
    assert est.voltage_deficit_slope_v == pytest.approx(1.0, rel=0.02)  # 0.1 V per 0.1 SoC
    assert est.pack_weaker  # above 2 x 30 mV and 3 x 30 mV per cell
    assert est.deficit_in_use == est.voltage_deficit_v
    # the pessimistic edge: at SoC 0.1 it will be 0.1 V x 9 below (the slope's extrapolation)
    growth = est.deficit_growth_v(soc, 0.1)
    assert est.deficit_in_use + growth == pytest.approx(0.1 * 9 - 0.04, abs=0.03)
    assert est.deficit_growth_v(soc, soc + 0.1) == 0.0  # nothing drawn: nothing more


def test_a_pack_above_its_profile_adds_nothing_to_the_margin(paper) -> None:
    health, est, soc = _deficit_flight(paper, volts_low_v=-0.05)
    assert est.voltage_deficit_v < 0 and est.voltage_deficit_slope_v < 0
    assert est.deficit_in_use == 0.0 and est.deficit_growth_v(soc, 0.1) == 0.0
    assert not est.pack_weaker
    # and a state saved before the deficit existed still loads (no deficit counted yet)
    state = health.state_dict()
    for key in ("soc0", "vd_model", "deficit", "deficit_line"):
        state.pop(key)
    health.load_state(state)
    assert not health.estimate.voltage_deficit_determined
    assert health.estimate.deficit_in_use == 0.0
