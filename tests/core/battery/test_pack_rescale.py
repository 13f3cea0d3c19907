"""Rescaling a pack to another cell arrangement (pack -> cell -> pack)."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.battery.ecm import simulate_ecm
from app.core.battery.model import BatteryModel
from app.core.battery.pack import cell_of_pack, rescale_pack, scale_to_pack


def test_paper_3s_rescaled_to_4s(paper: BatteryModel) -> None:
    pack = rescale_pack(paper, 4, 1)
    assert (pack.cells_series, pack.cells_parallel) == (4, 1)
    assert pack.name == "paper 3S 4Ah as 4S1P"
    assert pack.capacity_ah == pytest.approx(4.0)
    assert pack.nominal_voltage_v == pytest.approx(14.8)
    assert pack.energy_total_j == pytest.approx(4 * 14.8 * 3600)
    assert pack.ecm.r_i_ohm == pytest.approx(0.0416 * 4 / 3)
    assert pack.ecm.r_d_ohm == pytest.approx(0.0096 * 4 / 3)
    assert pack.ecm.c_d_f == pytest.approx(1016 * 3 / 4)
    assert pack.ecm.c_t_f == pytest.approx(14400)
    assert pack.ecm.tau_s == pytest.approx(paper.ecm.tau_s)
    soc = np.linspace(0, 1, 41)
    np.testing.assert_allclose(pack.ocv_of_soc(soc), paper.ocv_of_soc(soc) * 4 / 3, rtol=1e-12)
    ocv = np.linspace(10.0, 12.5, 26)
    np.testing.assert_allclose(pack.soc_of_ocv(ocv * 4 / 3), paper.soc_of_ocv(ocv), atol=1e-12)
    assert pack.fit_stats["rescaled_from"] == {
        "name": "paper 3S 4Ah",
        "cells_series": 3,
        "cells_parallel": 1,
    }
    assert BatteryModel.from_dict(pack.to_dict()).ecm == pack.ecm


def test_rescaled_pack_voltage_matches_cell_simulation(paper: BatteryModel) -> None:
    t = np.arange(0.0, 60.0, 0.5)
    i_pack = 20 + 5 * np.sin(t / 5)
    pack = rescale_pack(paper, 6, 2)
    cell = cell_of_pack(paper)
    v_pack = simulate_ecm(pack, t, i_pack, 0.7).voltage_v
    v_cell = simulate_ecm(cell, t, i_pack / 2, 0.7).voltage_v
    np.testing.assert_allclose(v_pack, 6 * v_cell, rtol=1e-12)
    assert pack.capacity_ah == pytest.approx(8.0)


def test_cell_of_pack_inverts_scale_to_pack(paper: BatteryModel) -> None:
    cell = cell_of_pack(paper)
    assert (cell.cells_series, cell.cells_parallel) == (1, 1)
    assert cell.nominal_voltage_v == pytest.approx(3.7)
    back = scale_to_pack(cell, 3, 1)
    for name in ("r_i_ohm", "r_d_ohm", "c_d_f", "c_t_f"):
        assert getattr(back.ecm, name) == pytest.approx(getattr(paper.ecm, name), rel=1e-12)
    fitted = BatteryModel(
        name="c",
        capacity_ah=2.0,
        nominal_voltage_v=3.6,
        ecm=cell.ecm,
        ocv_of_soc=cell.ocv_of_soc,
        soc_of_ocv=cell.soc_of_ocv,
        fit_stats={"rmse_v": 0.01, "n_samples": 5},
    )
    pack = scale_to_pack(fitted, 4, 2)
    again = cell_of_pack(pack)
    assert again.name == "c"
    assert again.fit_stats == {"rmse_v": 0.01, "n_samples": 5}
    assert again.capacity_ah == pytest.approx(2.0)
    # a pack not made by scale_to_pack: its voltage errors are divided per cell
    plain = cell_of_pack(BatteryModel(**{**pack.__dict__, "fit_stats": {"rmse_v": 0.08}}))
    assert plain.fit_stats == {"rmse_v": pytest.approx(0.02)}


def test_rescale_rejects_bad_counts(paper: BatteryModel) -> None:
    with pytest.raises(ValueError, match="series"):
        rescale_pack(paper, 0, 1)
    with pytest.raises(ValueError, match="cells_parallel"):
        cell_of_pack(BatteryModel(**{**paper.__dict__, "cells_parallel": 0}))
