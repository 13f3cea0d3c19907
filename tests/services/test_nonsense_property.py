"""Issue 19's property: nonsense never gives GO. Hypothesis sets one field of the built-in
vehicle, or of a mission, to a value no multirotor has (zero, negative, vanishingly small
or astronomically large) and the answer must be a refusal (InvalidInput, located) or NO-GO.

``margin.soc_s`` is left out on purpose: 0 is an operator's (reckless) choice of reserve,
not a physical impossibility; V_b,s still bounds the flight."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.core.mission.parse import read_mission_file
from app.services.documents import parse_vehicle
from app.services.errors import InvalidInput
from app.services.evaluation import evaluate
from app.services.missions import parse_mission
from app.services.vehicles import builtin_document, builtin_vehicle

BOX = (
    Path(__file__).resolve().parents[1] / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
)

VEHICLE_FIELDS = [
    ("battery", "capacity_ah"), ("battery", "nominal_voltage_v"), ("battery", "ecm", "r_i_ohm"),
    ("battery", "ecm", "r_d_ohm"), ("battery", "ecm", "c_d_f"), ("battery", "ecm", "c_t_f"),
    ("margin", "v_b_s_v"), ("margin", "delta_t_max"), ("mass_kg",),
    ("navigation", "cruise_speed_mps"), ("navigation", "max_horizontal_speed_mps"),
    ("navigation", "climb_speed_mps"), ("navigation", "descent_speed_mps"),
    ("navigation", "takeoff_speed_mps"), ("navigation", "land_speed_mps"),
    ("navigation", "horizontal_accel_mps2"), ("navigation", "up_accel_mps2"),
    ("navigation", "down_accel_mps2"), ("navigation", "acceptance_radius_m"),
    ("navigation", "takeoff_alt_m"),
]  # fmt: skip

NONSENSE = st.one_of(
    st.just(0.0),
    st.floats(min_value=-1e308, max_value=-1e-9),
    st.floats(min_value=1e-300, max_value=1e-7),
    st.floats(min_value=1e7, max_value=1e308),
)


def _set(doc: dict[str, Any], path: tuple[str, ...], value: float) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    node = d
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value
    return d


def _not_go(make: Any) -> None:
    try:
        result = make()
    except InvalidInput as exc:
        assert exc.location, exc  # refused, and says where
        return
    assert not result.evaluation.feasible or min(result.evaluation.flight_time_margin_band_s) < 0


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(VEHICLE_FIELDS), value=NONSENSE)
def test_a_nonsense_vehicle_never_gives_go(path: tuple[str, ...], value: float) -> None:
    mission = read_mission_file(BOX)
    doc = _set(builtin_document("paper-hexarotor"), path, value)
    _not_go(lambda: evaluate(mission, parse_vehicle(doc, source="v.json"), soc0=1.0))


def _mission_edits() -> st.SearchStrategy[Any]:
    def hover(v: float) -> Any:
        return lambda m: m.update(hoverSpeed=v)

    def altitude(v: float) -> Any:
        def edit(m: dict[str, Any]) -> None:
            m["items"][1]["params"][6] = v
            m["items"][1]["Altitude"] = v

        return edit

    def insert(command: int, param: int) -> Any:
        def make(v: float) -> Any:
            params = [0.0, 0.0, 0.0, 0.0, 47.3978, 8.5455, 10.0]
            params[param] = v
            item = {"type": "SimpleItem", "command": command, "frame": 3, "params": params,
                    "doJumpId": 99, "autoContinue": True}  # fmt: skip
            return lambda m: m["items"].insert(2, item)

        return make

    negative = st.floats(min_value=-1e308, max_value=-3.0)  # -1, -2: "no change", "default"
    huge = st.floats(min_value=1e6, max_value=1e308)
    slow = st.floats(min_value=1e-300, max_value=1e-3)  # a speed, not a length or a time
    speed = st.one_of(negative, slow, huge)
    amount = st.one_of(negative, huge)  # an altitude, a time, a count of turns: 0 is fine
    cases = [
        (hover, speed), (insert(178, 1), speed), (altitude, amount), (insert(19, 0), amount),
        (insert(18, 0), amount), (insert(18, 2), huge),
    ]  # fmt: skip
    return st.sampled_from(cases).flatmap(lambda c: st.tuples(st.just(c[0]), c[1]))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edit=_mission_edits())
def test_a_nonsense_mission_never_gives_go(edit: tuple[Any, float]) -> None:
    maker, value = edit
    plan = json.loads(BOX.read_text())
    maker(value)(plan["mission"])
    raw = json.dumps(plan).encode()
    vehicle = builtin_vehicle("paper-hexarotor")
    _not_go(lambda: evaluate(parse_mission(raw, filename="m.plan"), vehicle, soc0=1.0))
