"""The replayed online estimator on flights where the right answer is known."""

import dataclasses

import numpy as np
import pytest

from app.core.estimator import MissionAhead, ReplaySettings, replay_flight
from app.core.power import FuzzySubsystem, PowerModel
from app.core.record import COLUMNS, FlightRecord
from app.profiles import load_vehicle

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
    r = replay_flight(flight(), vehicle(), settings=ReplaySettings(soc0=0.9))
    assert r.soc0 == 0.9
    assert r.traces.soc_cc[-1] < 0.9
    assert np.all(np.isfinite(r.timeline.margin_s))
    assert np.all(np.isfinite(r.timeline.soc_min))
    # Eq. (33) is used once two smoothing windows (2 x 30 s) have passed and it is
    # determined: V_b = 12.3 - 0.0005 t and delta_T = 0.5 + 0.0001 t give
    # alpha_1 = -5 V and alpha_2 = 12.3 + 5 * 0.5 = 14.8 V exactly.
    late = r.timeline.time_s >= 60.0
    assert np.all(np.isnan(r.timeline.alpha[~late]))
    used = np.isfinite(r.timeline.alpha[:, 0])
    assert used[-1]  # by the end of the 120 s flight the line is determined
    np.testing.assert_allclose(r.timeline.alpha[used], [[-5.0, 14.8]] * int(used.sum()), atol=0.1)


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


def test_replay_warns_when_the_ekf_soc_leaves_zero_to_one():
    from pathlib import Path

    from app.logs import load_flight_log

    log = Path(__file__).parents[1] / "data" / "logs" / "ardupilot-copter-mechanical_fail.log"
    r = replay_flight(load_flight_log(log), load_vehicle("paper-hexarotor"))  # a 4S log, 3S pack
    assert np.nanmax(r.traces.soc_ekf) > 1.05
    assert any("EKF SoC left [0, 1]" in w for w in r.warnings)
