"""The online estimator fed one sample at a time, as a live link would."""

import numpy as np
import pytest

from app.core.battery.ekf import EkfNoise
from app.core.online import OnlineEstimator, OnlineSettings, TrailingMean
from app.core.power import moving_average
from app.profiles import load_vehicle
from tests.paper_by_hand import (
    R_D_OHM,
    R_I_OHM,
    hover_time_by_hand,
    power_ahead_by_hand,
    power_now_by_hand,
    soc_after_energy_by_hand,
)

PAPER = load_vehicle("paper-hexarotor")


def test_trailing_mean_is_the_incremental_moving_average_eq15():
    x = np.random.default_rng(0).normal(size=500)
    # samples every 0.1 s over a window of 7 samples: Eq. (15) with j = 7, to rounding
    tm = TrailingMean(0.7)
    got = [tm.push(0.1 * k, v) for k, v in enumerate(x)]
    np.testing.assert_allclose(got, moving_average(x, 7), atol=1e-12)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            TrailingMean(bad)
    with pytest.raises(ValueError, match="time went back"):
        tm.push(1.0, 0.0)


def test_trailing_mean_window_is_in_seconds_whatever_the_rate():
    tm = TrailingMean(1.0)
    for k in range(10):  # 10 Hz for 1 s, then 2 Hz: the window keeps 1 s of samples
        tm.push(0.1 * k, 0.0)
    for k in range(1, 5):
        mean = tm.push(0.9 + 0.5 * k, 1.0)
    assert len(tm) == 2 and mean == 1.0
    # a gap longer than the window leaves only what came after it
    assert tm.push(10.0, 5.0) == 5.0 and len(tm) == 1


def test_smoothed_error_and_prediction_follow_the_model():
    # The paper's EKF noise (Algorithm 1 as printed): this test is about the prediction, and
    # its constant 11.8 V is no pack's voltage; the robust filter is tested in test_soc_init.
    paper_ekf = OnlineSettings(ekf_noise=EkfNoise())
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.8, settings=paper_ekf)
    # Table 5 at rest by hand (Eq. (5) with m = 1.4628, Eq. (2)): 258.4611 W
    hover = power_now_by_hand(0.0, 0.0)
    assert hover == pytest.approx(258.461103, abs=1e-6)
    for k in range(200):  # 20 s of hover drawing 30 W more than subsystem 1 predicts
        state = est.update(
            time_s=0.1 * k, v_v_mps=0.0, v_h_mps=0.0, power_w=hover + 30.0, voltage_v=11.8,
            current_a=(hover + 30.0) / 11.8, thrust=0.55, battery_valid=k % 5 == 0,
        )  # fmt: skip
    assert state.power_now_w == pytest.approx(hover, rel=1e-12)
    assert state.e_p_smoothed_w == pytest.approx(30.0)
    assert np.all(np.isnan(state.alpha))  # no thrust excursion: Eq. (33) undetermined
    pred = est.predict([0.0, -1.0], [5.0, 0.0], [60.0, 10.0])
    # Eq. (17) with Table 6 by hand at e_p = 30 W: 60 s * 280.6960 W + 10 s * 314.2325 W
    expected = 60.0 * power_ahead_by_hand(0.0, 5.0, 30.0) + 10.0 * power_ahead_by_hand(
        -1.0, 0.0, 30.0
    )
    assert expected == pytest.approx(19984.085, abs=1e-3)
    assert pred.energy_required_j == pytest.approx(expected, rel=1e-9)
    assert pred.mean_power_ahead_w == pytest.approx(expected / 70.0)
    e_t = PAPER.battery.energy_total_j
    assert pred.soc_final_eq37 == pytest.approx(est.soc - expected / e_t)  # Eq. (37)
    # No Eq. (33) fit: V_b,min = V_b,s = 9.6 V, and Eq. (35) at P_m gives V_oc,min.
    ecm = PAPER.battery.ecm
    v_oc_min = 9.6 + pred.mean_power_ahead_w / 9.6 * (ecm.r_i_ohm + ecm.r_d_ohm)
    soc_min = max(0.10, float(PAPER.battery.soc_of_ocv(v_oc_min)))
    assert pred.soc_min == pytest.approx(soc_min)  # Eq. (36)
    t_m39 = (pred.soc_final_eq37 - pred.soc_min) * e_t / pred.mean_power_ahead_w  # Eq. (39)
    assert pred.flight_time_margin_eq39_s == pytest.approx(t_m39)
    # t_m on the circuit (as evaluate): E^_R drawn at P_m (energy per SoC C_T V_b, not
    # Eq. (38)'s C_T V_nom), then a hover at Table 6's 297.5385 W (e_p = 30 W) from there
    # down to V_b = 9.6 V or SoC_s = 0.1. (This filter reads 11.8 V as SoC 1.12, so V_b is
    # above V_nom here and SoC_f above Eq. (37)'s.)
    soc_f = soc_after_energy_by_hand(
        PAPER.battery.ocv_of_soc, soc_start=est.soc, energy_j=expected,
        power_w=pred.mean_power_ahead_w,
    )  # fmt: skip
    assert pred.soc_final == pytest.approx(soc_f, abs=2e-4)  # the app's 400-point grid
    hover = power_ahead_by_hand(0.0, 0.0, 30.0)
    assert pred.hover_power_w == pytest.approx(hover, rel=1e-9)
    by_hand = hover_time_by_hand(
        PAPER.battery.ocv_of_soc, soc_start=soc_f, power_w=hover, v_b_min_v=9.6, soc_s=0.10
    )
    assert pred.feasible
    assert pred.hover_after_s == pytest.approx(by_hand, rel=0.005)
    assert pred.flight_time_margin_s == pred.hover_after_s


def test_subsystem_2_is_given_the_persistent_error_not_the_last_manoeuvre():
    # e_p ahead (OnlineSettings.e_p_ahead_s, 30 s) beside Eq. (15)'s 5 s e~_p: a 5 s burst
    # of +120 W (a climb out of a waypoint) moves the first fully and the second by its
    # share of the window; an offset that persists (a failing rotor) is taken whole by both.
    hover = power_now_by_hand(0.0, 0.0)
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.8)
    window = PAPER.power_model.maf_window * PAPER.power_model.sample_period_s
    assert window == pytest.approx(5.0)

    def fly(t0_s: float, seconds: float, extra_w: float):
        for k in range(round(seconds / 0.1)):
            state = est.update(
                time_s=t0_s + 0.1 * k, v_v_mps=0.0, v_h_mps=0.0, power_w=hover + extra_w,
                voltage_v=11.8, current_a=(hover + extra_w) / 11.8, thrust=0.55,
                battery_valid=k % 5 == 0,
            )  # fmt: skip
        return state

    fly(0.0, 60.0, 0.0)
    burst = fly(60.0, 5.0, 120.0)
    assert burst.e_p_smoothed_w == pytest.approx(120.0, rel=0.03)
    assert burst.e_p_ahead_w == pytest.approx(120.0 * 5.0 / 30.0, rel=0.05)
    # and the prediction ahead takes e_p ahead (Eq. (16) at 20 W, not 120 W)
    pred = est.predict([0.0], [5.0], [60.0])
    assert pred.energy_required_j == pytest.approx(
        60.0 * power_ahead_by_hand(0.0, 5.0, est.e_p_ahead_w), rel=1e-9
    )
    persistent = fly(65.0, 40.0, 50.0)
    assert persistent.e_p_smoothed_w == pytest.approx(50.0, rel=1e-6)
    assert persistent.e_p_ahead_w == pytest.approx(50.0, rel=1e-6)
    with pytest.raises(ValueError, match="e_p_ahead_s"):
        OnlineSettings(e_p_ahead_s=-1.0)


def test_a_manual_flight_has_no_energy_ahead_and_uses_hover_power():
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.6)
    pred = est.predict([], [], [])
    assert pred.energy_required_j == 0.0
    hover2 = power_ahead_by_hand(0.0, 0.0, 0.0)  # Table 6 at rest, e_p = 0: 260.9404 W
    assert pred.mean_power_ahead_w == pytest.approx(hover2, rel=1e-12)
    assert pred.soc_final == pytest.approx(0.6)
    assert pred.hover_after_s > 0
    # measured 276.411 s, by hand on a 400001-point grid 276.411 s
    by_hand = hover_time_by_hand(
        PAPER.battery.ocv_of_soc, soc_start=0.6, power_w=hover2, v_b_min_v=9.6, soc_s=0.10
    )
    assert pred.hover_after_s == pytest.approx(by_hand, rel=0.005)


def test_eq33_is_used_once_determined_and_moves_soc_min():
    # A heavy vehicle at a constant flight condition: Eq. (32) with delta_T the duty,
    # delta_T V_b = V_m = 7.93 V, as the pack falls from 12.2 V to 10.7 V in 300 s.
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.9, settings=OnlineSettings())
    rng = np.random.default_rng(1)
    v_m = 7.93
    for k in range(3000):
        volt = 12.2 - 1.5 * k / 3000
        est.update(
            time_s=0.1 * k, v_v_mps=0.0, v_h_mps=0.0, power_w=260.0, voltage_v=volt,
            current_a=22.0, thrust=v_m / volt + 0.002 * rng.standard_normal(),
            battery_valid=True,
        )  # fmt: skip
    assert np.all(np.isfinite(est.alpha)) and est.alpha[0] < 0
    # The fit is a secant of the convex curve delta_T = V_m / V_b (its forgetting keeps
    # e^-2 of the weight of the flight's start): at delta_T,max = 0.78 it meets V_b below
    # the curve itself, 7.93 / 0.78 = 10.167 V, near the secant over the whole flight,
    # 10.7 - (1.5 / (7.93 / 10.7 - 7.93 / 12.2)) (0.78 - 7.93 / 10.7) = 10.060 V; the
    # 30 s smoothing lags the points by 15 s (measured 10.045 V).
    v_b_delta = est.alpha[0] * 0.78 + est.alpha[1]
    assert 10.0 <= v_b_delta <= 10.167
    # V_b,delta(0.78) > 9.6 V: the thrust limit now sets SoC_min, by Eqs. (35)-(36).
    pred = est.predict([0.0], [0.0], [1.0])
    p_m = power_ahead_by_hand(0.0, 0.0, 260.0 - power_now_by_hand(0.0, 0.0))
    assert pred.mean_power_ahead_w == pytest.approx(p_m, rel=1e-9)
    v_oc_min = v_b_delta + p_m / v_b_delta * (R_I_OHM + R_D_OHM)
    soc_min = max(0.10, float(PAPER.battery.soc_of_ocv(v_oc_min)))
    assert soc_min > 0.10
    assert pred.soc_min == pytest.approx(soc_min, abs=1e-9)


def test_eq33_refuses_a_load_sag_line_that_eq32_does_not_allow():
    # V_b = 14.0 - 4 delta_T: the sag of a manoeuvre (R_i I), not a discharge. At
    # delta_T = 0.55 and 11.8 V, Eq. (32) allows at most 11.8 sqrt(0.55 / 0.78) = 9.91 V
    # at delta_T,max; the line says 10.88 V (SoC_min 0.81 on a 0.9 pack: a false NO-GO).
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.9, settings=OnlineSettings())
    rng = np.random.default_rng(1)
    for k in range(3000):
        delta = 0.45 + 0.1 * k / 3000 + 0.002 * rng.standard_normal()
        est.update(
            time_s=0.1 * k, v_v_mps=0.0, v_h_mps=0.0, power_w=260.0, voltage_v=14.0 - 4.0 * delta,
            current_a=22.0, thrust=delta, battery_valid=True,
        )  # fmt: skip
    np.testing.assert_allclose(est._rls.theta, [-4.0, 14.0], atol=1e-3)  # the fit is right...
    assert np.all(np.isnan(est.alpha))  # ...and not used: V_b,min = V_b,s
    assert est.predict([0.0], [0.0], [1.0]).soc_min == pytest.approx(0.10)
    with pytest.raises(ValueError):
        OnlineSettings(rls_smoothing_s=-1.0)


def test_non_finite_samples_are_refused_instead_of_poisoning_the_average():
    est = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=0.8)
    ok = dict(time_s=0.0, v_v_mps=0.0, v_h_mps=0.0, power_w=260.0, voltage_v=11.8,
              current_a=22.0, thrust=0.5, battery_valid=True)  # fmt: skip
    est.update(**ok)
    with pytest.raises(ValueError, match="power_w must be finite"):
        est.update(**{**ok, "time_s": 0.1, "power_w": float("nan")})
    with pytest.raises(ValueError, match="finite V and I"):
        est.update(**{**ok, "time_s": 0.1, "voltage_v": float("nan")})
    state = est.update(**{**ok, "time_s": 0.2})
    assert np.isfinite(state.e_p_smoothed_w)  # the refused samples left no trace
    with pytest.raises(ValueError, match="finite"):
        TrailingMean(3.0).push(0.0, float("nan"))
