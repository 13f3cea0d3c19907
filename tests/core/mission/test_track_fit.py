"""A flight model learned from tracks alone (no mission progress) recovers a simulated vehicle.

The project's simulator flies random corner missions with the ArduPilot-like navigator, whose
rates, corner law and S-curves are known (:class:`app.sim.navigator_ardupilot.ArduPilotParams`).
The logs' mission progress is erased; the fit reads each route from its own track, as it does
for the DJI Matrice 100's CSVs, and must find the navigator's numbers and time missions it never
saw (planned from their mission files) as well as a fit with mission progress does.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from app.core.mission.flight_model import FlightLog, FlightModel, fit_flight_model
from app.core.mission.from_track import progress_from_track
from app.core.mission.legs import plan_legs
from app.core.mission.profile import velocity_profile
from app.core.mission.track_fit import flight_log_from_track, has_mission_progress
from app.core.record import FlightRecord
from app.core.vehicle import NavigationLimits
from app.sim.navigator_ardupilot import ArduPilotParams, corner_speed_mps
from app.sim.simulator import SimConfig, Simulator
from app.sim.survey import corner_mission
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings

NAV = NavigationLimits(rtl_return_alt_m=5.0)
"""The return flies home at its altitude (a climb to a return altitude at the last corner is
read by RDP on the horizontal track as a slanted leg: not what this test is about)."""
SPEED_MPS = 7.0
CLAIMED_MPS = SPEED_MPS / 0.8
"""The logs are said to be programmed 25 % faster than flown: the fit must find 0.8."""


def _without_progress(record: FlightRecord) -> FlightRecord:
    n = len(record)
    return replace(
        record,
        data={**record.data, "mission_seq": np.full(n, -1.0)},
        valid={**record.valid, "mission_seq": np.zeros(n, dtype=bool)},
    )


def _fly(seed: int) -> tuple[FlightRecord, object, float]:
    mission = corner_mission(np.random.default_rng(200 + seed), n_waypoints=8, speed_mps=SPEED_MPS)
    sim = Simulator(
        mission,
        vehicle=TruthVehicle(),
        nav=NAV,
        wind=WindSettings(mean_kmh=5.0, gust_kmh=10.0),
        rng=np.random.default_rng(seed),
        config=SimConfig(compute_margin=False),
        navigator="ardupilot",
    )
    res = sim.run()
    assert res.end_reason == "mission_complete"
    air = res.record["time_s"][res.record["in_air"] == 1]
    return res.record, mission, float(air[-1] - air[0])


@pytest.fixture(scope="module")
def flown() -> list[tuple[FlightRecord, object, float]]:
    return [_fly(seed) for seed in range(7)]


@pytest.fixture(scope="module")
def from_tracks(flown) -> FlightModel:
    logs = [
        flight_log_from_track(_without_progress(rec), NAV, speed_mps=CLAIMED_MPS)
        for rec, _, _ in flown[:4]
    ]
    return fit_flight_model(logs, NAV)


def test_progress_read_from_the_track_matches_the_autopilots(flown) -> None:
    rec, _, _ = flown[0]
    track = flight_log_from_track(_without_progress(rec), NAV)
    assert not has_mission_progress(_without_progress(rec)) and has_mission_progress(rec)
    seq = track.record["mission_seq"]
    air = rec["in_air"] == 1
    assert np.all(seq[air] >= 0) and np.all(seq[~air] == -1)
    assert np.all(np.diff(seq[air]) >= 0)  # items in order, none skipped back
    # The items of the route read from the track are the turning points the autopilot flew
    # through: each switch lies within a few seconds of one of the autopilot's own switches.
    t = rec["time_s"]
    ours = t[1:][(np.diff(seq) != 0) & air[1:] & air[:-1]]
    truth = t[1:][(np.diff(rec["mission_seq"]) != 0) & air[1:] & air[:-1]]
    assert ours.size >= 8
    assert np.median([np.min(np.abs(truth - x)) for x in ours]) < 3.0


def test_recovers_the_navigators_numbers_from_tracks(from_tracks) -> None:
    model = FlightModel.from_dict(from_tracks.source["first_estimates"])
    par = ArduPilotParams()
    assert model.speed_ratio == pytest.approx(0.8, abs=0.03)
    assert model.takeoff_speed_mps == pytest.approx(par.speed_up_mps, rel=0.08)
    assert model.descent_speed_mps == pytest.approx(par.speed_dn_mps, rel=0.08)
    assert model.land_speed_mps == pytest.approx(par.land_speed_mps, rel=0.1)
    # S-curves with a 1 m/s^3 jerk: an effective constant acceleration below WPNAV_ACCEL
    assert model.horizontal_accel_mps2 is not None
    assert 0.3 < model.horizontal_accel_mps2 < par.accel_mps2
    # Corners: the navigator's own law at the flown speed, within 30 % where it slows
    for deg in (60.0, 90.0, 120.0):
        fitted = float(model.corner_speed(np.radians([deg]), np.array([SPEED_MPS]))[0])
        truth = corner_speed_mps(math.radians(deg), SPEED_MPS, SPEED_MPS, 2.0, par.accel_mps2)
        assert fitted == pytest.approx(truth, rel=0.3, abs=0.5), deg
    # the refinement tunes these for the mission's time (the landing below 5 m and the
    # S-curves are not the profile's): it trades speed for them, within bounds
    assert 0.5 < from_tracks.speed_ratio <= 1.0


def test_model_from_tracks_times_missions_it_never_saw(flown, from_tracks) -> None:
    with_progress = fit_flight_model(
        [FlightLog(rec, plan_legs(mission, NAV), 1) for rec, mission, _ in flown[:4]], NAV
    )
    err_default, err_track, err_progress = [], [], []
    for _, mission, time_s in flown[4:]:
        # planned at the speed the operator would program (the claimed one)
        legs = plan_legs(mission, NAV)
        claimed = tuple(replace(lg, horizontal_speed_mps=CLAIMED_MPS) if lg.horizontal_m > 1.0
                        else lg for lg in legs)  # fmt: skip
        err_default.append(velocity_profile(legs, NAV).total_time_s / time_s - 1)
        err_track.append(velocity_profile(claimed, NAV, from_tracks).total_time_s / time_s - 1)
        err_progress.append(velocity_profile(legs, NAV, with_progress).total_time_s / time_s - 1)
    d, tr, pr = (np.abs(e) for e in (err_default, err_track, err_progress))
    assert np.max(tr) < 0.06, err_track
    assert np.mean(tr) < 0.5 * np.mean(d), (err_track, err_default)
    # a little worse than a fit with the autopilot's own progress (2-5 % against 1 %)
    assert np.mean(tr) < np.mean(pr) + 0.04, (err_track, err_progress)


def test_a_route_from_another_flight_is_refused(flown) -> None:
    rec_a, _, _ = flown[0]
    rec_b, _, _ = flown[1]
    legs_b = flight_log_from_track(_without_progress(rec_b), NAV).legs
    assert legs_b is not None
    with pytest.raises(ValueError, match="the route is not this flight's"):
        progress_from_track(
            rec_a["time_s"], rec_a["lat_deg"], rec_a["lon_deg"], rec_a["alt_m"],
            rec_a["v_h_mps"], rec_a["in_air"] == 1, legs_b,
        )  # fmt: skip
