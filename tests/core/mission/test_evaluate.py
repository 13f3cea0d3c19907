"""Mission evaluation: energy known by construction, verdicts, reserve, band, speed."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.core.margin import hover_time_to_limit_s
from app.core.mission.evaluate import (
    BAND_K,
    BAND_SOURCES,
    DEFAULT_RELATIVE_POWER_ERROR,
    DEFAULT_TIME_BAND_REL,
    evaluate_mission,
)
from app.core.mission.flight_model import TIME_ERROR_FLOOR_REL, FlightModel
from app.core.mission.legs import plan_legs
from app.core.mission.model import HomePosition, MissionItem
from app.core.mission.parse import (
    MissionError,
    mission_from_items,
    parse_mission_text,
    read_mission_file,
)
from app.profiles import load_vehicle
from tests.core.mission.helpers import HOME_ALT, HOME_LAT, HOME_LON, offset, wpl

DATA = Path(__file__).resolve().parents[2] / "data" / "missions"
VEHICLE = load_vehicle("paper-hexarotor")

# Paper Table 6, subsystem 2, typed in here so the check does not use the app's model.
C2 = np.array([[-0.0014, 2.0883, -12.6536], [-0.0072, 1.4581, 50.9937]])
M2 = 1.0338
THETA2 = np.array([[-15.6601, -3.4644, 0.9661, 260.9404], [-16.694, -3.3685, 0.684, 277.0185]])


def _power_by_hand(v_v: float, v_h: float, e_p: float = 0.0) -> float:
    x = np.array([v_v, v_h, e_p])
    d = np.linalg.norm(x - C2, axis=1)
    u = 1.0 / np.array([np.sum((d[i] / d) ** (2 / (M2 - 1))) for i in range(2)])  # Eq. (5)
    y = THETA2[:, :3] @ x + THETA2[:, 3]
    return float(np.sum(u * y))  # Eq. (2), memberships sum to one


def test_energy_known_by_construction() -> None:
    """Takeoff to 20 m, 60 s loiter, 200 m north, land: segments worked out on paper."""
    nav = VEHICLE.navigation
    lat, lon = offset(200.0, 0.0)
    m = parse_mission_text(
        wpl(
            [
                (22, 3, 0, 0, 0, 0, 0, 0, 20),
                (19, 3, 60, 0, 0, 0, 0, 0, 20),
                (16, 3, 0, 0, 0, 0, lat, lon, 20),
                (21, 3, 0, 0, 0, 0, 0, 0, 0),
            ]
        ),
        "known.waypoints",
    )
    vt, au, ah, vd, ad, vl = 1.5, 4.0, 3.0, 1.5, 3.0, 0.7
    assert (nav.takeoff_speed_mps, nav.up_accel_mps2, nav.horizontal_accel_mps2) == (vt, au, ah)
    assert (nav.descent_speed_mps, nav.down_accel_mps2, nav.land_speed_mps) == (vd, ad, vl)
    v = 5.0  # hoverSpeed stored? none in WPL: vehicle cruise 5 m/s
    segments = [
        # (v_v, v_h, T): takeoff 20 m
        (-vt / 2, 0.0, vt / au),
        (-vt, 0.0, (20 - vt**2 / au) / vt),
        (-vt / 2, 0.0, vt / au),
        (0.0, 0.0, 60.0),  # loiter
        (0.0, v / 2, v / ah),
        (0.0, v, (200 - v**2 / ah) / v),
        (0.0, v / 2, v / ah),
        # land 20 -> 5 m at descent speed, 5 -> 0 m at land speed
        (vd / 2, 0.0, vd / ad),
        (vd, 0.0, (15 - vd**2 / ad) / vd),
        (vd / 2, 0.0, vd / ad),
        (vl / 2, 0.0, vl / ad),
        (vl, 0.0, (5 - vl**2 / ad) / vl),
        (vl / 2, 0.0, vl / ad),
    ]
    e_hand = sum(_power_by_hand(a, b) * t for a, b, t in segments)  # Eq. (17)
    t_hand = sum(t for *_, t in segments)
    r = evaluate_mission(m, VEHICLE, 1.0)
    assert r.energy_required_j == pytest.approx(e_hand, rel=1e-3)
    assert r.mission_time_s == pytest.approx(t_hand, rel=1e-3)
    assert r.profile.duration_s.size == len(segments)
    # SoC_f, Eq. (37), with E_T = 4 Ah * 11.1 V * 3600 s/h
    assert r.energy_total_j == pytest.approx(4 * 11.1 * 3600)
    assert r.soc_final == pytest.approx(1.0 - e_hand / (4 * 11.1 * 3600), rel=1e-6)
    assert r.mean_power_w == pytest.approx(e_hand / t_hand, rel=1e-3)
    hover = _power_by_hand(0, 0)
    assert r.hover_power_w == pytest.approx(hover, rel=1e-6)
    assert r.extra_hover_time_s == pytest.approx(
        (r.soc_final - r.soc_min) * r.energy_total_j / hover
    )
    # e_p shifts every segment's power (in-flight evaluation)
    r2 = evaluate_mission(m, VEHICLE, 1.0, e_p_w=20.0)
    e2 = sum(_power_by_hand(a, b, 20.0) * t for a, b, t in segments)
    assert r2.energy_required_j == pytest.approx(e2, rel=1e-3)


def test_box_mission_feasible_with_plausible_margin() -> None:
    r = evaluate_mission(
        read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan"), VEHICLE, 1.0
    )
    assert r.feasible and r.reason.startswith("feasible")
    assert 25 < r.mission_time_s < 60
    assert 5e3 < r.energy_required_j < 15e3
    assert r.soc_min == pytest.approx(0.10)  # SoC_s dominates at this power
    # the paper's t_m = (SoC_f - SoC_min) E_T / P_m, Eq. (39), reported beside
    assert r.flight_time_margin_eq39_s == pytest.approx(
        (r.soc_final - r.soc_min) * r.energy_total_j / r.mean_power_w
    )

    # t_m: the hover on the battery circuit from the circuit's SoC at mission end, down to
    # SoC_s (V_b,min = V_b,s without an Eq. (33) fit); several minutes, below Eq. (39). The
    # hover starts with the polarisation the mission left: between none (a rested pack,
    # the longest hover) and more than the hover current's steady state I R_d (shorter).
    def hover(v_d0_v: float) -> float:
        return float(hover_time_to_limit_s(
            battery=VEHICLE.battery, settings=VEHICLE.margin, soc_start=r.soc_final_circuit,
            power_w=r.hover_power_w, v_b_min_v=VEHICLE.margin.v_b_s_v, v_d0_v=v_d0_v,
        ))  # fmt: skip

    over_steady_v = r.hover_power_w / VEHICLE.margin.v_b_s_v * VEHICLE.battery.ecm.r_d_ohm
    assert hover(over_steady_v) < r.flight_time_margin_s < hover(0.0)
    assert 400 < r.flight_time_margin_s < 0.95 * r.flight_time_margin_eq39_s
    # Eq. (37) draws E_R at V_nom: a full pack's terminal voltage is above it (the circuit's
    # SoC at the end is higher), a pack at 40 % below it (lower)
    assert r.soc_final_circuit > r.soc_final
    low = evaluate_mission(read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan"),
                           VEHICLE, 0.4)  # fmt: skip
    assert low.soc_final_circuit < low.soc_final
    lo, hi = r.energy_required_band_j
    assert lo < r.energy_required_j < hi
    # No validation data (power +/- 5 %) and no flight model (time -5 % / +25 %): the
    # two independent parts add in quadrature, each a share of E_R = P_m T.
    assert hi - r.energy_required_j == pytest.approx(
        np.hypot(DEFAULT_RELATIVE_POWER_ERROR, DEFAULT_TIME_BAND_REL[1]) * r.energy_required_j,
        rel=1e-9,
    )
    assert r.energy_required_j - lo == pytest.approx(
        np.hypot(DEFAULT_RELATIVE_POWER_ERROR, DEFAULT_TIME_BAND_REL[0]) * r.energy_required_j,
        rel=1e-9,
    )
    assert r.mission_time_band_s == pytest.approx(
        (0.95 * r.mission_time_s, 1.25 * r.mission_time_s)
    )
    assert not r.flight_model_fitted and "no flight model" in r.flight_model_note
    tlo, thi = r.flight_time_margin_band_s
    assert 0 < tlo < r.flight_time_margin_s < thi
    # the band is the root sum of squares of the sources' moves (no soc0 uncertainty here)
    src = r.flight_time_margin_sources_s
    assert set(src) == set(BAND_SOURCES) and src["soc0"] == (0.0, 0.0)
    assert r.flight_time_margin_s - tlo == pytest.approx(
        np.sqrt(sum(d * d for d, _ in src.values())), rel=1e-9
    )
    assert thi - r.flight_time_margin_s == pytest.approx(
        np.sqrt(sum(u * u for _, u in src.values())), rel=1e-9
    )
    assert src["mission_time"][0] > 0 and src["power"][0] > 0
    assert r.feasible_central and r.to_dict()["flight_time_margin_sources_s"]["power"] == list(
        src["power"]
    )
    assert r.point_of_no_return_index == 6 and bool(np.all(r.waypoints.can_return))
    assert r.waypoints.return_energy_j[-1] == 0.0  # landed at home


@pytest.mark.parametrize(
    ("name", "km"),
    [
        ("qgroundcontrol__PX4SITL-PX4-MultiRotor.plan", 22.0),
        ("qgroundcontrol__100Waypoints.waypoints.txt", 824.4),
    ],
)
def test_long_missions_infeasible(name: str, km: float) -> None:
    r = evaluate_mission(read_mission_file(DATA / name), VEHICLE, 1.0)
    assert not r.feasible and r.reason.startswith("infeasible")
    assert r.horizontal_distance_m / 1000 == pytest.approx(km, rel=3e-3)
    assert r.soc_final < 0 and r.flight_time_margin_s < 0
    # the vehicle can only return from the early part: the point of no return is item 1
    assert r.point_of_no_return_index == 1
    first_bad = int(np.flatnonzero(~r.waypoints.can_return)[0])
    assert first_bad > 0 and r.legs[first_bad].item_index == 2


def test_point_of_no_return_and_reserve() -> None:
    # out 600 m and back: reserve grows with the distance from home
    pts = [offset(100.0 * k, 0.0) for k in range(1, 7)]
    m = parse_mission_text(
        wpl(
            [(22, 3, 0, 0, 0, 0, 0, 0, 20)]
            + [(16, 3, 2, 0, 0, 0, *p, 20) for p in pts]
            + [(20, 3, 0, 0, 0, 0, 0, 0, 0)]
        ),
        "out.waypoints",
    )
    r = evaluate_mission(m, VEHICLE, 1.0)
    wp = r.waypoints
    mid = wp.kind == "waypoint"
    assert np.all(np.diff(wp.return_energy_j[mid]) > 0)
    assert np.all(np.diff(wp.energy_j) >= 0)
    assert r.point_of_no_return_index == r.legs[-1].item_index
    # with little charge, return stops being possible part-way
    low = evaluate_mission(m, VEHICLE, 0.42)
    assert not low.feasible
    k = low.point_of_no_return_leg
    assert k is not None and low.waypoints.can_return[k] and not low.waypoints.can_return[k + 1]
    assert low.point_of_no_return_index == low.legs[k].item_index
    soc_after_return = (
        0.42 - (low.waypoints.energy_j + low.waypoints.return_energy_j) / low.energy_total_j
    )
    np.testing.assert_array_equal(soc_after_return >= low.soc_min, low.waypoints.can_return)


def test_band_from_validation_residuals() -> None:
    pm = replace(
        VEHICLE.power_model,
        validation={"bias_w": 4.0, "residual_std_w": 10.0, "rmse_w": 10.8, "n_samples": 5000},
    )
    vehicle = replace(VEHICLE, power_model=pm)
    r = evaluate_mission(
        read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan"), vehicle, 1.0
    )
    lo, hi = r.energy_required_band_j
    t = r.mission_time_s
    e_lo, e_hi = (f * r.energy_required_j for f in DEFAULT_TIME_BAND_REL)  # no flight model
    assert lo == pytest.approx(r.energy_required_j - np.hypot((4.0 - 1.96 * 10.0) * t, e_lo))
    assert hi == pytest.approx(r.energy_required_j + np.hypot((4.0 + 1.96 * 10.0) * t, e_hi))
    assert "n=5000" in r.band_method


def test_band_uses_the_windowed_mean_error_at_the_mission_time() -> None:
    windows = {"window_s": [10.0, 30.0, 60.0], "rms_w": [6.0, 4.0, 3.0], "max_abs_w": [9, 7, 5]}
    pm = replace(
        VEHICLE.power_model,
        validation={
            "bias_w": 1.0,
            "residual_std_w": 10.0,
            "n_samples": 5000,
            "window_mean_error": windows,
        },
    )
    r = evaluate_mission(
        read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan"),
        replace(VEHICLE, power_model=pm),
        1.0,
    )
    t = r.mission_time_s  # 35 s: between the 30 s and 60 s windows
    r_t = 4.0 + (t - 30.0) / 30.0 * (3.0 - 4.0)
    lo, hi = r.energy_required_band_j
    e_lo, e_hi = (f * r.energy_required_j for f in DEFAULT_TIME_BAND_REL)  # no flight model
    assert lo == pytest.approx(r.energy_required_j - np.hypot((1.0 - 1.96 * r_t) * t, e_lo))
    assert hi == pytest.approx(r.energy_required_j + np.hypot((1.0 + 1.96 * r_t) * t, e_hi))
    assert "RMS of the mean error over 35 s" in r.band_method
    # A window of too few blocks says nothing: with only 3 blocks of 30 s, the 10 s
    # window's RMS is held beyond it.
    few = {**windows, "n_blocks": [40, 3, 1]}
    pm_few = replace(pm, validation={**pm.validation, "window_mean_error": few})
    r_few = evaluate_mission(
        read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan"),
        replace(VEHICLE, power_model=pm_few),
        1.0,
    )
    assert r_few.energy_required_band_j[1] == pytest.approx(
        r.energy_required_j + np.hypot((1.0 + 1.96 * 6.0) * t, e_hi)
    )
    assert "held beyond 10 s" in r_few.band_method


def test_per_waypoint_and_segment_tables_consistent() -> None:
    r = evaluate_mission(read_mission_file(DATA / "ardupilot__copter_mission.txt"), VEHICLE, 1.0)
    assert r.segment_energy_j.sum() == pytest.approx(r.energy_required_j)
    assert r.waypoints.energy_j[-1] == pytest.approx(r.energy_required_j)
    assert r.waypoints.arrival_time_s[-1] == pytest.approx(r.mission_time_s)
    assert r.segment_soc_after[-1] == pytest.approx(r.soc_final)
    assert np.all(np.diff(r.segment_soc_after) < 0)
    d = r.to_dict()
    assert len(d["segments"]) == r.profile.duration_s.size
    assert d["point_of_no_return_index"] == 13
    # the loiter (35 s) is a hold segment at the item's sequence number 4
    holds = r.profile.phase == "hold"
    assert 35.0 in r.profile.duration_s[holds] and 4 in r.profile.item_index[holds]


def test_bad_soc_and_ground_only() -> None:
    m = read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan")
    with pytest.raises(ValueError, match="initial SoC"):
        evaluate_mission(m, VEHICLE, 1.5)
    ground = mission_from_items(
        [MissionItem(1, 20, 3, (0, 0, 0, 0), 0, 0, 0)], HomePosition(HOME_LAT, HOME_LON, HOME_ALT)
    )
    with pytest.raises(MissionError, match="never leaves the ground"):
        evaluate_mission(ground, VEHICLE, 1.0)


def _grid(n: int) -> list[MissionItem]:
    items = [MissionItem(1, 22, 3, (0, 0, 0, 0), 0, 0, 30)]
    for k in range(n):
        north = 50.0 * (k // 2)
        east = 0.0 if k % 4 in (0, 3) else 200.0
        lat, lon = offset(north, east)
        items.append(MissionItem(k + 2, 16, 3, (0, 0, 0, 0), lat, lon, 30))
    items.append(MissionItem(n + 2, 20, 3, (0, 0, 0, 0), 0, 0, 0))
    return items


def test_100_grid_and_10000_waypoints_evaluate_whole() -> None:
    # Speed is measured in bench/bench_evaluate.py; here, that both sizes evaluate to the end.
    grid = read_mission_file(DATA / "qgroundcontrol__100Waypoints.waypoints.txt")
    big = mission_from_items(_grid(10_000), HomePosition(HOME_LAT, HOME_LON, HOME_ALT))
    assert len(big.items) == 10_002
    for m in (grid, big):
        legs = plan_legs(m, VEHICLE.navigation)
        r = evaluate_mission(m, VEHICLE, 1.0, legs=legs)
        again = evaluate_mission(m, VEHICLE, 1.0)
        assert r.energy_required_j == pytest.approx(again.energy_required_j, rel=1e-12)
        assert np.isfinite(r.energy_required_j) and r.energy_required_j > 0
        assert r.profile.duration_s.size >= len(legs)
    # 10,000 waypoints 50 m apart on a 200 m grid: far beyond the paper pack
    assert not evaluate_mission(big, VEHICLE, 1.0).feasible


def test_extra_hover_on_the_battery_circuit_is_below_the_linear_energy_estimate() -> None:
    r = evaluate_mission(
        read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan"), VEHICLE, 1.0
    )
    # The paper pack hovers at 10-11.5 V, below its 11.1 V nominal only near empty, and
    # pays R I^2: the circuit gives less time than (SoC_f - SoC_min) E_T / P_hover.
    assert 0.8 * r.extra_hover_time_s < r.extra_hover_time_direct_s < r.extra_hover_time_s
    assert r.to_dict()["extra_hover_time_direct_s"] == pytest.approx(r.extra_hover_time_direct_s)
    # It starts with the polarisation the mission left (the circuit's V_d at its end, a
    # few tens of mV after a minute at P_m), not from a rested pack, which hovers longer.
    v_d_end = float(r.circuit.v_d_final_v[0])
    assert v_d_end > 0.01

    def hover(v_d0_v: float) -> float:
        return float(hover_time_to_limit_s(
            battery=VEHICLE.battery, settings=VEHICLE.margin, soc_start=r.soc_final,
            power_w=r.hover_power_w, v_b_min_v=VEHICLE.margin.v_b_s_v, v_d0_v=v_d0_v,
        ))  # fmt: skip

    assert r.extra_hover_time_direct_s == pytest.approx(hover(v_d_end), rel=1e-9)
    assert r.extra_hover_time_direct_s < hover(0.0)


def test_go_no_go_is_taken_at_the_pessimistic_edge_of_the_band() -> None:
    box = read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan")
    # Bisect the start charge where the band's pessimistic edge crosses 0: just below it,
    # the central estimate alone says GO (the band has width there), its edge does not.
    lo_s, hi_s = 0.1, 1.0
    for _ in range(40):
        mid = 0.5 * (lo_s + hi_s)
        r = evaluate_mission(box, VEHICLE, mid)
        lo_s, hi_s = (mid, hi_s) if r.flight_time_margin_band_s[0] < 0 else (lo_s, mid)
    r = evaluate_mission(box, VEHICLE, lo_s)
    assert r.flight_time_margin_s > 10.0 and r.feasible_central
    assert r.flight_time_margin_band_s[0] < 0
    assert not r.feasible and "pessimistic edge" in r.reason
    # well above it, GO
    assert evaluate_mission(box, VEHICLE, min(1.0, hi_s + 0.1)).feasible


def test_soc0_uncertainty_widens_the_band_and_only_through_its_source() -> None:
    box = read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan")
    known = evaluate_mission(box, VEHICLE, 0.8)
    unsure = evaluate_mission(box, VEHICLE, 0.8, soc0_std=0.03)
    assert unsure.flight_time_margin_s == pytest.approx(known.flight_time_margin_s)
    down, up = unsure.flight_time_margin_sources_s["soc0"]
    # 1.96 x 0.03 of SoC is about that share of the pack's hover time
    hover_s = VEHICLE.battery.energy_total_j / unsure.hover_power_w
    assert 0.5 * BAND_K * 0.03 * hover_s < down < 1.5 * BAND_K * 0.03 * hover_s
    assert up > 0
    assert unsure.flight_time_margin_band_s[0] < known.flight_time_margin_band_s[0]
    for k in ("power", "mission_time", "battery_voltage"):
        assert unsure.flight_time_margin_sources_s[k] == pytest.approx(
            known.flight_time_margin_sources_s[k]
        )
    with pytest.raises(ValueError, match="soc0_std"):
        evaluate_mission(box, VEHICLE, 0.8, soc0_std=-0.1)


def test_time_band_from_the_flight_models_errors_split_by_sign() -> None:
    # Five training flights, all flown shorter than predicted (e = (flown - pred) / flown
    # < 0): nothing says a flight runs longer, so the long side is the model's floor.
    errs = [-0.05, -0.2, -0.04, -0.1, -0.03]
    fm = FlightModel(
        time_error_rel=float(np.sqrt(np.mean(np.square(errs)))),
        residuals={"flight_time_rel_errors": errs},
        source={"n_flights": 5},
    )
    box = read_mission_file(DATA / "PX4-Autopilot__MC_mission_box.plan")
    r = evaluate_mission(box, replace(VEHICLE, flight_model=fm), 1.0)
    t = r.mission_time_s
    s_short = float(np.sqrt(np.mean(np.square(errs))))
    assert r.mission_time_band_s[1] == pytest.approx(t / (1 - BAND_K * TIME_ERROR_FLOOR_REL))
    assert r.mission_time_band_s[0] == pytest.approx(t / (1 + BAND_K * s_short))
    assert "shorter" in r.flight_model_note
    # a flight flown 10 % longer than predicted widens the long side
    fm_long = replace(fm, residuals={"flight_time_rel_errors": [*errs, 0.1]})
    r_long = evaluate_mission(box, replace(VEHICLE, flight_model=fm_long), 1.0)
    s_long = float(np.sqrt(0.1**2 / 6))
    assert r_long.mission_time_band_s[1] == pytest.approx(t / (1 - BAND_K * s_long))
