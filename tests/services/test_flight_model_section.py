"""The vehicle schema carries the optional fitted flight model (app.core.mission.flight_model)."""

from __future__ import annotations

import dataclasses

import pytest

from app.core.mission.flight_model import FlightModel
from app.profiles import load_vehicle
from app.services.documents import dump_vehicle, parse_vehicle
from app.services.errors import InvalidInput


def _with_flight_model() -> dict:
    model = FlightModel(
        speed_ratio=0.9,
        climb_speed_mps=2.5,
        corner_speed_ratio=tuple(1.0 - a / 360.0 for a in FlightModel().corner_angle_deg),
        waypoint_overhead_s=1.5,
    )
    vehicle = dataclasses.replace(load_vehicle("paper-hexarotor"), flight_model=model)
    return dump_vehicle(vehicle)


def test_flight_model_round_trips() -> None:
    doc = _with_flight_model()
    vehicle = parse_vehicle(doc, source="v.json")
    assert vehicle.flight_model is not None
    assert vehicle.flight_model.speed_ratio == 0.9
    assert vehicle.flight_model.climb_speed_mps == 2.5
    assert vehicle.flight_model.waypoint_overhead_s == 1.5
    assert dump_vehicle(vehicle) == doc


def test_a_profile_without_one_still_loads() -> None:
    doc = dump_vehicle(load_vehicle("paper-hexarotor"))
    assert doc["flight_model"] is None
    assert parse_vehicle(doc, source="v.json").flight_model is None


@pytest.mark.parametrize(
    ("field", "value"),
    [("speed_ratio", 50.0), ("speed_ratio", "fast"), ("climb_speed_mps", -1.0), ("bogus", 1)],
)
def test_bad_flight_model_is_refused_with_its_field(field: str, value: object) -> None:
    doc = _with_flight_model()
    doc["flight_model"][field] = value
    with pytest.raises(InvalidInput) as err:
        parse_vehicle(doc, source="v.json")
    assert "flight_model" in str(err.value) or "flight model" in str(err.value)
