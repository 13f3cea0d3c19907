"""Pack scaling from a cell model."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.battery.ecm import simulate_ecm
from app.core.battery.model import BatteryModel
from app.core.battery.pack import scale_to_pack


def test_scale_to_pack_numbers(paper) -> None:
    cell = BatteryModel(
        name="cell",
        capacity_ah=4.0,
        nominal_voltage_v=3.7,
        ecm=paper.ecm,
        ocv_of_soc=paper.ocv_of_soc,
        soc_of_ocv=paper.soc_of_ocv,
        fit_stats={"rmse_v": 0.01, "max_abs_error_v": 0.05, "n_samples": 10},
    )
    pack = scale_to_pack(cell, 6, 2)
    assert pack.name == "cell 6S2P"
    assert (pack.cells_series, pack.cells_parallel) == (6, 2)
    assert pack.capacity_ah == pytest.approx(8.0)
    assert pack.nominal_voltage_v == pytest.approx(22.2)
    assert pack.ecm.r_i_ohm == pytest.approx(0.0416 * 3)
    assert pack.ecm.r_d_ohm == pytest.approx(0.0096 * 3)
    assert pack.ecm.c_d_f == pytest.approx(1016 / 3)
    assert pack.ecm.c_t_f == pytest.approx(28800)
    assert pack.ecm.tau_s == pytest.approx(cell.ecm.tau_s)
    assert pack.energy_total_j == pytest.approx(12 * cell.energy_total_j)
    soc = np.linspace(0, 1, 51)
    np.testing.assert_allclose(pack.ocv_of_soc(soc), 6 * cell.ocv_of_soc(soc), rtol=1e-12)
    ocv = np.linspace(10.0, 12.5, 26)
    np.testing.assert_allclose(pack.soc_of_ocv(6 * ocv), cell.soc_of_ocv(ocv), atol=1e-12)
    assert pack.fit_stats["rmse_v"] == pytest.approx(0.06)
    assert pack.fit_stats["cell_fit_stats"]["rmse_v"] == 0.01
    assert BatteryModel.from_dict(pack.to_dict()).ecm == pack.ecm


def test_pack_terminal_voltage_is_series_times_cell_at_current_over_parallel(paper) -> None:
    t = np.arange(0.0, 100.0, 0.5)
    i_pack = 30 + 10 * np.sin(t / 7)
    pack = scale_to_pack(paper, 4, 3, name="p")
    v_pack = simulate_ecm(pack, t, i_pack, 0.8).voltage_v
    v_cell = simulate_ecm(paper, t, i_pack / 3, 0.8).voltage_v
    np.testing.assert_allclose(v_pack, 4 * v_cell, rtol=1e-12)


def test_scale_to_pack_rejects_bad_counts(paper) -> None:
    with pytest.raises(ValueError, match="series"):
        scale_to_pack(paper, 0, 1)
    with pytest.raises(ValueError, match="parallel"):
        scale_to_pack(paper, 2, 1.5)  # type: ignore[arg-type]
