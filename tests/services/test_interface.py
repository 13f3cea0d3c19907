"""The application layer's contract, as the CLI and the API call it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.services.documents import dump_vehicle, json_safe, load_json_bytes, parse_vehicle
from app.services.errors import InvalidInput, PayloadTooLarge
from app.services.evaluation import evaluate
from app.services.missions import parse_mission
from app.services.vehicles import builtin_document, builtin_vehicle, compose_vehicle

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "tests" / "data" / "missions" / "ardupilot__copter_mission.txt"


def test_evaluation_report_round_trip_and_map_fields() -> None:
    mission = parse_mission(MISSION.read_bytes(), filename=MISSION.name)
    report = evaluate(mission, builtin_vehicle("paper-hexarotor"), soc0=1.0)
    out = report.to_json()
    text = json.dumps(out, allow_nan=False)  # never NaN
    assert json.loads(text) == out
    assert out["schema_version"] == 1 and out["feasible"] is report.feasible is True
    assert out["mission_native"]["kind"] == "flightmargin.mission/1"
    assert len(out["legs"]) == len(out["waypoints"]) > 0
    pnr = out["point_of_no_return_leg"]
    assert out["legs"][pnr]["to"]["lat_deg"] == out["point_of_no_return"]["lat_deg"]


def test_vehicle_document_round_trip_carries_kind_and_version() -> None:
    v = builtin_vehicle("paper-hexarotor")
    doc = dump_vehicle(v)
    assert (doc["kind"], doc["version"]) == ("flightmargin.vehicle/1", 1)
    assert doc["battery"]["kind"] == "flightmargin.battery/1"
    back = parse_vehicle(json.loads(json.dumps(doc)), source="x")
    assert dump_vehicle(back) == doc


def test_future_version_is_refused() -> None:
    doc = builtin_document("paper-hexarotor")
    doc["version"] = 2
    with pytest.raises(InvalidInput, match="schema version 2 is not supported"):
        parse_vehicle(doc, source="v.json")


def test_json_safe_is_the_one_nan_policy() -> None:
    assert json_safe({"a": float("nan"), "b": [float("inf"), 1.0], "c": (2,)}) == {
        "a": None,
        "b": [None, 1.0],
        "c": [2],
    }
    # the all-float fast path: the same answer, overflow and NaN included
    assert json_safe([1.0, 2.5]) == [1.0, 2.5]
    assert json_safe([1e308, 1e308]) == [1e308, 1e308]
    assert json_safe([1.0, float("nan")]) == [1.0, None]
    assert json_safe([float("inf"), float("-inf")]) == [None, None]


def test_load_json_bytes_limits() -> None:
    with pytest.raises(PayloadTooLarge):
        load_json_bytes(b"{}" * 10, source="x", max_bytes=5)
    with pytest.raises(InvalidInput, match="nested"):
        load_json_bytes(b"[" * 100_000 + b"]" * 100_000, source="x")
    with pytest.raises(InvalidInput, match="NaN is not a JSON number"):
        load_json_bytes(b'{"a": NaN}', source="x")
    assert load_json_bytes(b"\xef\xbb\xbf{}", source="x") == {}


def test_compose_rescales_v_b_s() -> None:
    c = compose_vehicle(base=builtin_vehicle("paper-hexarotor"), cells_series=4, name="q")
    assert c.vehicle.margin.v_b_s_v == pytest.approx(12.8)
    assert c.to_json()["vehicle"]["name"] == "q"


def test_vehicle_with_a_flight_model_round_trips_and_bounds_hold() -> None:
    import dataclasses

    from app.core.mission.flight_model import FlightModel

    v = dataclasses.replace(builtin_vehicle("paper-hexarotor"), flight_model=FlightModel())
    doc = json.loads(json.dumps(dump_vehicle(v)))
    assert parse_vehicle(doc, source="f.json").flight_model is not None
    doc["flight_model"]["speed_ratio"] = 50.0
    with pytest.raises(InvalidInput, match="speed_ratio must be in") as info:
        parse_vehicle(doc, source="f.json")
    assert info.value.location == ("f.json", "field flight_model")
    doc["flight_model"]["speed_ratio"] = "1"
    with pytest.raises(InvalidInput, match="must be a number"):
        parse_vehicle(doc, source="f.json")


def test_infinite_condition_number_is_written_as_null() -> None:
    import dataclasses

    from app.services.documents import dump_power_model, dumps, parse_power_model

    pm = builtin_vehicle("paper-hexarotor").power_model
    training = {**pm.training, "subsystem1": {"condition_number": float("inf")}}
    text = dumps(dump_power_model(dataclasses.replace(pm, training=training)))
    assert "Infinity" not in text and '"condition_number": null' in text
    assert parse_power_model(json.loads(text), source="m.json").training["subsystem1"] == {
        "condition_number": None
    }
