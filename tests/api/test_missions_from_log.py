"""``POST /api/missions/from-log``: a recorded flight's route stored as a mission
(shared DJI Matrice 100 flights, tests/m100.py)."""

from __future__ import annotations

import json

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from tests.api.helpers import assert_error, nothing_stored
from tests.m100 import m100_file


def test_from_log_stores_the_route_and_it_evaluates(
    client: TestClient, builtin_vehicle_id: int
) -> None:
    raw = m100_file(10).read_bytes()
    r = client.post("/api/missions/from-log", files={"file": ("10.csv.gz", raw)},
                    data={"speed_mps": "6"})  # fmt: skip
    assert r.status_code == 201, r.text
    mission = r.json()
    assert mission["filename"] == "10-route.plan" and mission["file_format"] == "qgc-plan"
    plan = json.loads(client.get(f"/api/missions/{mission['id']}/file").content)
    commands = [it["command"] for it in plan["mission"]["items"]]
    assert commands[1] == 22 and commands[-1] == 21 and commands.count(16) >= 3
    ev = client.post(f"/api/missions/{mission['id']}/evaluations",
                     json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0})  # fmt: skip
    assert ev.status_code == 201, ev.text
    assert ev.json()["mission_time_s"] > 100  # the flight lasted 122 s airborne


def test_from_log_refuses_a_ground_run_and_stores_nothing(
    client: TestClient, db_session: Session
) -> None:
    raw = m100_file(219).read_bytes()
    with nothing_stored(db_session):
        assert_error(
            client.post("/api/missions/from-log", files={"file": ("219.csv.gz", raw)}),
            422, "219.csv.gz", "no airborne samples",
        )  # fmt: skip
        assert_error(
            client.post("/api/missions/from-log", files={"file": ("10.csv.gz", b"nope")}),
            422, "10.csv.gz",
        )  # fmt: skip
        assert_error(
            client.post("/api/missions/from-log", files={"file": ("a.csv.gz", raw)},
                        data={"tolerance_m": "-1"}),
            422, "tolerance_m",
        )  # fmt: skip
