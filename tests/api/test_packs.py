"""Issue 20, packs as things: ``/api/packs``, the pack in an evaluation, bad input."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db import repositories as repo
from app.db.models import EvaluationRow, FlightRow, PackFlightRow
from tests.api.helpers import BOX_PLAN, row_counts


@pytest.fixture
def battery_id(db_session: Session) -> int:
    row = repo.builtin_vehicle(db_session)
    assert row is not None
    return row.battery_id


def _pack(client: TestClient, battery_id: int, **kw: Any) -> dict[str, Any]:
    body = {"name": "pack A", "serial": "SN-001", "chemistry": "LiPo", "cells_series": 3,
            "capacity_ah": 4.0, "battery_id": battery_id, **kw}  # fmt: skip
    r = client.post("/api/packs", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def _flights(db_session: Session, pack_id: int, cap_ah: list[float], r_ohm: list[float]) -> None:
    """Per-flight estimates as the recorder stores them (each of its own recorded flight)."""
    for k, (c, r) in enumerate(zip(cap_ah, r_ohm, strict=True)):
        flight = FlightRow(vehicle_name="v", source="test", state="ended", pack_id=pack_id)
        db_session.add(flight)
        db_session.flush()
        db_session.add(
            PackFlightRow(
                pack_id=pack_id, flight_id=flight.id, cycle=k + 1, capacity_ah=c,
                capacity_std_ah=0.1 * c, capacity_determined=False, resistance_ohm=r,
                resistance_std_ohm=0.07 * r, resistance_determined=True, n_samples=100,
            )
        )  # fmt: skip
    db_session.flush()


def test_a_pack_is_created_listed_and_read_with_its_history(
    client: TestClient, db_session: Session, battery_id: int
) -> None:
    pack = _pack(client, battery_id)
    assert pack["name"] == "pack A" and pack["battery_id"] == battery_id
    assert pack["n_flights"] == 0 and pack["history"] == []
    assert pack["estimate"]["capacity_ah"] is None
    assert pack["pack_health"]["flag"] is False
    assert pack["pack_health"]["min_capacity_fraction"] == 0.8
    assert pack["pack_health"]["max_resistance_ratio"] == 1.5
    r_i = pack["estimate"]["nominal_resistance_ohm"]
    _flights(db_session, pack["id"], [3.0, 2.95, 2.9, 2.85], [1.6 * r_i] * 4)
    got = client.get(f"/api/packs/{pack['id']}").json()
    assert got["n_flights"] == 4 and [h["cycle"] for h in got["history"]] == [1, 2, 3, 4]
    est = got["estimate"]
    assert est["capacity_ah"] == pytest.approx(2.85, abs=0.05)
    assert est["capacity_std_ah"] > 0 and est["resistance_ratio"] == pytest.approx(1.6, abs=0.02)
    health = got["pack_health"]
    assert health["flag"] is True and len(health["reasons"]) == 2
    assert got["history"][0]["after"]["estimate"]["capacity_ah"] == pytest.approx(3.0)
    listed = client.get("/api/packs").json()
    assert [p["id"] for p in listed] == [pack["id"]]
    assert listed[0]["pack_health"]["flag"] is True and "history" not in listed[0]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"chemistry": "NiCd"}, "chemistry"),
        ({"cells_series": 4}, "cells_series"),
        ({"capacity_ah": 40.0}, "capacity_ah"),
        ({"capacity_ah": -1}, "capacity_ah"),
        ({"battery_id": 999_999}, "battery_id"),
        ({"name": "  "}, "name"),
    ],
)
def test_a_bad_pack_is_refused_by_field_and_nothing_is_stored(
    client: TestClient, db_session: Session, battery_id: int, change: dict[str, Any], field: str
) -> None:
    before = row_counts(db_session)
    body = {"name": "pack B", "cells_series": 3, "capacity_ah": 4.0, "battery_id": battery_id,
            **change}  # fmt: skip
    r = client.post("/api/packs", json=body)
    assert r.status_code == 422, r.text
    assert field in str(r.json()["location"]) or field in r.text
    assert row_counts(db_session) == before


def test_a_second_pack_of_one_name_is_a_conflict(
    client: TestClient, db_session: Session, battery_id: int
) -> None:
    _pack(client, battery_id)
    before = row_counts(db_session)
    r = client.post("/api/packs", json={"name": "pack A", "cells_series": 3, "capacity_ah": 4.0,
                                        "battery_id": battery_id})  # fmt: skip
    assert r.status_code == 409, r.text
    assert row_counts(db_session) == before
    assert client.get("/api/packs/999999").status_code == 404


def test_the_evaluation_on_a_named_pack_is_on_its_estimate_with_a_wider_band(
    client: TestClient, db_session: Session, battery_id: int, builtin_vehicle_id: int
) -> None:
    pack = _pack(client, battery_id)
    r_i = pack["estimate"]["nominal_resistance_ohm"]
    _flights(db_session, pack["id"], [3.4] * 6, [1.3 * r_i] * 6)
    mission = client.post("/api/missions", files={"file": ("box.plan", BOX_PLAN.read_bytes())})
    url = f"/api/missions/{mission.json()['id']}/evaluations"
    nominal = client.post(url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0}).json()
    assert "pack" not in nominal
    on_pack = client.post(
        url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0, "pack_id": pack["id"]}
    )
    assert on_pack.status_code == 201, on_pack.text
    rep = on_pack.json()
    assert rep["pack"]["id"] == pack["id"] and rep["pack_health"]["flag"] is False
    # a weaker pack: less margin than the nominal profile, and a wider band
    assert rep["flight_time_margin_s"] < nominal["flight_time_margin_s"]
    lo, hi = rep["flight_time_margin_band_s"]
    nominal_lo, nominal_hi = nominal["flight_time_margin_band_s"]
    assert hi - lo > nominal_hi - nominal_lo
    assert rep["flight_time_margin_sources_s"]["pack"][0] > 0
    by_name = client.post(url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0,
                                     "pack": "pack A"})  # fmt: skip
    assert by_name.json()["flight_time_margin_s"] == pytest.approx(rep["flight_time_margin_s"])
    stored = db_session.get(EvaluationRow, rep["id"])
    assert stored is not None and stored.pack_id == pack["id"]


def test_a_pack_better_than_its_profile_is_flown_as_the_profile(
    client: TestClient, db_session: Session, battery_id: int, builtin_vehicle_id: int
) -> None:
    pack = _pack(client, battery_id)
    r_i = pack["estimate"]["nominal_resistance_ohm"]
    _flights(db_session, pack["id"], [4.6] * 6, [0.7 * r_i] * 6)
    mission = client.post("/api/missions", files={"file": ("box.plan", BOX_PLAN.read_bytes())})
    url = f"/api/missions/{mission.json()['id']}/evaluations"
    nominal = client.post(url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0}).json()
    rep = client.post(url, json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0,
                                 "pack_id": pack["id"]}).json()  # fmt: skip
    assert rep["flight_time_margin_s"] == pytest.approx(nominal["flight_time_margin_s"])
    assert rep["flight_time_margin_band_s"][0] <= nominal["flight_time_margin_band_s"][0] + 1e-6


@pytest.mark.parametrize(
    "body", [{"pack_id": 999_999}, {"pack": "no such pack"}, {"pack_id": 1, "pack": "x"}]
)
def test_an_unknown_pack_is_refused_and_nothing_is_stored(
    client: TestClient, db_session: Session, builtin_vehicle_id: int, body: dict[str, Any]
) -> None:
    mission = client.post("/api/missions", files={"file": ("box.plan", BOX_PLAN.read_bytes())})
    before = row_counts(db_session)
    r = client.post(
        f"/api/missions/{mission.json()['id']}/evaluations",
        json={"vehicle_id": builtin_vehicle_id, "soc0": 1.0, **body},
    )
    assert r.status_code == 422, r.text
    assert "pack" in r.text
    assert row_counts(db_session) == before


@pytest.mark.parametrize("pack", ["no such pack", 999_999])
def test_a_connect_naming_an_unknown_pack_is_refused_before_anything_starts(
    client: TestClient, db_session: Session, builtin_vehicle_id: int, pack: Any
) -> None:
    before = row_counts(db_session)
    r = client.post(
        f"/api/vehicles/{builtin_vehicle_id}/connect",
        json={"url": "udpin://127.0.0.1:14999", "pack": pack},
    )
    assert r.status_code == 422, r.text
    assert r.json()["location"][-1] == "pack"
    assert row_counts(db_session) == before  # no flight recorded
