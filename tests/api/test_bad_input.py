"""Every bad input of issue 8: the status code, an error that says what and where, and
nothing stored (no row added or changed in any table), on SQLite and PostgreSQL."""

from __future__ import annotations

import json
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.api.settings import Settings
from app.db import repositories as repo
from tests.api.helpers import (
    BOX_PLAN,
    DATAFLASH_TEXT,
    HPPC_CSV,
    ULOG,
    WAYPOINTS_100,
    assert_error,
    battery_document,
    json_with,
    nothing_stored,
    power_model_document,
    raw_json,
)

# --- mission files --------------------------------------------------------------------

PLAN = BOX_PLAN.read_text()
BAD_MISSIONS: list[tuple[str, str, bytes]] = [
    ("empty plan", "empty.plan", b""),
    ("whitespace plan", "blank.plan", b"   \n"),
    ("truncated plan", "cut.plan", PLAN[: len(PLAN) // 2].encode()),
    ("plan that is JSON but not a plan", "list.plan", b"[1, 2, 3]"),
    ("truncated waypoints", "cut.waypoints", b"QGC WPL 110\n0\t1\t0\t16\t0"),
    ("waypoints header only", "head.waypoints", b"QGC WPL 110\n"),
    ("random bytes", "noise.plan", bytes(range(256)) * 8),
    ("a ULog uploaded as a mission", "flight.ulg", ULOG.read_bytes()),
    ("a ULog renamed .plan", "flight.plan", ULOG.read_bytes()),
    ("a DataFlash log as a mission", "flight.waypoints", DATAFLASH_TEXT.read_bytes()),
    ("a battery CSV as a mission", "test.plan", HPPC_CSV.read_bytes()[:20000]),
    ("deeply nested JSON", "deep.plan", b"[" * 100_000 + b"]" * 100_000),
    ("NaN latitude", "nan.plan", PLAN.replace("47.397", "NaN", 1).encode()),
]


@pytest.mark.parametrize(
    ("case", "filename", "content"), BAD_MISSIONS, ids=[c[0] for c in BAD_MISSIONS]
)
def test_bad_mission_files_are_422(
    client: TestClient, db_session: Session, case: str, filename: str, content: bytes
) -> None:
    with nothing_stored(db_session):
        response = client.post("/api/missions", files={"file": (filename, content)})
        assert_error(response, 422, filename)


def test_mission_over_the_upload_limit_is_413(
    client: TestClient, db_session: Session, settings: Settings
) -> None:
    big = WAYPOINTS_100.read_bytes() * (settings.upload_limit_bytes // 5000 + 2)
    assert len(big) > settings.upload_limit_bytes
    with nothing_stored(db_session):
        assert_error(client.post("/api/missions", files={"file": ("big.waypoints", big)}), 413)


def test_chunked_body_over_the_limit_is_413(
    client: TestClient, db_session: Session, settings: Settings
) -> None:
    chunk = b"x" * 65536

    def body() -> Any:  # no Content-Length: counted while it arrives
        for _ in range(settings.upload_limit_bytes // len(chunk) + 2):
            yield chunk

    with nothing_stored(db_session):
        response = client.post(
            "/api/batteries", content=body(), headers={"content-type": "application/json"}
        )
        assert_error(response, 413)


def test_mission_upload_without_the_file_field(client: TestClient, db_session: Session) -> None:
    with nothing_stored(db_session):
        response = client.post("/api/missions", files={"mission": ("box.plan", PLAN.encode())})
        assert_error(response, 422, "file")


# --- profile documents ----------------------------------------------------------------


def _battery(**changes: Any) -> dict[str, Any]:
    doc = battery_document()
    doc.update(changes)
    return doc


BAD_BATTERIES: list[tuple[str, dict[str, Any], str]] = [
    ("NaN capacity", json_with(battery_document(), ["capacity_ah"], "NaN"), "NaN"),
    (
        "infinite capacity",
        json_with(battery_document(), ["capacity_ah"], "Infinity"),
        "Infinity",
    ),
    ("negative capacity", {"json": _battery(capacity_ah=-4.0)}, "capacity_ah"),
    ("zero capacity", {"json": _battery(capacity_ah=0)}, "capacity_ah"),
    ("capacity as a string", {"json": _battery(capacity_ah="4 Ah")}, "capacity_ah"),
    ("capacity 1e12 Ah", {"json": _battery(capacity_ah=1e12)}, "capacity_ah"),
    ("2.5 cells in series", {"json": _battery(cells_series=2.5)}, "cells_series"),
    ("unknown field", {"json": _battery(colour="red")}, "colour"),
    ("unknown kind", {"json": _battery(kind="flightmargin.toaster/1")}, "kind"),
    ("a power model as a battery", {"json": power_model_document()}, "power model"),
    (
        "NaN OCV slope",
        json_with(battery_document(), ["ocv_of_soc", "rules", 0, "slope"], "NaN"),
        "NaN",
    ),
    ("empty body", raw_json(""), "body"),
    ("truncated JSON", raw_json(json.dumps(battery_document())[:200]), "body"),
    ("JSON array", {"json": [1, 2]}, "body"),
    ("deeply nested JSON", raw_json("[" * 50_000 + "]" * 50_000), "body"),
]


@pytest.mark.parametrize(
    ("case", "request_kwargs", "where"), BAD_BATTERIES, ids=[c[0] for c in BAD_BATTERIES]
)
def test_bad_battery_documents_are_422(
    client: TestClient, db_session: Session, case: str, request_kwargs: dict[str, Any], where: str
) -> None:
    with nothing_stored(db_session):
        assert_error(client.post("/api/batteries", **request_kwargs), 422, where)


def test_bad_battery_replacement_changes_nothing(client: TestClient, db_session: Session) -> None:
    bid = client.post("/api/batteries", json=battery_document()).json()["id"]
    before = repo.get_battery(db_session, battery_id=bid).document
    with nothing_stored(db_session):
        assert_error(client.put(f"/api/batteries/{bid}", json=_battery(capacity_ah=-1)), 422)
    db_session.expire_all()
    assert repo.get_battery(db_session, battery_id=bid).document == before


def _model_with(path: list[str | int], literal: str) -> dict[str, Any]:
    return json_with(power_model_document(), path, literal)


BAD_MODELS: list[tuple[str, dict[str, Any]]] = [
    ("NaN consequent", _model_with(["subsystem2", "consequents", 0, 0], "NaN")),
    ("infinite consequent", _model_with(["subsystem1", "consequents", 0, 1], "-Infinity")),
    ("unknown field", {"json": {**power_model_document(), "extra": 1}}),
    ("a battery as a power model", {"json": battery_document()}),
    ("truncated", raw_json(json.dumps(power_model_document())[:300])),
    ("empty", raw_json("")),
]


@pytest.mark.parametrize(("case", "request_kwargs"), BAD_MODELS, ids=[c[0] for c in BAD_MODELS])
def test_bad_power_model_documents_are_422(
    client: TestClient, db_session: Session, case: str, request_kwargs: dict[str, Any]
) -> None:
    with nothing_stored(db_session):
        assert_error(client.post("/api/power-models", **request_kwargs), 422, "body")


def test_negative_hover_power_model_is_refused(client: TestClient, db_session: Session) -> None:
    doc = power_model_document()
    doc["subsystem2"]["consequents"] = [
        [*row[:-1], -abs(row[-1]) - 500.0] for row in doc["subsystem2"]["consequents"]
    ]
    with nothing_stored(db_session):
        assert_error(client.post("/api/power-models", json=doc), 422)


# --- vehicles -------------------------------------------------------------------------


def _vehicle_body(db_session: Session, **changes: Any) -> dict[str, Any]:
    hexa = repo.builtin_vehicle(db_session)
    assert hexa is not None
    body: dict[str, Any] = {
        "name": "v",
        "battery_id": hexa.battery_id,
        "power_model_id": hexa.power_model_id,
        "margin": {"delta_t_max": 0.78, "v_b_s_v": 9.6, "soc_s": 0.1},
    }
    body.update(changes)
    return body


BAD_VEHICLES: list[tuple[str, dict[str, Any], str]] = [
    ("missing battery", {"battery_id": 999_999}, "battery_id"),
    ("missing power model", {"power_model_id": 999_999}, "power_model_id"),
    ("unknown field", {"colour": "red"}, "colour"),
    ("mass 0", {"mass_kg": 0}, "mass_kg"),
    ("negative mass", {"mass_kg": -1.5}, "mass_kg"),
    ("no margin section", {"margin": None}, "margin"),
    (
        "unknown margin field",
        {"margin": {"delta_t_max": 0.78, "v_b_s_v": 9.6, "soc_s": 0.1, "x": 1}},
        "x",
    ),
    ("soc_s 1.5", {"margin": {"delta_t_max": 0.78, "v_b_s_v": 9.6, "soc_s": 1.5}}, "soc_s"),
    ("negative cruise speed", {"navigation": {"cruise_speed_mps": -5}}, "cruise_speed_mps"),
    ("MAVLink URL not a URL", {"mavlink_url": "/etc/passwd"}, "mavlink_url"),
    ("empty name", {"name": ""}, "name"),
    (
        "V_b,s above the pack",
        {"margin": {"delta_t_max": 0.78, "v_b_s_v": 13.5, "soc_s": 0.1}},
        "v_b_s",
    ),
]


@pytest.mark.parametrize(
    ("case", "changes", "where"), BAD_VEHICLES, ids=[c[0] for c in BAD_VEHICLES]
)
def test_bad_vehicles_are_422(
    client: TestClient, db_session: Session, case: str, changes: dict[str, Any], where: str
) -> None:
    body = _vehicle_body(db_session, **changes)
    body = {k: v for k, v in body.items() if v is not None}
    with nothing_stored(db_session):
        assert_error(client.post("/api/vehicles", json=body), 422, where)


def test_nan_mass_is_422(client: TestClient, db_session: Session) -> None:
    with nothing_stored(db_session):
        response = client.post(
            "/api/vehicles", **json_with(_vehicle_body(db_session), ["mass_kg"], "NaN")
        )
        assert_error(response, 422, "mass_kg")


@pytest.mark.parametrize(
    ("changes", "where"),
    [
        ({"base_vehicle_id": 999_999}, "base_vehicle_id"),
        ({"battery_id": 999_999}, "battery_id"),
        ({"cells_series": 0}, "cells_series"),
        ({"capacity_ah": -1}, "capacity_ah"),
        ({"unknown": 1}, "unknown"),
    ],
)
def test_bad_compositions_are_422(
    client: TestClient,
    db_session: Session,
    builtin_vehicle_id: int,
    changes: dict[str, Any],
    where: str,
) -> None:
    body = {"name": "c", "base_vehicle_id": builtin_vehicle_id, **changes}
    with nothing_stored(db_session):
        assert_error(client.post("/api/vehicles/compose", json=body), 422, where)


def test_a_flat_ocv_fit_cannot_make_a_vehicle(
    client: TestClient, db_session: Session, builtin_vehicle_id: int
) -> None:
    doc = battery_document()
    for rule in doc["ocv_of_soc"]["rules"]:
        rule["slope"], rule["intercept"] = 0.0, 11.1
    with nothing_stored(db_session):
        assert_error(client.post("/api/batteries", json=doc), 422, "ocv")


# --- evaluations ----------------------------------------------------------------------


@pytest.fixture
def mission_id(client: TestClient) -> int:
    response = client.post("/api/missions", files={"file": ("box.plan", PLAN.encode())})
    assert response.status_code == 201
    return int(response.json()["id"])


BAD_EVALUATIONS: list[tuple[str, dict[str, Any], str]] = [
    ("missing vehicle", {"vehicle_id": 999_999, "soc0": 1.0}, "vehicle_id"),
    ("soc0 0", {"soc0": 0.0}, "soc0"),
    ("soc0 above 1", {"soc0": 1.5}, "soc0"),
    ("negative soc0", {"soc0": -0.2}, "soc0"),
    ("both soc0 and a voltage", {"soc0": 1.0, "rested_voltage_v": 12.0}, "rested_voltage_v"),
    ("neither soc0 nor a voltage", {}, "soc0"),
    ("rested voltage 0", {"rested_voltage_v": 0.0}, "rested_voltage"),
    ("rested voltage 1000 V", {"rested_voltage_v": 1000.0}, "rested_voltage"),
    ("negative extra hover", {"soc0": 1.0, "extra_hover_s": -10}, "extra_hover_s"),
    ("unknown field", {"soc0": 1.0, "wind": 3}, "wind"),
    ("negative wind", {"soc0": 1.0, "wind_mps": -1.0}, "wind_mps"),
    ("a wind of 100 m/s", {"soc0": 1.0, "wind_mps": 100.0}, "wind_mps"),
    ("wind as a string", {"soc0": 1.0, "wind_mps": "calm"}, "wind_mps"),
    ("negative payload", {"soc0": 1.0, "payload_kg": -0.5}, "payload_kg"),
    ("a payload of 2 t", {"soc0": 1.0, "payload_kg": 2000.0}, "payload_kg"),
    ("soc0 as a string", {"soc0": "full"}, "soc0"),
]


@pytest.mark.parametrize(
    ("case", "body", "where"), BAD_EVALUATIONS, ids=[c[0] for c in BAD_EVALUATIONS]
)
def test_bad_evaluation_requests_are_422(
    client: TestClient,
    db_session: Session,
    builtin_vehicle_id: int,
    mission_id: int,
    case: str,
    body: dict[str, Any],
    where: str,
) -> None:
    request = {"vehicle_id": builtin_vehicle_id, **body}
    with nothing_stored(db_session):
        response = client.post(f"/api/missions/{mission_id}/evaluations", json=request)
        assert_error(response, 422, where)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_soc0_is_422(
    client: TestClient, db_session: Session, builtin_vehicle_id: int, mission_id: int, literal: str
) -> None:
    body = json_with({"vehicle_id": builtin_vehicle_id, "soc0": 1.0}, ["soc0"], literal)
    with nothing_stored(db_session):
        assert_error(client.post(f"/api/missions/{mission_id}/evaluations", **body), 422, "soc0")


def test_evaluation_of_a_missing_mission_is_404(
    client: TestClient, db_session: Session, builtin_vehicle_id: int
) -> None:
    with nothing_stored(db_session):
        response = client.post(
            "/api/missions/999999/evaluations", json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0}
        )
        assert_error(response, 404, "mission 999999")


def test_missing_objects_in_the_path_are_404(client: TestClient) -> None:
    for path in ("/api/batteries/999999", "/api/power-models/999999", "/api/vehicles/999999",
                 "/api/missions/999999", "/api/evaluations/999999", "/api/jobs/nope"):  # fmt: skip
        assert_error(client.get(path), 404)


# --- fitting and training uploads ------------------------------------------------------

BAD_TESTS: list[tuple[str, str, bytes]] = [
    ("empty CSV", "hppc.csv", b""),
    ("header only", "hppc.csv", HPPC_CSV.read_bytes().splitlines(keepends=True)[0]),
    ("truncated CSV", "hppc.csv", HPPC_CSV.read_bytes()[:3000]),
    ("a mission as a pulse test", "box.plan", PLAN.encode()),
    ("a ULog as a pulse test", "flight.ulg", ULOG.read_bytes()),
    (
        "a field over 128 KiB",
        "hppc.csv",
        b"Time(s),Current(A),Voltage(V)\n" + b"1" * 200_000 + b",1,1\n",
    ),
]


@pytest.mark.parametrize(("case", "filename", "content"), BAD_TESTS, ids=[c[0] for c in BAD_TESTS])
def test_bad_pulse_tests_are_422_and_start_no_job(
    client: TestClient, db_session: Session, case: str, filename: str, content: bytes
) -> None:
    with nothing_stored(db_session):
        response = client.post("/api/batteries/fit", files={"file": (filename, content)})
        assert_error(response, 422, filename)


def test_bad_validation_discharge_is_422(client: TestClient, db_session: Session) -> None:
    files = [
        ("file", ("hppc.csv", HPPC_CSV.read_bytes())),
        ("validation", ("v.csv", b"a,b\n1,2\n")),
    ]
    with nothing_stored(db_session):
        assert_error(client.post("/api/batteries/fit", files=files), 422, "v.csv")


def test_pulse_test_over_the_limit_is_413(
    client: TestClient, db_session: Session, settings: Settings
) -> None:
    big = HPPC_CSV.read_bytes() * (settings.upload_limit_bytes // HPPC_CSV.stat().st_size + 1)
    with nothing_stored(db_session):
        assert_error(client.post("/api/batteries/fit", files={"file": ("big.csv", big)}), 413)


BAD_LOGS: list[tuple[str, str, bytes]] = [
    ("empty log", "flight.ulg", b""),
    ("truncated ULog", "flight.ulg", ULOG.read_bytes()[:5000]),
    ("a mission as a log", "box.plan", PLAN.encode()),
    ("a waypoints file as a log", "m.waypoints", WAYPOINTS_100.read_bytes()),
    ("garbage DataFlash binary", "flight.bin", bytes([0xA3, 0x95]) + bytes(range(200)) * 20),
    ("truncated DataFlash text", "flight.log", DATAFLASH_TEXT.read_bytes()[:2000]),
    ("a battery CSV as a log", "test.csv", HPPC_CSV.read_bytes()[:20000]),
]


@pytest.mark.parametrize(("case", "filename", "content"), BAD_LOGS, ids=[c[0] for c in BAD_LOGS])
def test_bad_logs_are_422_and_start_no_job(
    client: TestClient, db_session: Session, case: str, filename: str, content: bytes
) -> None:
    with nothing_stored(db_session):
        response = client.post("/api/power-models/train", files={"file": (filename, content)})
        assert_error(response, 422, filename)


@pytest.mark.parametrize(
    ("form", "where"),
    [
        ({"particles": "1"}, "particles"),
        ({"iterations": "0"}, "iterations"),
        ({"e_p_lead_s": "nan"}, "e_p_lead_s"),
        ({"e_p_lead_s": "-5"}, "e_p_lead_s"),
        ({"maf_window": "0"}, "maf_window"),
        ({"mass_kg": "0"}, "mass_kg"),
        ({"mass_kg": "3", "payload_kg": "-1"}, "payload_kg"),
        # a vehicle mass with a log that does not say what it carried
        ({"mass_kg": "3"}, "does not say its payload"),
    ],
)
def test_bad_training_settings_are_422(
    client: TestClient, db_session: Session, form: dict[str, str], where: str
) -> None:
    files = {"file": (DATAFLASH_TEXT.name, DATAFLASH_TEXT.read_bytes())}
    with nothing_stored(db_session):
        response = client.post("/api/power-models/train", files=files, data=form)
        assert_error(response, 422, where)


# --- the token ------------------------------------------------------------------------


@pytest.fixture
def token(app: FastAPI, settings: Settings) -> str:
    app.state.settings = settings.model_copy(update={"api_token": "s3cret-token"})
    return "s3cret-token"


def test_writes_need_the_token(
    client: TestClient, db_session: Session, token: str, builtin_vehicle_id: int
) -> None:
    hexa = repo.get_vehicle(db_session, vehicle_id=builtin_vehicle_id)
    writes: list[tuple[str, str, dict[str, Any]]] = [
        ("POST", "/api/batteries", {"json": battery_document()}),
        ("POST", "/api/power-models", {"json": power_model_document()}),
        ("POST", "/api/missions", {"files": {"file": ("box.plan", PLAN.encode())}}),
        ("POST", "/api/vehicles", {"json": _vehicle_body(db_session)}),
        ("POST", "/api/vehicles/compose", {"json": {"name": "x", "base_vehicle_id": hexa.id}}),
        ("POST", "/api/batteries/fit", {"files": {"file": ("h.csv", HPPC_CSV.read_bytes())}}),
        ("DELETE", f"/api/batteries/{hexa.battery_id}", {}),
        ("PUT", f"/api/batteries/{hexa.battery_id}", {"json": battery_document()}),
        ("PATCH", f"/api/vehicles/{hexa.id}", {"json": {"mass_kg": 2}}),
        ("POST", "/api/missions/1/evaluations", {"json": {"vehicle_id": hexa.id, "soc0": 1}}),
        ("POST", "/api/jobs/abc/cancel", {}),
    ]
    with nothing_stored(db_session):
        for method, path, kwargs in writes:
            for headers in (
                {},
                {"Authorization": "Bearer wrong"},
                {"Authorization": "Basic s3cret-token"},
            ):
                response = client.request(method, path, headers=headers, **kwargs)
                assert_error(response, 401)
                assert response.headers["www-authenticate"] == "Bearer"
    # with a token set, reads need it too (tests/api/test_auth.py); the right one lets a
    # write through
    assert client.get("/api/vehicles").status_code == 401
    assert client.get("/api/vehicles", headers={"Authorization": f"Bearer {token}"}).is_success
    ok = client.post(
        "/api/batteries", json=battery_document(), headers={"Authorization": f"Bearer {token}"}
    )
    assert ok.status_code == 201
