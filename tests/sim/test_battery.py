import numpy as np
import pytest

from app.sim.battery import TruthBattery, cell_ocv_v
from app.sim.vehicle import TruthBatteryParams


def test_ocv_curve_is_monotone_lipo_and_near_paper_table3():
    s = np.linspace(0, 1, 201)
    v = cell_ocv_v(s)
    assert np.all(np.diff(v) > 0)
    assert v[-1] == pytest.approx(4.20) and v[0] == pytest.approx(3.27)
    # Paper Table 3 evaluated at SoC 0.1, 0.2, 0.3: 11.12, 11.20, 11.32 V (ERRATA 2).
    np.testing.assert_allclose(3 * cell_ocv_v([0.1, 0.2, 0.3]), [11.12, 11.20, 11.32], atol=0.06)


def test_current_solves_power_quadratic_and_coulombs_add_up():
    b = TruthBattery(TruthBatteryParams())
    r = b.step(np.full(2000, 260.0), 0.05)
    np.testing.assert_allclose(r.voltage_v * r.current_a, 260.0, rtol=1e-9)
    used_ah = r.current_a.sum() * 0.05 / 3600
    assert 1.0 - b.soc == pytest.approx(used_ah / 4.0, rel=1e-9)
    # Two RC pairs: the voltage keeps sagging after the fast pair has settled.
    assert r.voltage_v[200] - r.voltage_v[1999] > 0.15


def test_aged_pack_and_weak_cell_sag_more():
    p = np.full(600, 260.0)
    new = TruthBattery(TruthBatteryParams()).step(p, 0.05)
    aged = TruthBattery(TruthBatteryParams().aged()).step(p, 0.05)
    weak = TruthBattery(TruthBatteryParams())
    weak.set_cell_resistance_factor(0, 4.0)
    wk = weak.step(p, 0.05)
    assert aged.voltage_v[-1] < new.voltage_v[-1] - 0.2
    assert wk.cell_voltage_v[-1, 0] < wk.cell_voltage_v[-1, 1] - 0.1


def test_unreachable_power_is_flagged():
    r = TruthBattery(TruthBatteryParams(), soc0=0.02).step(np.full(10, 5000.0), 0.05)
    assert not r.ok.any()
