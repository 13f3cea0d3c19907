"""EKF of Algorithm 1, Eqs. (24)-(30), driven by a simulated paper battery."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.core.battery.ecm import coulomb_count, simulate_ecm
from app.core.battery.ekf import EkfNoise, SocEkf, run_soc_ekf
from app.core.battery.model import ResistanceScale

DT_S = 0.1
DURATION_S = 300.0


def _flight(paper, rng: np.random.Generator, soc0: float = 0.9):
    """A hover-like current (15-23 A on the 4 Ah, 3S battery) and the measured signals.

    Current sensor: 2 % relative noise plus 50 mA (the paper's Hall sensor is 2 %);
    voltage sensor: 10 mV.
    """
    t = np.arange(0.0, DURATION_S, DT_S)
    i_true = 15 + 5 * np.sin(2 * np.pi * t / 40) + 3 * (np.floor(t / 25) % 2)
    truth = simulate_ecm(paper, t, i_true, soc0)
    i_meas = i_true * (1 + 0.02 * rng.standard_normal(t.size)) + 0.05 * rng.standard_normal(t.size)
    v_meas = truth.voltage_v + 0.01 * rng.standard_normal(t.size)
    return t, i_meas, v_meas, truth


NOISE = EkfNoise(current_std_a=0.05, current_rel_std=0.02, voltage_std_v=0.01)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ekf_converges_from_soc_05_to_true_09(paper, seed) -> None:
    """Measured (seeds 0-2): |error| < 0.016 after 1 s, < 0.003 after 60 s."""
    t, i, v, truth = _flight(paper, np.random.default_rng(seed))
    result = run_soc_ekf(paper, t, i, v, soc0=0.5, noise=NOISE)
    err = np.abs(result.soc - truth.soc)
    assert err[0] > 0.1  # one update from 0.5 does not fix it
    k5 = int(5.0 / DT_S)
    assert np.max(err[k5:]) < 0.03  # within 0.03 after 5 s, and it stays there
    assert np.max(err[int(60.0 / DT_S) :]) < 0.01
    # The filter's own uncertainty shrinks from 0.3 to well below the error bound.
    assert result.soc_std[0] < 0.3
    # ... after the first update, by hand: P00 - (P00 C0)^2 / S, C0 = 1.325 at SoC 0.5
    r = 0.0416**2 * (0.05**2 + (0.02 * i[0]) ** 2) + 0.01**2
    s = 1.325**2 * 0.09 + 1e-4 + r
    assert result.soc_std[0] == pytest.approx(np.sqrt(0.09 - (0.09 * 1.325) ** 2 / s), rel=1e-9)
    assert result.soc_std[-1] < 0.005


def test_one_update_matches_eqs_28_to_30_by_hand(paper) -> None:
    """One measurement update from x_0 = [0.5, 0], P_0 = diag(0.3^2, 0.01^2), no prediction."""
    # Table 3 at SoC 0.5: only rule 3 (core 0.3055-0.5641) fires, V_oc = 1.325 * 0.5 + 10.83
    assert float(paper.ocv_of_soc(0.5)) == pytest.approx(11.4925, abs=1e-12)
    assert float(paper.ocv_of_soc.slope(0.5)) == pytest.approx(1.325, abs=1e-12)
    current, voltage = 20.0, 10.60
    p0 = np.diag([0.09, 1e-4])
    c = np.array([1.325, -1.0])  # Eq. (25): [dV_oc/dSoC, -1]
    # R = R_i^2 sigma_I^2 + sigma_V^2, sigma_I^2 = 0.05^2 + (0.02 * 20)^2 = 0.1625 A^2
    r = 0.0416**2 * 0.1625 + 0.01**2
    assert r == pytest.approx(3.81216e-4, abs=1e-12)
    s = c @ p0 @ c + r  # 1.325^2 * 0.09 + 1e-4 + R = 0.158487466
    assert s == pytest.approx(0.158487466, abs=1e-12)
    k = p0 @ c / s  # Eq. (28)
    innovation = voltage - (11.4925 - 0.0416 * current - 0.0)  # Eq. (23): -0.0605 V
    x_post = np.array([0.5, 0.0]) + k * innovation  # Eq. (29)
    p_post = (np.eye(2) - np.outer(k, c)) @ p0  # Eq. (30)

    ekf = SocEkf(paper, NOISE, soc0=0.5)
    np.testing.assert_array_equal(ekf.covariance, p0)
    state = ekf.update(current, voltage)
    assert state.innovation_v == pytest.approx(-0.0605, abs=1e-12)
    assert state.predicted_voltage_v == pytest.approx(10.6605, abs=1e-12)
    assert state.soc == pytest.approx(x_post[0], abs=1e-12)  # 0.5 - 0.752425 * 0.0605
    assert state.soc == pytest.approx(0.4544783, abs=1e-7)
    assert state.v_d_v == pytest.approx(x_post[1], abs=1e-12)
    np.testing.assert_allclose(state.covariance, p_post, rtol=0, atol=1e-12)
    # SoC std after it: sqrt(0.09 - 0.11925^2 / S) = 0.01653, from 0.3
    assert np.sqrt(state.covariance[0, 0]) == pytest.approx(0.0165308, abs=1e-7)


def test_covariance_stays_symmetric_psd(paper) -> None:
    t, i, v, _ = _flight(paper, np.random.default_rng(7))
    result = run_soc_ekf(paper, t, i, v, soc0=0.5, noise=NOISE)
    cov = result.covariance
    assert cov.shape == (t.size, 2, 2)
    np.testing.assert_array_equal(cov, np.transpose(cov, (0, 2, 1)))
    assert np.linalg.eigvalsh(cov).min() >= -1e-12


def test_ekf_beats_coulomb_counting_from_a_wrong_start(paper) -> None:
    t, i, v, truth = _flight(paper, np.random.default_rng(4))
    ekf = run_soc_ekf(paper, t, i, v, soc0=0.5, noise=NOISE)
    cc = coulomb_count(t, i, 0.5, paper.capacity_ah)
    # Coulomb counting keeps the initial error for ever (Eq. (21) has no feedback) ...
    assert abs(cc[-1] - truth.soc[-1]) == pytest.approx(0.4, abs=0.005)
    # ... the EKF removes it.
    assert abs(ekf.soc[-1] - truth.soc[-1]) < 0.005


def test_innovations_are_white_noise_sized_after_convergence(paper) -> None:
    t, i, v, _ = _flight(paper, np.random.default_rng(5))
    result = run_soc_ekf(paper, t, i, v, soc0=0.5, noise=NOISE)
    k = int(30 / DT_S)
    late = result.innovation_v[k:]
    # Expected spread: the 10 mV sensor plus the current noise seen through R_i (R, ERRATA 4).
    sigma_i2 = 0.05**2 + (0.02 * i[k:]) ** 2
    expected = np.sqrt(0.01**2 + paper.ecm.r_i_ohm**2 * sigma_i2)
    assert abs(late.mean()) < 0.002
    assert 0.9 < np.std(late / expected) < 1.1


def test_step_api_matches_run_and_validates_input(paper) -> None:
    t, i, v, _ = _flight(paper, np.random.default_rng(6))
    n = 50
    batch = run_soc_ekf(paper, t[:n], i[:n], v[:n], soc0=0.6, noise=NOISE, hold="next")
    ekf = SocEkf(paper, NOISE, soc0=0.6)
    state = ekf.update(i[0], v[0])
    for k in range(1, n):
        state = ekf.step(i[k], v[k], t[k] - t[k - 1])
    assert state.soc == pytest.approx(batch.soc[-1], abs=1e-12)
    assert state.covariance.shape == (2, 2)
    assert state.predicted_voltage_v + state.innovation_v == pytest.approx(v[n - 1])
    with pytest.raises(ValueError, match="dt_s"):
        ekf.step(1.0, 11.0, -0.1)
    with pytest.raises(ValueError, match="voltage_std_v"):
        EkfNoise(voltage_std_v=-1.0)
    with pytest.raises(ValueError, match="positive semi-definite"):
        SocEkf(paper, NOISE, 0.5, p0=[[1.0, 2.0], [2.0, 1.0]])


def test_voltage_noise_term_changes_the_gain(paper) -> None:
    """ERRATA 4: the sensor's own voltage noise enters R; larger R gives slower convergence."""
    t, i, v, truth = _flight(paper, np.random.default_rng(8))
    fast = run_soc_ekf(paper, t, i, v, soc0=0.5, noise=NOISE)
    slow = run_soc_ekf(
        paper, t, i, v, soc0=0.5, noise=EkfNoise(voltage_std_v=1.0, current_rel_std=0.02)
    )
    k = int(0.5 / DT_S)
    assert abs(slow.soc[k] - truth.soc[k]) > 2 * abs(fast.soc[k] - truth.soc[k])


def test_one_pass_ocv_and_slope_equal_the_fuzzy_model(paper) -> None:
    """The EKF's scalar OCV evaluation is Eqs. (2)-(3) exactly, outside the supports too."""
    from app.core.battery.ekf import _ocv_and_slope, _rules
    from app.core.battery.ocv import fit_ocv_models

    soc = np.linspace(0.0, 1.0, 201)
    fitted = fit_ocv_models(soc, 3.0 + soc + 0.2 * np.sin(6 * soc)).ocv_of_soc
    for model in (paper.ocv_of_soc, fitted):  # Table 3 literally (ERRATA 1), and a fit
        rules = _rules(model)
        x = np.linspace(-1.5, 2.5, 4001)  # beyond every support: nearest-core fallback
        got = np.array([_ocv_and_slope(rules, float(s)) for s in x])
        np.testing.assert_allclose(got[:, 0], model(x), rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[:, 1], model.slope(x), rtol=0, atol=1e-12)


def test_discretisation_is_cached_per_dt_and_rebuilt_when_dt_changes(paper) -> None:
    from app.core.battery.ecm import discretise

    ekf = SocEkf(paper, NOISE, soc0=0.8)
    ekf.predict(20.0, 0.1)
    first = ekf._discrete
    ekf.predict(20.0, 0.1)
    assert ekf._discrete is first  # constant dt: built once
    ekf.predict(20.0, 0.5)
    assert ekf._discrete is not first and ekf._discrete.dt_s == 0.5
    np.testing.assert_array_equal(ekf._discrete.A, discretise(paper.ecm, 0.5).A)


def test_a_resistance_that_rises_toward_empty_is_followed(paper) -> None:
    # A pack whose resistance triples toward empty, flown from 40 % down to a few per cent:
    # the filter that knows the table tracks the SoC and keeps a symmetric PSD covariance;
    # the same filter with constant resistances reads the extra sag as charge gone.
    scaled = dataclasses.replace(
        paper, resistance_scale=ResistanceScale(soc=(0.0, 0.1, 0.3), factor=(3.0, 1.6, 1.0))
    )
    t = np.arange(0.0, DURATION_S, DT_S)
    i_true = 15 + 5 * np.sin(2 * np.pi * t / 40) + 3 * (np.floor(t / 25) % 2)
    truth = simulate_ecm(scaled, t, i_true, 0.4)
    assert truth.soc[-1] < 0.06
    rng = np.random.default_rng(11)
    i = i_true * (1 + 0.02 * rng.standard_normal(t.size)) + 0.05 * rng.standard_normal(t.size)
    v = truth.voltage_v + 0.01 * rng.standard_normal(t.size)
    knows = run_soc_ekf(scaled, t, i, v, soc0=0.4, noise=NOISE)
    blind = run_soc_ekf(paper, t, i, v, soc0=0.4, noise=NOISE)
    late = truth.soc < 0.12
    err_knows = np.max(np.abs(knows.soc[late] - truth.soc[late]))
    err_blind = np.max(np.abs(blind.soc[late] - truth.soc[late]))
    assert err_knows < 0.02
    assert err_knows < 0.5 * err_blind
    assert np.all(blind.soc[late] < truth.soc[late])  # the blind filter errs low
    cov = knows.covariance
    np.testing.assert_array_equal(cov, np.transpose(cov, (0, 2, 1)))
    assert np.linalg.eigvalsh(cov).min() >= -1e-12
