"""The replayed online estimator on flights where the right answer is known."""

import dataclasses

import numpy as np
import pytest

from app.core.battery.ekf import EkfNoise
from app.core.power import FuzzySubsystem, PowerModel
from app.core.record import COLUMNS, FlightRecord
from app.core.replay import MissionAhead, ReplaySettings, replay_flight
from app.profiles import load_vehicle
from tests.paper_by_hand import (
    C_D_F,
    C_T_F,
    E_T_J,
    R_D_OHM,
    R_I_OHM,
    soc_after_energy_by_hand,
)

A_VV, A_VH, B = -30.0, 10.0, 200.0  # P = 200 + 10 v_h - 30 v_v, W


def linear_model(offset_w: float = 0.0) -> PowerModel:
    s1 = FuzzySubsystem(np.zeros((1, 2)), 2.0, np.array([[A_VV, A_VH, B + offset_w]]),
                        ("v_v_mps", "v_h_mps"))  # fmt: skip
    s2 = FuzzySubsystem(np.zeros((1, 3)), 2.0, np.array([[A_VV, A_VH, 0.0, B + offset_w]]),
                        ("v_v_mps", "v_h_mps", "e_p_w"))  # fmt: skip
    return PowerModel(s1, s2, maf_window=10, sample_period_s=0.1)


def flight(n: int = 1200, dt: float = 0.1, seq: bool = False) -> FlightRecord:
    t = np.arange(n) * dt
    data = {c: np.full(n, np.nan) for c in COLUMNS}
    data["time_s"] = t
    data["v_h_mps"] = 2.0 + 2.0 * np.sin(t / 10.0) ** 2
    data["v_v_mps"] = 0.5 * np.cos(t / 7.0)
    data["power_w"] = B + A_VH * data["v_h_mps"] + A_VV * data["v_v_mps"]
    data["voltage_v"] = 12.3 - 0.0005 * t
    data["current_a"] = data["power_w"] / data["voltage_v"]
    data["thrust"] = 0.5 + 0.0001 * t
    data["in_air"] = np.ones(n)
    data["armed"] = np.ones(n)
    data["mission_seq"] = np.floor(t / 30.0) + 1 if seq else np.full(n, -1.0)
    valid = {c: np.isfinite(v) for c, v in data.items()}
    return FlightRecord(data, valid, source="synthetic")


def vehicle(offset_w: float = 0.0):
    return dataclasses.replace(load_vehicle("paper-hexarotor"), power_model=linear_model(offset_w))


def test_exact_model_gives_near_zero_error() -> None:
    r = replay_flight(flight(), vehicle())
    assert r.flight_time_s == pytest.approx(119.9)
    assert r.timeline.time_s.size == 12  # every 10 s
    assert r.max_abs_error_s < 0.05
    assert np.all(np.abs(r.timeline.e_p_smoothed_w) < 1e-6)
    assert r.energy_used_j == pytest.approx(np.trapezoid(flight()["power_w"], flight()["time_s"]))


def test_biased_model_error_is_offset_times_remaining_time_over_mean_power() -> None:
    # subsystem 2's constant +20 W over-prediction; subsystem 1 is biased the same way,
    # so e~_p = -20 W but subsystem 2 ignores e_p (zero coefficient): E^_R is 20 W too high
    r = replay_flight(flight(), vehicle(20.0))
    rest = r.flight_time_s - r.timeline.time_s
    expected = -20.0 * rest / r.mean_power_w
    np.testing.assert_allclose(r.timeline.error_s, expected, atol=0.05)
    assert r.max_abs_error_s == pytest.approx(20.0 * r.flight_time_s / r.mean_power_w, abs=0.05)
    assert r.max_abs_error_share == pytest.approx(r.max_abs_error_s / r.flight_time_s)
    assert int(r.histogram_counts.sum()) == r.timeline.time_s.size
    np.testing.assert_allclose(r.timeline.e_p_smoothed_w, -20.0, atol=1e-6)


def test_soc_ekf_tracks_coulomb_counting_and_margin_is_finite() -> None:
    # Algorithm 1 as printed (EkfNoise(): no model error, no adaptive R, no gate), so that
    # the by-hand figures below are the paper's filter; the default robust one is below.
    paper_ekf = ReplaySettings(soc0=0.9, ekf_noise=EkfNoise())
    r = replay_flight(flight(), vehicle(), settings=paper_ekf)
    assert r.soc0 == 0.9
    assert r.traces.soc_cc[-1] < 0.9
    # Eq. (21) by hand: 0.9 - int I dt / C_T (trapezoid), C_T = 14400 F = 4 Ah: 0.743074
    rec = flight()
    t, current = rec["time_s"], rec["current_a"]
    soc_cc_end = 0.9 - np.trapezoid(current, t) / C_T_F
    assert soc_cc_end == pytest.approx(0.743074, abs=1e-6)
    assert r.traces.soc_cc[-1] == pytest.approx(soc_cc_end, rel=1e-12)
    # This fixture's 12.3 V at ~19 A means V_oc = V + (R_i + R_d) I ~ 13.3 V, above the 3S
    # pack's full 12.6 V: the EKF reads it as charge and says so. Table 3's rule 5
    # (1.912 SoC + 10.69) puts 13.25-13.3 V at SoC 1.34-1.37 all flight, while coulomb
    # counting goes 0.90 -> 0.74: a filter that follows the voltage ends 0.60-0.63 away, and
    # one that lags (its gain falls as P shrinks) less; it must be beyond the 0.37 the start
    # alone gives. Measured 0.519. Tracking is checked on a consistent voltage below.
    assert any("EKF SoC left [0, 1]" in w for w in r.warnings)
    assert 0.37 < r.soc_ekf_vs_cc_max_abs < 0.63
    assert np.all(np.isfinite(r.timeline.margin_s))
    assert np.all(np.isfinite(r.timeline.soc_min))
    # Eq. (33) is fitted, but this fixture's V_b = 12.3 - 0.0005 t with delta_T = 0.5 +
    # 0.0001 t is the line V_b = 14.8 - 5 delta_T: at delta_T,max it says 10.90 V (SoC_min
    # 0.80 on a pack at 0.85: a false NO-GO). Eq. (32) at the end (12.24 V, delta_T 0.512)
    # allows at most 12.24 sqrt(0.512 / 0.78) + 0.2 = 10.12 V: the line is refused all flight.
    assert 12.24 * np.sqrt(0.512 / 0.78) + 0.2 < 14.8 - 5.0 * 0.78
    assert np.all(np.isnan(r.timeline.alpha))
    # t_m by hand at the first and the last point: Eqs. (34)-(39) for the paper's figure,
    # and the circuit (E^_R drawn at P_m, then a hover to V_b,min or SoC_s) for t_m.
    tl = r.timeline
    r_ohm = R_I_OHM + R_D_OHM
    battery = vehicle().battery
    for k in (0, tl.time_s.size - 1):
        p_m = tl.mean_power_ahead_w[k]
        v_b_min = 9.6  # Eq. (34) without a fit
        v_oc_min = v_b_min + p_m / v_b_min * r_ohm  # Eq. (35)
        soc_min = max(0.10, float(battery.soc_of_ocv(v_oc_min)))  # Eq. (36)
        soc_f = tl.soc_ekf[k] - tl.energy_predicted_j[k] / E_T_J  # Eq. (37)
        t_m = (soc_f - soc_min) * E_T_J / p_m  # Eq. (39)
        assert tl.soc_min[k] == pytest.approx(soc_min, rel=1e-9)
        assert tl.margin_eq39_s[k] == pytest.approx(t_m, rel=1e-9)
        soc_c = soc_after_energy_by_hand(
            battery.ocv_of_soc, soc_start=min(tl.soc_ekf[k], 1.0),
            energy_j=tl.energy_predicted_j[k], power_w=p_m,
        )  # fmt: skip
        if tl.soc_ekf[k] <= 1.0:  # (above 1 the OCV model extrapolates)
            assert tl.soc_final[k] == pytest.approx(soc_c, abs=2e-4)
    # first point: V_oc,min = 10.83 V, SoC(V_oc,min) = 0.0067, so SoC_s = 0.1 holds; the
    # Eq. (39) margin is the by-hand one above at the filter's SoC there (669.98 s), pinned
    # to 0.01 s so that a change in the filter's first steps is noticed.
    assert tl.soc_min[0] == 0.10 and tl.margin_eq39_s[0] == pytest.approx(669.98, abs=0.01)
    assert np.all(np.isfinite(tl.margin_s))
    # last point: V_b,min = V_b,s: V_oc,min = 9.6 + P_m / 9.6 (R_i + R_d) is below the
    # OCV curve's 10-% point, so SoC_s holds
    assert tl.soc_min[-1] == 0.10
    # The default, model-error-aware filter (robust_noise) takes most of the 0.7 V the paper's
    # 1-RC model cannot explain as model error, not as charge: it stays in [0, 1] and within
    # half the paper filter's distance from coulomb counting (measured 0.234 vs 0.519; 0.096
    # before issue 18, when the Jacobian was the consequent slope, 1.9 V per unit SoC here,
    # instead of the model's own derivative, 2.3-2.7 V: with the steeper, right slope and an
    # SoC given without its doubt (P_0 = 0.3^2) the voltage pulls the SoC up to 0.99).
    robust = replay_flight(flight(), vehicle(), settings=ReplaySettings(soc0=0.9))
    assert 0.0 <= robust.traces.soc_ekf.min() and robust.traces.soc_ekf.max() <= 1.0
    assert robust.soc_ekf_vs_cc_max_abs < 0.5 * r.soc_ekf_vs_cc_max_abs
    assert not any("EKF SoC left [0, 1]" in w for w in robust.warnings)
    np.testing.assert_allclose(robust.traces.soc_cc, r.traces.soc_cc)  # same start, same I


def test_soc_ekf_equals_coulomb_counting_on_a_consistent_noise_free_voltage() -> None:
    # The same flight with the voltage the paper pack gives, worked out here: Eq. (24)
    # with the previous sample's current held (exact RC decay), V_b from Eq. (23).
    rec = flight()
    t, current = rec["time_s"], rec["current_a"]
    tau = R_D_OHM * C_D_F
    soc = np.empty(t.size)
    v_d = np.empty(t.size)
    soc[0], v_d[0] = 0.9, 0.0
    for k in range(1, t.size):  # recursive
        dt, decay = t[k] - t[k - 1], np.exp(-(t[k] - t[k - 1]) / tau)
        soc[k] = soc[k - 1] - dt * current[k - 1] / C_T_F
        v_d[k] = decay * v_d[k - 1] + R_D_OHM * (1 - decay) * current[k - 1]
    battery = vehicle().battery
    data = {c: rec[c].copy() for c in rec.data}
    data["voltage_v"] = np.asarray(battery.ocv_of_soc(soc)) - R_I_OHM * current - v_d
    consistent = FlightRecord(data, {c: np.isfinite(v) for c, v in data.items()}, source="rc")
    r = replay_flight(consistent, vehicle(), settings=ReplaySettings(soc0=0.9))
    assert r.warnings == ()
    # Noise-free and the filter's model is the truth: the innovations vanish and the EKF
    # follows the held-current state. Coulomb counting integrates the same current by
    # trapezoid, so the two differ by exactly dt (I[k] - I[0]) / (2 C_T): at most
    # 0.05 s * 4.16 A / 14400 F = 1.44e-5 here (measured 1.4438e-5).
    half_step = 0.1 * (current - current[0]) / (2 * C_T_F)
    np.testing.assert_allclose(r.traces.soc_ekf - r.traces.soc_cc, half_step, atol=1e-9)
    np.testing.assert_allclose(r.traces.soc_ekf, soc, atol=1e-9)
    assert r.soc_ekf_vs_cc_max_abs == pytest.approx(np.max(np.abs(half_step)), abs=1e-9)
    assert r.soc_ekf_vs_cc_max_abs < 1.5e-5


def test_rls_fit_with_the_wrong_sign_is_not_used() -> None:
    rec = flight()
    rec.data["thrust"] = 0.6 - 0.0001 * rec.data["time_s"]  # falls as the voltage falls
    r = replay_flight(rec, vehicle(), settings=ReplaySettings(soc0=0.9))
    assert np.all(np.isnan(r.timeline.alpha))  # alpha_1 > 0 contradicts Eq. (32)
    np.testing.assert_allclose(r.timeline.soc_min, 0.10)  # V_b,min = V_b,s: SoC_s governs


def test_waypoints_from_mission_sequence_and_mission_profile() -> None:
    rec = flight(seq=True)
    r = replay_flight(rec, vehicle())
    assert r.waypoint_source == "mission_seq changes"
    assert r.timeline.time_s.tolist() == pytest.approx([0.0, 30.0, 60.0, 90.0])
    ahead = MissionAhead(
        v_v_mps=np.zeros(4), v_h_mps=np.full(4, 3.0), duration_s=np.full(4, 30.0),
        item_index=np.arange(1, 5),
    )  # fmt: skip
    m = replay_flight(rec, vehicle(), mission=ahead)
    np.testing.assert_allclose(m.timeline.energy_predicted_j, 230.0 * 30.0 * np.arange(4, 0, -1))
    with pytest.raises(ValueError, match="no mission sequence"):
        replay_flight(flight(), vehicle(), mission=ahead)


def test_no_airborne_samples_is_an_error() -> None:
    rec = flight()
    rec.data["in_air"][:] = 0
    with pytest.raises(ValueError, match="no airborne"):
        replay_flight(rec, vehicle())


def test_replay_warns_when_the_battery_model_does_not_fit_the_pack():
    from pathlib import Path

    from app.logs import load_flight_log

    log = Path(__file__).parents[1] / "data" / "logs" / "ardupilot-copter-mechanical_fail.log"
    record = load_flight_log(log)
    paper = load_vehicle("paper-hexarotor")  # a 4S log, the paper's 3S pack
    # Algorithm 1 as printed follows the 15 V as if it were charge, far beyond SoC 1 ...
    r = replay_flight(record, paper, settings=ReplaySettings(ekf_noise=EkfNoise()))
    assert np.nanmax(r.traces.soc_ekf) > 1.05
    assert any("EKF SoC left [0, 1]" in w for w in r.warnings)
    # ... the default filter sees innovations of about 3 V against the 0.09 V it allows for
    # the model's error, says so, and falls back to coulomb counting from its start.
    robust = replay_flight(record, paper)
    assert any("far from what the profile's battery model predicts" in w for w in robust.warnings)
    assert np.nanmax(robust.traces.soc_ekf) <= 1.01
    assert robust.soc_ekf_vs_cc_max_abs < 0.02


def test_a_fitted_battery_that_does_not_fit_is_not_sent_back_to_fit_battery():
    # Issue 18: a profile whose battery was fitted (here: a scaled cell, as `fit-battery
    # --series` writes it) was told to run `fit-battery`, which had been done.
    import dataclasses
    from pathlib import Path

    from app.logs import load_flight_log

    log = Path(__file__).parents[1] / "data" / "logs" / "ardupilot-copter-mechanical_fail.log"
    record = load_flight_log(log)
    paper = load_vehicle("paper-hexarotor")
    stats = {"rmse_v": 0.03, "cell_fit_stats": {"rmse_v": 0.01, "capacity_source": "test"}}
    fitted = dataclasses.replace(paper, battery=dataclasses.replace(paper.battery, fit_stats=stats))
    r = replay_flight(record, fitted)
    mismatch = [w for w in r.warnings if "far from what the profile's battery model" in w]
    assert mismatch and all("was fitted to a test" in w for w in mismatch)
    assert not any("fit this pack with" in w for w in r.warnings)
