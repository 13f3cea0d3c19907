"""The initial SoC from a rested or lightly loaded voltage; its covariance from the OCV slope."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.core.battery.initial import (
    UNFITTED_OCV_STD_V_PER_CELL,
    UNFITTED_R_I_REL_STD,
    initial_soc,
    initial_soc_at,
    model_ocv_std_v,
    ocv_slope_v,
)


def test_rested_voltage_in_the_flat_middle_by_hand(paper) -> None:
    # Table 3 at SoC 0.45-0.55: only rule 3 fires (core 0.3055-0.5641), V_oc = 1.325 SoC + 10.83,
    # so V = 11.4925 V at rest is SoC 0.5 and the central slope is exactly 1.325 V.
    r = initial_soc(paper, 11.4925, 0.0)
    assert r.soc == pytest.approx(float(paper.soc_of_ocv(11.4925)))
    assert abs(r.soc - 0.5) < 0.02  # the fitted SoC(OCV) round trip (ERRATA 2)
    assert r.slope_v == pytest.approx(1.325, abs=1e-9)
    # sigma_ocv^2 = sigma_V^2 + (R_i sigma_I)^2 + sigma_model^2 at I = 0 (no R_i, R_d term):
    # 0.01^2 + (0.0416 * 0.05)^2 + (3 * 0.03)^2 = 0.0082043 V^2; / 1.325 -> 0.06836.
    ocv_std = math.sqrt(0.01**2 + (0.0416 * 0.05) ** 2 + (3 * UNFITTED_OCV_STD_V_PER_CELL) ** 2)
    assert r.ocv_std_v == pytest.approx(ocv_std, rel=1e-12)
    assert r.soc_std == pytest.approx(ocv_std / 1.325, rel=1e-9)
    np.testing.assert_allclose(r.covariance, np.diag([r.soc_std**2, 1e-8]))


def test_loaded_voltage_adds_r_i_i_half_the_polarisation_and_their_doubt(paper) -> None:
    i = 10.0
    rested = initial_soc(paper, 11.4925, 0.0)
    v = 11.4925 - (0.0416 + 0.0096 / 2) * i  # the same OCV seen at 10 A, V_d half-way
    loaded = initial_soc(paper, v, i)
    assert loaded.ocv_v == pytest.approx(11.4925, abs=1e-12)
    assert loaded.soc == pytest.approx(rested.soc, abs=1e-12)
    extra = (UNFITTED_R_I_REL_STD * 0.0416 * i) ** 2 + (0.0096 * i / math.sqrt(12)) ** 2
    assert loaded.ocv_std_v**2 == pytest.approx(rested.ocv_std_v**2 + extra, rel=1e-12)
    assert loaded.v_d_v == pytest.approx(0.048) and loaded.v_d_std_v == pytest.approx(
        0.096 / math.sqrt(12)
    )


def test_the_covariance_follows_the_slope(paper) -> None:
    # Steep near full (rule 5, 1.91 V per unit) and near empty: smaller SoC doubt than in the
    # flat middle for the same voltage doubt.
    flat = initial_soc(paper, float(paper.ocv_of_soc(0.45)), 0.0)
    steep = initial_soc(paper, float(paper.ocv_of_soc(0.9)), 0.0)
    assert steep.slope_v > flat.slope_v
    assert steep.soc_std < flat.soc_std
    assert steep.soc_std * steep.slope_v == pytest.approx(flat.soc_std * flat.slope_v, rel=1e-9)
    assert ocv_slope_v(paper, 0.5) == pytest.approx(1.325, abs=1e-9)


def test_a_fitted_model_uses_its_own_fit_error(paper) -> None:
    import dataclasses

    fitted = dataclasses.replace(
        paper, fit_stats={"rmse_v": 0.02, "capacity_source": "test", "validation": {}}
    )
    assert model_ocv_std_v(fitted) == 0.02
    validated = dataclasses.replace(
        paper,
        fit_stats={"rmse_v": 0.02, "capacity_source": "t", "validation": {"worst_rmse_v": 0.05}},
    )
    assert model_ocv_std_v(validated) == 0.05
    assert model_ocv_std_v(paper) == pytest.approx(0.09)
    assert initial_soc(fitted, 11.4925, 0.0).soc_std < initial_soc(paper, 11.4925, 0.0).soc_std


def test_before_take_off_the_lightest_load_is_used_and_charge_counted(paper) -> None:
    # 10 s on the ground at 1 A, then take-off at 25 A: the SoC at take-off is the one read
    # at 1 A minus the charge drawn since (1 A * 10 s / C_T), not SoC(V + R_i I) at 25 A.
    t = np.arange(0.0, 12.0, 0.5)
    i = np.where(t < 10.0, 1.0, 25.0)
    ocv = float(paper.ocv_of_soc(0.8))
    v = ocv - (0.0416 + 0.0048) * i
    v[t >= 10.0] -= 0.3  # a loaded voltage the model does not explain
    k = int(np.flatnonzero(t >= 10.0)[0])
    r = initial_soc_at(paper, t, v, i, at_index=k)
    at_rest = initial_soc(paper, float(v[0]), 1.0)
    drawn = np.trapezoid(i[: k + 1], t[: k + 1]) / paper.ecm.c_t_f
    assert r.soc == pytest.approx(at_rest.soc - drawn, abs=1e-12)
    assert r.soc_std == at_rest.soc_std
    # NaN samples are skipped; nothing finite is refused.
    v_nan = v.copy()
    v_nan[:k] = np.nan
    assert initial_soc_at(paper, t, v_nan, i, at_index=k).soc < r.soc - 0.05
    with pytest.raises(ValueError, match="no battery sample"):
        initial_soc_at(paper, t, np.full(t.size, np.nan), i, at_index=k)
    with pytest.raises(ValueError, match="finite voltage"):
        initial_soc(paper, -1.0, 0.0)
