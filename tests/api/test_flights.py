"""Issue 20's predicted against flown and issue 18's replayable export, through the API:
``GET /api/flights/{id}/record.csv``, ``/report``, ``GET /api/vehicles/{id}/calibration``
and ``POST /api/vehicles/{id}/history`` (the shared M100 flights, tests/m100.py).

The flights are the project's simulator flying a mission through the live estimator and
the recorder's rows (tests/flight_record.py), with the repeated last instant a stopped
simulator clock gives.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from app.api.settings import Settings
from app.core.mission.parse import read_mission_file
from app.db import repositories as repo
from app.logs.csv_record import read_record_csv
from app.vehicles.estimate import LiveEstimator
from app.vehicles.session import record_samples
from tests.api.helpers import MISSIONS, assert_error, nothing_stored
from tests.flight_record import REPEATS, fly_and_record
from tests.live_replay import KEYS
from tests.m100 import m100_file

PLAN = MISSIONS / "MAVSDK__qgroundcontrol_sample.plan"
OPERATOR, VIEWER = "op-token-flights", "viewer-token-flights"


@pytest.fixture
def evaluated(client: TestClient, builtin_vehicle_id: int) -> dict:
    m = client.post("/api/missions", files={"file": (PLAN.name, PLAN.read_bytes())})
    assert m.status_code == 201, m.text
    ev = client.post(
        f"/api/missions/{m.json()['id']}/evaluations",
        json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0},
    )
    assert ev.status_code == 201, ev.text
    return ev.json()


@pytest.fixture
def flight(
    db_sessions: sessionmaker[Session], db_session: Session, builtin_vehicle_id: int
) -> tuple[int, list[dict]]:
    vehicle = repo.vehicle_profile(repo.get_vehicle(db_session, vehicle_id=builtin_vehicle_id))
    return fly_and_record(
        db_sessions, vehicle, read_mission_file(PLAN), vehicle_id=builtin_vehicle_id
    )


def test_the_export_replays_to_the_recorded_estimates(
    client: TestClient, db_session: Session, builtin_vehicle_id: int, flight, tmp_path
) -> None:
    fid, estimates = flight
    r = client.get(f"/api/flights/{fid}/record.csv")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/csv")
    assert f'filename="flight-{fid}.csv"' in r.headers["content-disposition"]
    path = tmp_path / "f.csv"
    path.write_bytes(r.content)
    record = read_record_csv(path)  # strictly increasing time: the repeats are folded
    meta = record.metadata
    assert meta["samples_repeated_time"] == REPEATS
    assert meta["autopilot"] == "PX4" and meta["mission"]["items"]
    n = meta["samples_recorded"]
    assert len(record) == n - REPEATS
    assert int(record["sample_k"][-1]) == n - 1  # the last of the stopped instant is kept
    vehicle = repo.vehicle_profile(repo.get_vehicle(db_session, vehicle_id=builtin_vehicle_id))
    est = LiveEstimator(vehicle)
    samples = record_samples(record)
    by_k = {m["sample_index"]: m for m in estimates}
    mission = read_mission_file(PLAN)
    checked = 0
    for j, s in enumerate(samples[: n - REPEATS - 1]):  # sample for sample before the repeats
        if j == 3:
            est.set_mission(mission, len(mission.items))
        est.feed(s)
        if j in by_k:
            mine, live = est.estimate(), by_k[j]
            for key in KEYS:
                a, b = live[key], mine[key]
                assert (a is None) == (b is None), (j, key, a, b)
                if a is not None:
                    assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), (j, key, a, b)
            checked += 1
    assert checked >= 10
    assert est.soc0 == meta["soc0"]


def test_the_export_of_a_flight_without_samples_or_unknown_is_an_error(
    client: TestClient, db_sessions: sessionmaker[Session], builtin_vehicle_id: int
) -> None:
    from app.live.recorder import FlightStore

    empty = FlightStore(db_sessions).create(vehicle_id=builtin_vehicle_id, vehicle_name="x",
                                            source="t")  # fmt: skip
    assert_error(client.get(f"/api/flights/{empty}/record.csv"), 422, f"flight {empty}",
                 "no recorded samples")  # fmt: skip
    assert_error(client.get("/api/flights/99999999/record.csv"), 404, "flight 99999999")
    assert_error(client.get("/api/flights/99999999/report"), 404, "flight 99999999")
    assert_error(client.get("/api/flights/0/report"), 422)


def test_an_evaluation_made_after_the_take_off_is_not_the_one_flown(
    client: TestClient, flight, evaluated: dict, builtin_vehicle_id: int
) -> None:
    fid, _ = flight
    # connected without an evaluation_id; the evaluation came after the flight started
    r = client.get(f"/api/flights/{fid}/report")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["evaluation"] is None and body["comparison"] is None
    assert any("evaluation_id" in n for n in body["notes"])
    assert body["flown"]["flight_time_s"] > 60


def test_the_latest_evaluation_of_the_flown_mission_is_matched(
    client: TestClient, evaluated: dict, db_sessions, db_session: Session,
    builtin_vehicle_id: int,
) -> None:  # fmt: skip
    vehicle = repo.vehicle_profile(repo.get_vehicle(db_session, vehicle_id=builtin_vehicle_id))
    fid, estimates = fly_and_record(
        db_sessions, vehicle, read_mission_file(PLAN), vehicle_id=builtin_vehicle_id
    )
    body = client.get(f"/api/flights/{fid}/report").json()
    assert body["evaluation"]["id"] == evaluated["id"]
    assert body["evaluation"]["matched"].startswith("the vehicle's latest evaluation")
    mission = client.get(f"/api/missions/{evaluated['mission_id']}").json()
    assert body["evaluation"]["mission"] == mission["name"]  # names, not ids
    pred, flown, comp = body["predicted"], body["flown"], body["comparison"]
    assert pred["flight_time_margin_s"] == evaluated["flight_time_margin_s"]
    assert pred["flight_time_margin_band_s"] == evaluated["flight_time_margin_band_s"]
    # energy from V*I over the airborne samples, by hand
    fl = client.get(f"/api/flights/{fid}").json()
    s = fl["samples"]
    air = [x["k"] for x in s if x["in_air"]]
    lo, hi = air[0], air[-1]
    ok = [x for x in s if x["battery_valid"]]
    e = 0.0
    for a, b in itertools.pairwise(ok):
        if s[lo]["time_s"] <= a["time_s"] and b["time_s"] <= s[hi]["time_s"]:
            e += (
                0.5
                * (a["voltage_v"] * a["current_a"] + b["voltage_v"] * b["current_a"])
                * (b["time_s"] - a["time_s"])
            )
    assert flown["energy_j"] == pytest.approx(e, rel=1e-9)
    assert flown["flight_time_s"] == pytest.approx(s[hi]["time_s"] - s[lo]["time_s"])
    assert 0 < flown["soc_landing"] < flown["soc0"] <= 1
    assert flown["margin_left_s"] > 0
    # error = predicted - flown, in % of the flown figure; the side it errs on
    en = comp["energy"]
    assert en["error_j"] == pytest.approx(pred["energy_required_j"] - flown["energy_j"])
    assert en["error_pct"] == pytest.approx(100 * en["error_j"] / flown["energy_j"])
    assert en["side"] == ("optimistic" if en["error_j"] < 0 else "pessimistic")
    mg = comp["margin"]
    assert mg["side"] == ("optimistic" if mg["error_s"] > 0 else "pessimistic")
    lo_b, hi_b = sorted(pred["flight_time_margin_band_s"])
    assert mg["inside_band"] == (lo_b <= flown["margin_left_s"] <= hi_b)
    assert len(body["live"]) == len(estimates)
    assert body["units"]["energy"] == "J"


def test_connect_refuses_an_evaluation_of_another_vehicle_or_none(
    client: TestClient, evaluated: dict, builtin_vehicle_id: int
) -> None:
    other = client.post(
        "/api/vehicles/compose",
        json={"base_vehicle_id": builtin_vehicle_id, "name": "other-hex", "mass_kg": 2.0},
    )
    assert other.status_code == 201, other.text
    oid = other.json()["vehicle"]["id"]
    url = {"url": "udpin://127.0.0.1:14999"}
    assert_error(
        client.post(f"/api/vehicles/{oid}/connect",
                    json={**url, "evaluation_id": evaluated["id"]}),
        422, "evaluation_id", f"vehicle {builtin_vehicle_id}",
    )  # fmt: skip
    assert_error(
        client.post(f"/api/vehicles/{oid}/connect", json={**url, "evaluation_id": 99999999}),
        422, "evaluation_id",
    )  # fmt: skip


@pytest.fixture
def m100_vehicle(client: TestClient, builtin_vehicle_id: int) -> int:
    """The paper's hexarotor rescaled to the M100's pack (6S, TB47D 4.5 Ah) and mass."""
    r = client.post(
        "/api/vehicles/compose",
        json={"base_vehicle_id": builtin_vehicle_id, "name": "m100-like", "cells_series": 6,
              "capacity_ah": 4.5, "mass_kg": 3.4},
    )  # fmt: skip
    assert r.status_code == 201, r.text
    return int(r.json()["vehicle"]["id"])


def test_m100_logs_uploaded_as_history_give_the_calibration(
    client: TestClient, m100_vehicle: int
) -> None:
    # flight: payload (kg) and when, from the data set's parameters.csv
    flights = {108: (0.0, "2019-06-24T22:31"), 10: (0.0, "2019-05-06T16:08"),
               93: (0.5, "2019-06-19T16:45")}  # fmt: skip
    reports = []
    for n, (payload, when) in flights.items():
        raw = m100_file(n).read_bytes()
        r = client.post(f"/api/vehicles/{m100_vehicle}/history",
                        files={"file": (f"{n}.csv.gz", raw)},
                        data={"payload_kg": str(payload), "flown_at": when})  # fmt: skip
        assert r.status_code == 201, r.text
        reports.append(r.json())
    assert [r["payload_kg"] for r in reports] == [0.0, 0.0, 0.5]
    assert reports[2]["predicted"]["energy_required_j"] > 0
    assert all(r["evaluation"]["matched"] == "stored with the log" for r in reports)
    assert all(r["flight"]["state"] == "history" for r in reports)
    cal = client.get(f"/api/vehicles/{m100_vehicle}/calibration")
    assert cal.status_code == 200, cal.text
    body = cal.json()
    assert body["vehicle"] == "m100-like" and body["n_flights"] == 3
    assert body["n_with_prediction"] == 3
    # ordered by the date flown, errors per flight as each upload reported them
    dates = [f["started_at"][:16] for f in body["flights"]]
    assert dates == ["2019-05-06T16:08", "2019-06-19T16:45", "2019-06-24T22:31"]
    by_id = {r["flight"]["id"]: r for r in reports}
    for f in body["flights"]:
        comp = by_id[f["flight_id"]]["comparison"]
        assert f["energy_error_pct"] == pytest.approx(comp["energy"]["error_pct"])
        assert f["time_error_pct"] == pytest.approx(comp["time"]["error_pct"])
        assert math.isfinite(f["energy_error_pct"]) and abs(f["energy_error_pct"]) < 100
    s = body["summary"]["energy"]
    assert s["flights"] == 3 and s["optimistic"] + s["pessimistic"] == 3
    inside = sum(1 for f in body["flights"] if f["energy"]["inside_band"])
    assert s["inside_band"] == inside and s["inside_band_share"] == pytest.approx(inside / 3)
    errs = [f["energy_error_pct"] for f in body["flights"]]
    assert s["mean_abs_error_pct"] == pytest.approx(float(np.mean(np.abs(errs))))
    # the history flight exports as any flight
    csv = client.get(f"/api/flights/{reports[0]['flight']['id']}/record.csv")
    assert csv.status_code == 200 and csv.text.count("\n") > 100


def test_a_bad_log_stores_nothing(
    client: TestClient, m100_vehicle: int, db_session: Session
) -> None:
    with nothing_stored(db_session):
        assert_error(
            client.post(f"/api/vehicles/{m100_vehicle}/history",
                        files={"file": ("219.csv.gz", m100_file(219).read_bytes())}),
            422, "219.csv.gz",
        )  # fmt: skip
        assert_error(
            client.post(f"/api/vehicles/{m100_vehicle}/history",
                        files={"file": ("x.csv", b"nope")}),
            422, "x.csv",
        )  # fmt: skip
        assert_error(
            client.post(f"/api/vehicles/{m100_vehicle}/history",
                        files={"file": ("10.csv.gz", m100_file(10).read_bytes())},
                        data={"payload_kg": "-1"}),
            422, "payload_kg",
        )  # fmt: skip
    assert_error(
        client.post("/api/vehicles/99999999/history",
                    files={"file": ("10.csv.gz", m100_file(10).read_bytes())}),
        404, "vehicle 99999999",
    )  # fmt: skip
    assert_error(client.get("/api/vehicles/99999999/calibration"), 404, "vehicle 99999999")


@pytest.fixture
def secured(app: FastAPI, settings: Settings) -> Iterator[Settings]:
    app.state.settings = settings.model_copy(update={"api_token": OPERATOR, "viewer_token": VIEWER})
    yield app.state.settings
    app.state.settings = settings


def test_reads_need_a_token_and_the_upload_the_operator_s(
    client: TestClient, flight, secured: Settings, builtin_vehicle_id: int
) -> None:
    fid, _ = flight
    reads = [f"/api/flights/{fid}/record.csv", f"/api/flights/{fid}/report",
             f"/api/vehicles/{builtin_vehicle_id}/calibration"]  # fmt: skip
    for path in reads:
        assert client.get(path).status_code == 401, path
        for token in (VIEWER, OPERATOR):
            r = client.get(path, headers={"Authorization": f"Bearer {token}"})
            assert r.status_code == 200, (path, r.text)
    up = client.post(
        f"/api/vehicles/{builtin_vehicle_id}/history",
        files={"file": ("10.csv.gz", b"x")},
        headers={"Authorization": f"Bearer {VIEWER}"},
    )
    assert up.status_code == 403
