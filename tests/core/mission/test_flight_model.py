"""The flight model recovers each simulated navigator's behaviour and predicts its time."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from app.core.mission.evaluate import BAND_K, evaluate_mission
from app.core.mission.flight_model import (
    TIME_ERROR_FLOOR_REL,
    FlightLog,
    FlightModel,
    fit_flight_model,
)
from app.core.mission.legs import plan_legs
from app.core.mission.profile import velocity_profile
from app.core.vehicle import NavigationLimits, VehicleProfile
from app.profiles import load_vehicle
from app.sim.navigator_ardupilot import ArduPilotParams, corner_speed_mps
from app.sim.simulator import SimConfig, Simulator
from app.sim.survey import corner_mission
from app.sim.training import training_mission
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings

NAV = NavigationLimits()


def _fly(navigator: str, mission, seed: int) -> tuple[FlightLog, float]:
    """One simulated flight of ``mission`` and its airborne time, s."""
    sim = Simulator(
        mission,
        vehicle=TruthVehicle(),
        nav=NAV,
        wind=WindSettings(mean_kmh=5.0, gust_kmh=10.0),
        rng=np.random.default_rng(seed),
        config=SimConfig(compute_margin=False),
        navigator=navigator,
    )
    res = sim.run()
    assert res.end_reason == "mission_complete"
    air = res.record["time_s"][res.record["in_air"] == 1]
    return FlightLog(res.record, plan_legs(mission, NAV), 1), float(air[-1] - air[0])


def _flights(navigator: str, seeds: range) -> list[tuple[FlightLog, object, float]]:
    out = []
    for seed in seeds:
        mission = corner_mission(np.random.default_rng(100 + seed))
        log, flown = _fly(navigator, mission, seed)
        out.append((log, mission, flown))
    return out


@pytest.fixture(scope="module")
def ardupilot() -> tuple[FlightModel, list[tuple[FlightLog, object, float]]]:
    flights = _flights("ardupilot", range(8))
    return fit_flight_model([f[0] for f in flights[:5]], NAV), flights[5:]


@pytest.fixture(scope="module")
def px4() -> tuple[FlightModel, list[tuple[FlightLog, object, float]]]:
    flights = _flights("px4", range(8))
    return fit_flight_model([f[0] for f in flights[:5]], NAV), flights[5:]


def _first_estimates(fitted: FlightModel) -> FlightModel:
    """The model before refinement, as the fit recorded it in its source."""
    return FlightModel.from_dict(fitted.source["first_estimates"])


def test_recovers_the_ardupilot_navigators_parameters(ardupilot) -> None:
    # Each first estimate is measured on its own; the refinement then trades them for time.
    model = _first_estimates(ardupilot[0])
    par = ArduPilotParams()
    # Rates within 5 % (wind and sensor noise move them a little); speed within 3 %.
    assert model.speed_ratio == pytest.approx(1.0, abs=0.03)
    assert model.takeoff_speed_mps == pytest.approx(par.speed_up_mps, rel=0.05)
    assert model.climb_speed_mps == pytest.approx(par.speed_up_mps, rel=0.05)
    assert model.descent_speed_mps == pytest.approx(par.speed_dn_mps, rel=0.05)
    assert model.land_speed_mps == pytest.approx(par.land_speed_mps, rel=0.05)
    # Corners: the fitted speed at 8 m/s within 20 % of the navigator's own law.
    for deg in (45.0, 60.0, 90.0, 120.0, 150.0):
        fitted = float(model.corner_speed(np.radians([deg]), np.array([8.0]))[0])
        truth = corner_speed_mps(math.radians(deg), 8.0, 8.0, 2.0, par.accel_mps2)
        assert fitted == pytest.approx(truth, rel=0.2), deg
    # S-curves with a 1 m/s^3 jerk: well below WPNAV_ACCEL as an equivalent constant
    assert model.horizontal_accel_mps2 is not None and model.horizontal_accel_mps2 < par.accel_mps2


def test_recovers_the_px4_navigators_rates(px4) -> None:
    model = _first_estimates(px4[0])
    assert model.takeoff_speed_mps == pytest.approx(NAV.takeoff_speed_mps, rel=0.05)
    assert model.climb_speed_mps == pytest.approx(NAV.climb_speed_mps, rel=0.05)
    assert model.descent_speed_mps == pytest.approx(NAV.descent_speed_mps, rel=0.05)
    assert model.land_speed_mps == pytest.approx(NAV.land_speed_mps, rel=0.05)
    assert model.speed_ratio == pytest.approx(1.0, abs=0.03)


@pytest.mark.parametrize("which", ["ardupilot", "px4"])
def test_fitted_model_predicts_held_out_mission_times(which, request) -> None:
    model, held_out = request.getfixturevalue(which)
    err_default, err_fitted = [], []
    for log, _mission, flown in held_out:
        assert log.legs is not None
        err_default.append((velocity_profile(log.legs, NAV).total_time_s - flown) / flown)
        err_fitted.append((velocity_profile(log.legs, NAV, model).total_time_s - flown) / flown)
    d, f = np.abs(err_default), np.abs(err_fitted)
    assert np.max(f) < 0.10  # every held-out flight within 10 % with the fitted model
    if which == "ardupilot":
        # The PX4-like default is 3-18 % short on this navigator; the fit removes most of it.
        assert np.mean(f) < 0.5 * np.mean(d)
        assert np.mean(err_default) < -0.02
    # its claimed time error is its own residuals' RMS, at least the floor
    assert 0.03 <= model.time_error_rel < 0.1


@pytest.mark.parametrize("which", ["ardupilot", "px4"])
def test_refinement_times_held_out_flights_better_than_the_first_estimates(which, request) -> None:
    model, held_out = request.getfixturevalue(which)
    first = _first_estimates(model)
    assert model.source["refined"]["refined"]
    assert model.source["refined"]["rms_s_after"] < model.source["refined"]["rms_s_before"]
    for m in (model, first):  # both inside the bounds the profile validator uses
        assert 0.2 <= m.speed_ratio <= 2.0
    err = {"refined": [], "first": []}
    for log, _mission, flown in held_out:
        assert log.legs is not None
        for name, m in (("refined", model), ("first", first)):
            err[name].append(abs(velocity_profile(log.legs, NAV, m).total_time_s - flown) / flown)
    assert np.mean(err["refined"]) <= np.mean(err["first"])
    assert np.max(err["refined"]) < 0.05


def _vertical_flights(navigator: str, seeds: range) -> list[tuple[FlightLog, float]]:
    """Flights of the vertical training pattern: climbs and descents at DO_CHANGE_SPEED rates."""
    return [
        _fly(
            navigator,
            training_mission(np.random.default_rng(300 + s), "vertical", duration_s=240.0),
            s,
        )
        for s in seeds
    ]


@pytest.mark.parametrize(("navigator", "follows"), [("ardupilot", False), ("px4", True)])
def test_whether_vertical_speed_commands_are_followed_is_seen(navigator, follows) -> None:
    # ArduPilot-like: WPNAV_SPEED_UP/_DN whatever DO_CHANGE_SPEED says; PX4-like follows it.
    flights = _vertical_flights(navigator, range(3))
    model = fit_flight_model([log for log, _ in flights[:2]], NAV)
    assert model.source["vertical_speed_commands_seen"]
    assert model.vertical_speed_commands is follows
    # and the held-out vertical flight is timed within 5 % (assuming the other way: not)
    held_out, flown = flights[2]
    assert held_out.legs is not None
    right = velocity_profile(held_out.legs, NAV, model).total_time_s
    wrong = velocity_profile(
        held_out.legs, NAV, replace(model, vertical_speed_commands=not follows)
    ).total_time_s
    assert abs(right - flown) / flown < 0.05
    assert abs(right - flown) < abs(wrong - flown)


def test_corner_missions_say_nothing_about_vertical_commands(ardupilot, px4) -> None:
    # No DO_CHANGE_SPEED of a vertical rate: not seen (None), and the default (follows) kept.
    for model, _ in (ardupilot, px4):
        assert model.vertical_speed_commands
        assert model.source["vertical_speed_commands_seen"] is False


def test_round_trip_and_profile_section(ardupilot) -> None:
    model, _ = ardupilot
    back = FlightModel.from_dict(model.to_dict())
    assert back.to_dict() == model.to_dict()
    base = load_vehicle("paper-hexarotor")
    assert base.to_dict()["flight_model"] is None  # optional section, null when unset
    v = replace(base, flight_model=model)
    again = VehicleProfile.from_dict(v.to_dict())
    assert again.flight_model is not None
    assert again.flight_model.to_dict() == model.to_dict()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("speed_ratio", 5.0),
        ("climb_speed_mps", -1.0),
        ("waypoint_overhead_s", float("nan")),
        ("jerk_mps3", 0.0),
        ("jerk_mps3", float("inf")),
        ("vertical_speed_commands", "false"),
    ],
)
def test_bounds_are_enforced(field: str, value: object) -> None:
    d = FlightModel().to_dict()
    d[field] = value
    with pytest.raises(ValueError, match=field):
        FlightModel.from_dict(d)


def test_corner_table_must_be_consistent() -> None:
    with pytest.raises(ValueError, match="corner_speed_ratio"):
        FlightModel(corner_angle_deg=(0.0, 90.0), corner_speed_ratio=(1.0, 0.5, 0.0))
    with pytest.raises(ValueError, match="corner_speed_ratio"):
        FlightModel(corner_angle_deg=(0.0, 90.0), corner_speed_ratio=(1.0, 1.5))


def test_no_mission_progress_is_refused(ardupilot) -> None:
    _, held_out = ardupilot
    rec = held_out[0][0].record
    data = dict(rec.data)
    data["mission_seq"] = np.full(len(rec), -1.0)
    blank = replace(rec, data=data)
    with pytest.raises(ValueError, match="no flight with mission progress"):
        fit_flight_model([FlightLog(blank)], NAV)


def test_evaluate_uses_the_model_and_its_band(ardupilot) -> None:
    model, held_out = ardupilot
    _, mission, flown = held_out[1]
    base = load_vehicle("paper-hexarotor")
    plain = evaluate_mission(mission, base, 1.0)
    fitted = evaluate_mission(mission, replace(base, flight_model=model), 1.0)
    assert abs(fitted.mission_time_s - flown) < abs(plain.mission_time_s - flown)
    # the band: the model's per-flight errors e = (flown - predicted) / flown split by
    # sign, each side's RMS at least the floor; flown = predicted / (1 - e)
    errs = np.asarray(model.residuals["flight_time_rel_errors"])
    s_long = max(float(np.sqrt(np.mean(np.maximum(errs, 0) ** 2))), TIME_ERROR_FLOOR_REL)
    s_short = max(float(np.sqrt(np.mean(np.minimum(errs, 0) ** 2))), TIME_ERROR_FLOOR_REL)
    assert s_long**2 + s_short**2 >= model.time_error_rel**2 - 1e-12
    lo, hi = fitted.mission_time_band_s
    assert lo == pytest.approx(fitted.mission_time_s / (1 + BAND_K * s_short))
    assert hi == pytest.approx(fitted.mission_time_s / (1 - BAND_K * s_long))
    assert lo <= flown <= hi
    assert fitted.flight_model_fitted and not plain.flight_model_fitted
    assert fitted.to_dict(segments=False)["flight_model"]["fitted"] is True
