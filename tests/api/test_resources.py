"""The resources through the API, on SQLite and PostgreSQL: what is stored comes back."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db import repositories as repo
from tests.api.helpers import (
    BOX_PLAN,
    WAYPOINTS_100,
    assert_error,
    battery_document,
    nothing_stored,
    power_model_document,
)


def test_health_and_the_builtin_vehicle(client: TestClient) -> None:
    health = client.get("/api/health")
    assert health.status_code == 200
    assert health.json()["status"] == "ok"
    vehicles = client.get("/api/vehicles").json()
    assert [v["name"] for v in vehicles if v["builtin"]] == ["paper-hexarotor"]
    hexa = next(v for v in vehicles if v["name"] == "paper-hexarotor")
    detail = client.get(f"/api/vehicles/{hexa['id']}").json()
    assert detail["profile"]["battery"]["capacity_ah"] == 4.0
    assert detail["margin"] == {"delta_t_max": 0.78, "v_b_s_v": 9.6, "soc_s": 0.1}
    assert client.get("/docs").status_code == 200
    assert "/api/missions/{mission_id}/evaluations" in client.get("/openapi.json").json()["paths"]


def test_battery_crud(client: TestClient, db_session: Session) -> None:
    doc = battery_document()
    doc["name"] = "spare pack"
    created = client.post("/api/batteries", json=doc)
    assert created.status_code == 201, created.text
    bid = created.json()["id"]
    assert created.json()["capacity_ah"] == 4.0
    got = client.get(f"/api/batteries/{bid}").json()
    assert got["document"]["name"] == "spare pack"
    assert repo.battery_from_row(repo.get_battery(db_session, battery_id=bid)).capacity_ah == 4.0
    doc["capacity_ah"] = 5.0
    replaced = client.put(f"/api/batteries/{bid}", json=doc)
    assert replaced.status_code == 200, replaced.text
    assert replaced.json()["capacity_ah"] == 5.0
    assert bid in [b["id"] for b in client.get("/api/batteries").json()]
    assert client.delete(f"/api/batteries/{bid}").status_code == 204
    assert_error(client.get(f"/api/batteries/{bid}"), 404, f"battery {bid}")


def test_power_model_crud(client: TestClient) -> None:
    created = client.post("/api/power-models?name=copy", json=power_model_document())
    assert created.status_code == 201, created.text
    pid = created.json()["id"]
    assert created.json()["name"] == "copy"
    assert client.get(f"/api/power-models/{pid}").json()["document"]["subsystem1"]
    renamed = client.put(f"/api/power-models/{pid}?name=renamed", json=power_model_document())
    assert renamed.json()["name"] == "renamed"
    assert client.delete(f"/api/power-models/{pid}").status_code == 204
    assert client.get(f"/api/power-models/{pid}").status_code == 404


def _new_vehicle(client: TestClient, name: str = "hexa-b") -> dict:  # type: ignore[type-arg]
    battery = client.post("/api/batteries", json=battery_document()).json()
    model = client.post("/api/power-models?name=m", json=power_model_document()).json()
    response = client.post(
        "/api/vehicles",
        json={
            "name": name,
            "battery_id": battery["id"],
            "power_model_id": model["id"],
            "margin": {"delta_t_max": 0.78, "v_b_s_v": 9.6, "soc_s": 0.1},
            "navigation": {"cruise_speed_mps": 6.0},
            "mass_kg": 1.9,
            "mavlink_url": "udpin://127.0.0.1:14550",
        },
    )
    assert response.status_code == 201, response.text
    vehicle: dict = response.json()  # type: ignore[type-arg]
    return vehicle


def test_vehicle_crud_and_battery_in_use(client: TestClient, db_session: Session) -> None:
    vehicle = _new_vehicle(client)
    assert vehicle["navigation"]["cruise_speed_mps"] == 6.0
    assert vehicle["navigation"]["climb_speed_mps"] == 3.0  # PX4 default kept
    assert vehicle["mavlink_url"] == "udpin://127.0.0.1:14550"
    assert vehicle["profile"]["mass_kg"] == 1.9
    with nothing_stored(db_session):
        body = assert_error(client.delete(f"/api/batteries/{vehicle['battery_id']}"), 409)
        assert "hexa-b" in body["message"]
        assert client.delete(f"/api/power-models/{vehicle['power_model_id']}").status_code == 409
    patched = client.patch(
        f"/api/vehicles/{vehicle['id']}", json={"mass_kg": 2.1, "margin": {"soc_s": 0.2}}
    )
    assert patched.status_code == 200, patched.text
    assert patched.json()["mass_kg"] == 2.1
    assert patched.json()["margin"] == {"delta_t_max": 0.78, "v_b_s_v": 9.6, "soc_s": 0.2}
    assert_error(client.post("/api/vehicles", json={**_body(vehicle), "name": "hexa-b"}), 409)
    assert client.delete(f"/api/vehicles/{vehicle['id']}").status_code == 204
    assert client.delete(f"/api/batteries/{vehicle['battery_id']}").status_code == 204


def _body(vehicle: dict) -> dict:  # type: ignore[type-arg]
    return {
        "name": vehicle["name"],
        "battery_id": vehicle["battery_id"],
        "power_model_id": vehicle["power_model_id"],
        "margin": vehicle["margin"],
    }


def test_builtin_profiles_cannot_be_changed(
    client: TestClient, db_session: Session, builtin_vehicle_id: int
) -> None:
    row = repo.get_vehicle(db_session, vehicle_id=builtin_vehicle_id)
    with nothing_stored(db_session):
        assert_error(client.delete(f"/api/vehicles/{row.id}"), 409, "built in")
        assert_error(client.delete(f"/api/batteries/{row.battery_id}"), 409, "built in")
        assert_error(client.put(f"/api/batteries/{row.battery_id}", json=battery_document()), 409)
        assert_error(client.patch(f"/api/vehicles/{row.id}", json={"mass_kg": 3.0}), 409)


def test_compose_rescales_the_pack_as_make_vehicle(
    client: TestClient, builtin_vehicle_id: int
) -> None:
    response = client.post(
        "/api/vehicles/compose",
        json={"name": "hexa-4s", "base_vehicle_id": builtin_vehicle_id, "cells_series": 4},
    )
    assert response.status_code == 201, response.text
    out = response.json()
    assert out["battery_created"] is True
    assert abs(out["vehicle"]["margin"]["v_b_s_v"] - 12.8) < 1e-9  # 9.6 V scaled 3S -> 4S
    battery = client.get(f"/api/batteries/{out['vehicle']['battery_id']}").json()
    assert battery["cells_series"] == 4
    same = client.post(
        "/api/vehicles/compose",
        json={"name": "hexa-heavy", "base_vehicle_id": builtin_vehicle_id, "mass_kg": 2.5},
    ).json()
    assert same["battery_created"] is False  # the pack is unchanged: shared, not copied
    assert same["vehicle"]["mass_kg"] == 2.5


def test_import_a_vehicle_profile(client: TestClient, builtin_vehicle_id: int) -> None:
    profile = client.get(f"/api/vehicles/{builtin_vehicle_id}").json()["profile"]
    profile["name"] = "imported-hexa"
    response = client.post("/api/vehicles/import", json=profile)
    assert response.status_code == 201, response.text
    assert response.json()["name"] == "imported-hexa"
    assert (
        response.json()["battery_id"]
        != client.get(f"/api/vehicles/{builtin_vehicle_id}").json()["battery_id"]
    )


def test_mission_upload_evaluate_and_list(
    client: TestClient, db_session: Session, builtin_vehicle_id: int
) -> None:
    raw = BOX_PLAN.read_bytes()
    upload = client.post("/api/missions", files={"file": ("box.plan", raw)})
    assert upload.status_code == 201, upload.text
    mission = upload.json()
    assert mission["file_format"] == "qgc-plan" and mission["n_items"] == 6
    assert mission["parsed"]["items"]
    assert client.get(f"/api/missions/{mission['id']}/file").content == raw  # as uploaded

    evaluation = client.post(
        f"/api/missions/{mission['id']}/evaluations",
        json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0},
    )
    assert evaluation.status_code == 201, evaluation.text
    report = evaluation.json()
    for key in ("feasible", "energy_required_j", "energy_required_band_j",
                "flight_time_margin_s", "flight_time_margin_band_s", "mission_time_s",
                "point_of_no_return_index", "id"):  # fmt: skip
        assert key in report
    assert report["feasible"] is True and report["flight_time_margin_s"] > 0
    stored = client.get(f"/api/evaluations/{report['id']}").json()
    assert stored == report
    by_mission = client.get(f"/api/missions/{mission['id']}/evaluations").json()
    by_vehicle = client.get(f"/api/vehicles/{builtin_vehicle_id}/evaluations").json()
    assert [e["id"] for e in by_mission] == [report["id"]]
    assert report["id"] in [e["id"] for e in by_vehicle]
    # stored evaluations are the record of what was predicted: the mission stays
    with nothing_stored(db_session):
        assert_error(client.delete(f"/api/missions/{mission['id']}"), 409)
    assert client.delete(f"/api/evaluations/{report['id']}").status_code == 204
    assert client.delete(f"/api/missions/{mission['id']}").status_code == 204


def test_rested_voltage_and_extra_hover(client: TestClient, builtin_vehicle_id: int) -> None:
    mission = client.post(
        "/api/missions", files={"file": (WAYPOINTS_100.name, WAYPOINTS_100.read_bytes())}
    ).json()
    url = f"/api/missions/{mission['id']}/evaluations"
    full = client.post(url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0}).json()
    rested = client.post(url, json={"vehicle_id": builtin_vehicle_id, "rested_voltage_v": 11.4})
    assert rested.status_code == 201, rested.text
    assert rested.json()["soc0"] < 1.0  # a part-charged 3S pack
    assert rested.json()["rested_voltage_v"] == 11.4
    hover = client.post(
        url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0, "extra_hover_s": 60}
    ).json()
    assert hover["energy_required_j"] > full["energy_required_j"]
    assert hover["mission_time_s"] > full["mission_time_s"]
    # a forecast wind is checked against the power model's training flights, and stored
    windy = client.post(url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0, "wind_mps": 12})
    assert windy.status_code == 201, windy.text
    w = windy.json()
    assert w["wind_mps"] == 12.0 and w["training_wind_mps"] is None
    assert w["energy_required_j"] == full["energy_required_j"]  # not an input to E_R
    assert any("forecast wind 12.0 m/s" in x for x in w["warnings"])
    assert client.get(f"/api/evaluations/{w['id']}").json()["wind_mps"] == 12.0
    # a payload is taken and stored; the built-in model has no mass model: the payload
    # enters by the mass law from the vehicle's mass, and it says so
    loaded = client.post(url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0,
                                    "payload_kg": 0.4})  # fmt: skip
    assert loaded.status_code == 201, loaded.text
    assert loaded.json()["payload_kg"] == 0.4
    assert any("trained without a mass" in x for x in loaded.json()["warnings"])
    assert loaded.json()["energy_required_j"] > full["energy_required_j"]
