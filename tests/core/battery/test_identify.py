"""Identification from the real ORNL HPPC test, validated on the 1C discharge.

Measured (numpy 2.4): R_i 1.795 mOhm, R_d 2.04 mOhm, tau 67 s, Q_B 30.51 Ah; with the SoC
resistance table applied, HPPC fit RMSE 9.1 mV, max 45.5 mV, 1C validation RMSE 21.4 mV, max
63.1 mV (without it 9.0 / 44.5 mV and 21.9 / 63.1 mV).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.core.battery.ecm import simulate_ecm_parameters
from app.core.battery.identify import (
    discharge_window,
    find_rests,
    identify_battery,
    resistance_scale_from_steps,
    validate_battery,
)
from app.logs.battery_test_csv import read_battery_test_csv
from app.sim.hppc import simulate_hppc
from app.sim.vehicle import TruthBatteryParams
from tests.core.battery.conftest import DISCHARGE_CSV, HPPC_CSV


@pytest.fixture(scope="module")
def hppc():
    test = read_battery_test_csv(HPPC_CSV)
    return test, identify_battery(test.time_s, test.current_a, test.voltage_v)


def test_hppc_rests_and_ocv_points(hppc) -> None:
    test, ident = hppc
    rests = find_rests(test.time_s, test.current_a)
    assert rests.count == 10  # the 1 h rest at full charge and the nine 59-min rests
    assert ident.battery.fit_stats["n_rest_points"] == 10
    assert ident.rest_soc[0] == 1.0
    np.testing.assert_allclose(np.diff(ident.rest_soc), -0.104, atol=0.002)  # 3.18 Ah steps
    assert ident.rest_ocv_v[0] == pytest.approx(4.182)
    assert np.all(np.diff(ident.rest_ocv_v) < 0)


def test_hppc_parameters_are_plausible_for_a_leaf_cell(hppc) -> None:
    _, ident = hppc
    b = ident.battery
    assert 1e-3 < b.ecm.r_i_ohm < 3e-3
    assert 0.5e-3 < b.ecm.r_d_ohm < 5e-3
    assert 10 < b.ecm.tau_s < 300
    assert 30.0 < b.capacity_ah < 34.0
    assert b.ecm.c_t_f == pytest.approx(3600 * b.capacity_ah)  # Eq. (20), eta = 1
    assert 3.7 < b.nominal_voltage_v < 3.9
    assert b.fit_stats["relative_std"]["r_i_ohm"] < 0.05


def test_hppc_fit_error_bound(hppc) -> None:
    """Measured 9.0 mV RMSE and 44.5 mV max over 12,873 samples."""
    _, ident = hppc
    s = ident.battery.fit_stats
    assert s["rmse_v"] < 0.012
    assert s["max_abs_error_v"] < 0.060
    assert s["n_samples"] == ident.time_s.size == 12873
    rmse = float(np.sqrt(np.mean(ident.residual_v**2)))
    assert rmse == pytest.approx(s["rmse_v"])
    assert s["fit_time_s"] < 20


def test_fuzzy_ocv_is_monotone_and_round_trips(hppc) -> None:
    _, ident = hppc
    b = ident.battery
    grid = np.linspace(0.0, 1.0, 2001)
    assert np.all(np.diff(b.ocv_of_soc(grid)) > 0)
    assert np.max(np.abs(b.soc_of_ocv(b.ocv_of_soc(grid)) - grid)) < 0.02  # measured 0.013
    # The fuzzy curve follows the relaxed rest voltages within 10 mV (measured 8.7 max).
    assert np.max(np.abs(b.ocv_of_soc(ident.rest_soc) - ident.rest_ocv_v)) < 0.010
    points = b.ocv_of_soc.points
    assert np.all(np.diff(points, axis=1) >= 0)  # proper trapezoids (ERRATA 1)
    assert b.ocv_of_soc.n_rules == 8


def test_validation_on_the_1c_discharge(hppc) -> None:
    """Measured 21.9 mV RMSE and 63.1 mV max (the 1-RC model misses the slow recovery)."""
    _, ident = hppc
    other = read_battery_test_csv(DISCHARGE_CSV)
    window = discharge_window(other.time_s, other.current_a)
    assert other.voltage_v[window.start] == pytest.approx(4.189)
    val = validate_battery(
        ident.battery,
        other.time_s[window],
        other.current_a[window],
        other.voltage_v[window],
    )
    assert val.soc0 == pytest.approx(1.0, abs=0.01)
    assert val.rmse_v < 0.030
    assert val.max_abs_error_v < 0.080
    assert val.soc[-1] == pytest.approx(1.0 - 30.33 / ident.battery.capacity_ah, abs=0.01)


def test_identification_recovers_a_simulated_battery(hppc) -> None:
    """Simulate on the real HPPC current with the fitted parameters and OCV curve, refit.

    The truth's OCV is the identification's own interpolated curve, which the fit can
    represent, so the parameters must come back (measured: within 0.5 %).
    """
    test, ident = hppc
    truth = ident.battery.ecm
    k0 = int(find_rests(test.time_s, test.current_a).start_index[0])  # keep the whole rest
    t, i = test.time_s[k0:], test.current_a[k0:]

    def curve(soc):
        return np.interp(soc, ident.ocv_curve_soc, ident.ocv_curve_v)

    v = simulate_ecm_parameters(truth, curve, t, i, 1.0, hold="next").voltage_v
    again = identify_battery(t, i, v)
    assert again.battery.capacity_ah == pytest.approx(ident.battery.capacity_ah, rel=1e-9)
    assert again.battery.ecm.r_i_ohm == pytest.approx(truth.r_i_ohm, rel=0.01)
    assert again.battery.ecm.r_d_ohm == pytest.approx(truth.r_d_ohm, rel=0.02)
    assert again.battery.ecm.tau_s == pytest.approx(truth.tau_s, rel=0.03)
    assert again.battery.fit_stats["interpolated_ocv_rmse_v"] < 0.002


def test_identification_rejects_a_test_without_rests() -> None:
    t = np.arange(0.0, 3600.0)
    with pytest.raises(ValueError, match="found no rest"):
        identify_battery(t, np.full(t.size, 10.0), np.linspace(4.1, 3.5, t.size))
    with pytest.raises(ValueError, match="samples"):
        identify_battery(t, t[:-1], t)


def test_resistance_rise_toward_empty_is_read_from_the_current_steps() -> None:
    # The simulator's pack multiplies every resistance by 1 + exp(-SoC / 0.08); its pulse
    # test's current steps must give that shape (over its median), and the real cell's a
    # nearly flat one that rises only at the bottom.
    prm = TruthBatteryParams(cells_series=1, capacity_ah=4.0, nominal_voltage_v=3.7)
    test = simulate_hppc(prm, rng=np.random.default_rng(0))
    scale = identify_battery(test.time_s, test.current_a, test.voltage_v, hold="next").battery
    assert scale.resistance_scale is not None
    shape = [1 + math.exp(-s / prm.low_soc_scale) for s in np.linspace(0.0, 1.0, 21)]
    for soc in (0.0, 0.1, 0.2, 0.6):
        truth = (1 + math.exp(-soc / prm.low_soc_scale)) / float(np.median(shape))
        assert float(scale.resistance_factor(soc)) == pytest.approx(truth, rel=0.04), soc
    real = read_battery_test_csv(HPPC_CSV)
    cell = identify_battery(real.time_s, real.current_a, real.voltage_v).battery
    assert cell.resistance_scale is not None
    factors = np.asarray(cell.resistance_scale.factor)
    assert np.all((factors > 0.9) & (factors < 1.15))
    assert float(cell.resistance_factor(0.05)) > float(cell.resistance_factor(0.5))


def test_resistance_table_needs_steps_at_three_charge_levels() -> None:
    # Steps of 4 A on a cell whose ohmic resistance is 10, 12 and 20 mOhm at SoC 0.9, 0.5
    # and 0.1: the factors are those over their median; steps at one level give no table.
    t = np.arange(60.0)
    i = np.zeros(60)
    soc = np.repeat([0.9, 0.5, 0.1], 20)
    i[[5, 25, 45]] = 4.0  # a one-second pulse at each level
    r = np.repeat([0.010, 0.012, 0.020], 20)
    v = 3.7 - r * i
    scale = resistance_scale_from_steps(t, i, v, soc)
    assert scale is not None and scale.soc == (0.1, 0.5, 0.9)
    np.testing.assert_allclose(scale.factor, [20 / 12, 1.0, 10 / 12])
    assert resistance_scale_from_steps(t[:20], i[:20], v[:20], soc[:20]) is None
