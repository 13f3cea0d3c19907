"""The online estimator fed one sample at a time, as a live link would."""

import numpy as np
import pytest

from app.core.online import OnlineEstimator, OnlineSettings, TrailingMean
from app.core.power import moving_average
from app.profiles import load_vehicle

PAPER = load_vehicle("paper-hexarotor")


def test_trailing_mean_is_the_incremental_moving_average_eq15():
    x = np.random.default_rng(0).normal(size=50)
    tm = TrailingMean(7)
    np.testing.assert_allclose([tm.push(v) for v in x], moving_average(x, 7), atol=1e-12)
    with pytest.raises(ValueError):
        TrailingMean(0)


def test_smoothed_error_and_prediction_follow_the_model():
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.8)
    hover = float(PAPER.power_model.power_now_w([0.0], [0.0])[0])
    for k in range(200):  # 20 s of hover drawing 30 W more than subsystem 1 predicts
        state = est.update(
            time_s=0.1 * k, v_v_mps=0.0, v_h_mps=0.0, power_w=hover + 30.0, voltage_v=11.8,
            current_a=(hover + 30.0) / 11.8, thrust=0.55, battery_valid=k % 5 == 0,
        )  # fmt: skip
    assert state.power_now_w == pytest.approx(hover)
    assert state.e_p_smoothed_w == pytest.approx(30.0)
    assert np.all(np.isnan(state.alpha))  # no thrust excursion: Eq. (33) undetermined
    pred = est.predict([0.0, -1.0], [5.0, 0.0], [60.0, 10.0])
    expected = PAPER.power_model.energy_required_j([0.0, -1.0], [5.0, 0.0], [60.0, 10.0], 30.0)
    assert pred.energy_required_j == pytest.approx(expected)
    assert pred.mean_power_ahead_w == pytest.approx(expected / 70.0)
    e_t = PAPER.battery.energy_total_j
    assert pred.soc_final == pytest.approx(est.soc - expected / e_t)  # Eq. (37)
    # No Eq. (33) fit: V_b,min = V_b,s = 9.6 V, and Eq. (35) at P_m gives V_oc,min.
    ecm = PAPER.battery.ecm
    v_oc_min = 9.6 + pred.mean_power_ahead_w / 9.6 * (ecm.r_i_ohm + ecm.r_d_ohm)
    soc_min = max(0.10, float(PAPER.battery.soc_of_ocv(v_oc_min)))
    assert pred.soc_min == pytest.approx(soc_min)  # Eq. (36)
    t_m = (pred.soc_final - pred.soc_min) * e_t / pred.mean_power_ahead_w  # Eq. (39)
    assert pred.flight_time_margin_s == pytest.approx(t_m)
    assert pred.feasible
    hover = float(PAPER.power_model.power_ahead_w([0.0], [0.0], 30.0)[0])
    linear = (pred.soc_final - pred.soc_min) * e_t / hover  # Eq. (39) at hover power
    assert 0.8 * linear < pred.hover_after_s < linear  # the circuit pays R I^2 and a lower V


def test_a_manual_flight_has_no_energy_ahead_and_uses_hover_power():
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.6)
    pred = est.predict([], [], [])
    assert pred.energy_required_j == 0.0
    hover2 = float(PAPER.power_model.power_ahead_w([0.0], [0.0], 0.0)[0])
    assert pred.mean_power_ahead_w == pytest.approx(hover2)
    assert pred.soc_final == pytest.approx(0.6)
    assert pred.hover_after_s > 0


def test_eq33_is_used_once_determined_and_moves_soc_min():
    # The pack sags from 12.2 V while the mean thrust rises: V_b = 14.0 - 4 delta_T.
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.9, settings=OnlineSettings())
    rng = np.random.default_rng(1)
    for k in range(3000):
        delta = 0.45 + 0.1 * k / 3000 + 0.002 * rng.standard_normal()
        est.update(
            time_s=0.1 * k, v_v_mps=0.0, v_h_mps=0.0, power_w=260.0, voltage_v=14.0 - 4.0 * delta,
            current_a=22.0, thrust=delta, battery_valid=True,
        )  # fmt: skip
    np.testing.assert_allclose(est.alpha, [-4.0, 14.0], atol=0.15)
    # V_b,delta(0.78) = 14 - 3.12 = 10.88 V > 9.6 V: the thrust limit now sets SoC_min.
    pred = est.predict([0.0], [0.0], [1.0])
    assert pred.soc_min > 0.10
    with pytest.raises(ValueError):
        OnlineSettings(rls_smoothing_s=-1.0)
