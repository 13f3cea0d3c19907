"""Issue 19's "nonsense still gives GO" list: every case is refused with where and why,
by the library (the API and the jobs call the same functions) and by the CLI (exit 2, no GO)."""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.core.mission.profile import trapezoid
from app.services.batteries import fit_battery
from app.services.documents import dump_battery, dump_power_model, parse_battery, parse_power_model
from app.services.errors import InvalidInput
from app.services.missions import parse_mission
from app.services.vehicles import builtin_document, builtin_vehicle

REPO = Path(__file__).resolve().parents[2]
BOX = REPO / "tests" / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
HPPC = REPO / "tests" / "data" / "battery" / "ornl-cell-hppc-25c.csv"


def _box(edit: Any) -> bytes:
    plan = json.loads(BOX.read_text())
    edit(plan["mission"])
    return json.dumps(plan).encode()


def _insert(index: int, command: int, params: list[float]) -> Any:
    item = {"type": "SimpleItem", "command": command, "frame": 3, "params": params,
            "doJumpId": 99, "autoContinue": True}  # fmt: skip
    return lambda m: m["items"].insert(index, item)


def _set_item(index: int, param: int, value: float) -> Any:
    def edit(m: dict[str, Any]) -> None:
        m["items"][index]["params"][param] = value
        m["items"][index]["Altitude"] = value

    return edit


MISSION_NONSENSE = [
    ("hover 1e-12", lambda m: m.update(hoverSpeed=1e-12), "field hover speed", "0.1 to 1000"),
    (
        "change speed 1e-9",
        _insert(1, 178, [1, 1e-9, -1, 0, 0, 0, 0]),
        "field param2 (speed, m/s)",
        "not a multirotor's",
    ),
    ("altitude 1e308", _set_item(1, 6, 1e308), "field altitude", "beyond a multirotor's"),
    (
        "-5 turns",
        _insert(2, 18, [-5, 0, 0, 0, 47.3978, 8.5455, 10]),
        "field param1 (turns)",
        "-5 turns must be 0-1000",
    ),
    (
        "loiter 1e308 s",
        _insert(2, 19, [1e308, 0, 0, 0, 47.3978, 8.5455, 10]),
        "field param1 (loiter time, s)",
        "longer than any multirotor hovers",
    ),
    (
        "loiter radius 1e9 m",
        _insert(2, 18, [2, 0, 1e9, 0, 47.3978, 8.5455, 10]),
        "field param3 (radius, m)",
        "beyond 10000 m",
    ),
]


@pytest.mark.parametrize(("name", "edit", "field", "message"), MISSION_NONSENSE)
def test_nonsense_missions_are_refused_where_they_are(name: str, edit, field, message) -> None:
    with pytest.raises(InvalidInput) as info:
        parse_mission(_box(edit), filename="m.plan")
    assert message in info.value.message, name
    assert info.value.location[0] == "m.plan"
    assert info.value.location[-1] == field


def test_nonsense_missions_exit_2_without_go(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    for k, (name, edit, _field, _message) in enumerate(MISSION_NONSENSE):
        f = tmp_path / f"m{k}.plan"
        f.write_bytes(_box(edit))
        assert main(["evaluate", str(f), "--vehicle", "paper-hexarotor"]) == 2, name
        cap = capsys.readouterr()
        assert "GO" not in cap.out and "Traceback" not in cap.err, name


def test_a_slower_plan_is_never_shorter() -> None:
    """The cruise at a vanishing speed took no time (a 1e-12 m/s hover speed gave a shorter
    mission and GO): time grows as the speed falls, all the way down."""
    length = np.full(6, 100.0)
    speeds = np.array([5.0, 1.0, 0.1, 1e-3, 1e-9, 1e-12])
    _, durations, _ = trapezoid(length, speeds, np.full(6, 3.0), np.zeros(6), np.zeros(6))
    total = durations.sum(axis=1)
    assert np.all(np.diff(total) >= 0)  # below 1e-9 m/s the speed is floored there
    assert total[-1] > 1e10


def _ocv_rule(edit: Any) -> dict[str, Any]:
    doc = dump_battery(builtin_vehicle("paper-hexarotor").battery)
    edit(doc)
    return doc


def _slope(rule: int, value: float) -> Any:
    return lambda d: d["ocv_of_soc"]["rules"][rule].update(slope=value)


def _inverse_slope(rule: int, value: float) -> Any:
    return lambda d: d["soc_of_ocv"]["rules"][rule].update(slope=value)


def _shift_inverse(d: dict[str, Any]) -> None:
    for rule in d["soc_of_ocv"]["rules"]:
        rule["intercept"] += 0.2


def _step(d: dict[str, Any]) -> None:
    """3.3 V per cell below SoC 0.5, 4.1 V above, with a 0.004 wide step: 200 V per unit."""
    d["ocv_of_soc"]["rules"] = [
        {"trapezoid": [-1.0, -1.0, 0.498, 0.502], "slope": 0.0, "intercept": 9.9},
        {"trapezoid": [0.498, 0.502, 2.0, 2.0], "slope": 0.0, "intercept": 12.3},
    ]


def _reverse(d: dict[str, Any]) -> None:
    for rule in d["ocv_of_soc"]["rules"]:
        rule["slope"] = -rule["slope"]
        rule["intercept"] = 22.2 - rule["intercept"]


@pytest.mark.parametrize(
    ("name", "edit", "field", "message"),
    [
        ("slope 1e308", _slope(2, 1e308), "ocv_of_soc", "outside a lithium cell's"),
        ("slope -1e6", _slope(2, -1e6), "ocv_of_soc", "outside a lithium cell's"),
        ("slope -2", _slope(2, -2.0), "ocv_of_soc", "a cell's OCV rises with its charge"),
        ("steep", _step, "ocv_of_soc", "no cell is that steep"),
        ("reversed", _reverse, "ocv_of_soc", "must rise"),
        ("inverse falls", _inverse_slope(2, -50.0), "soc_of_ocv", "SoC(OCV) falls"),
        ("inverse elsewhere", _shift_inverse, "soc_of_ocv", "does not invert"),
    ],
)
def test_nonsense_ocv_curves_are_refused(name: str, edit, field: str, message: str) -> None:
    with pytest.raises(InvalidInput) as info:
        parse_battery(_ocv_rule(edit), source="b.json")
    assert message in info.value.message, name
    assert info.value.location == ("b.json", f"field {field}")


def test_the_builtin_and_fitted_curves_pass() -> None:
    """The bounds leave room for real curves: the paper's pack (its fuzzy OCV dips by 3 mV
    per cell, its inverse is 0.05 off) and a real cell fitted with 3 or 8 rules."""
    parse_battery(dump_battery(builtin_vehicle("paper-hexarotor").battery), source="paper")
    for rules in (3, 8):  # a 3-rule fit dips 40 mV per cell where its rules overlap
        fitted = fit_battery(HPPC.read_bytes(), source=HPPC.name, n_rules=rules)
        parse_battery(dump_battery(fitted.battery), source=f"fitted, {rules} rules")
    # two rules: its SoC(OCV) reads a rested 30 % pack as 49 %, which a verdict must not use
    with pytest.raises(InvalidInput, match=r"does not invert.*with 2 fuzzy rules; more rules"):
        fit_battery(HPPC.read_bytes(), source=HPPC.name, n_rules=2)


def test_a_power_model_of_a_microwatt_is_refused() -> None:
    doc = dump_power_model(builtin_vehicle("paper-hexarotor").power_model)
    for sub in ("subsystem1", "subsystem2"):
        doc[sub]["consequents"] = [[c * 1e-11 for c in row] for row in doc[sub]["consequents"]]
    with pytest.raises(InvalidInput, match="a multirotor hovers on 1 W") as info:
        parse_power_model(doc, source="p.json")
    assert info.value.location == ("p.json", "field subsystem1")


def test_a_descent_speed_of_a_nanometre_per_second_is_refused() -> None:
    from app.services.documents import parse_vehicle

    doc = copy.deepcopy(builtin_document("paper-hexarotor"))
    doc["navigation"] = {"descent_speed_mps": 1e-9}
    with pytest.raises(InvalidInput, match=r"must be at least 0\.1") as info:
        parse_vehicle(doc, source="v.json")
    assert info.value.location == ("v.json", "field navigation.descent_speed_mps")


def test_a_fit_on_a_test_with_time_times_1e300_stores_nothing(tmp_path: Path) -> None:
    rows = list(csv.reader(HPPC.open()))
    for row in rows[1:]:
        row[1], row[7] = repr(float(row[1]) * 1e300), repr(float(row[7]) * 1e300)
    f = tmp_path / "big.csv"
    with f.open("w", newline="") as out:
        csv.writer(out).writerows(rows)
    with pytest.raises(InvalidInput, match="Ah is not a pack's") as info:
        fit_battery(f.read_bytes(), source="big.csv")
    assert info.value.location == ("big.csv", "field capacity_ah")


def test_a_plan_with_too_many_items_is_refused_before_it_is_parsed() -> None:
    """Counted on the bytes: a file that is not even valid JSON past its items is refused
    for its size (413), not read in full first (a 60 MB plan took the server to 2.5 GB)."""
    from app.services.errors import PayloadTooLarge

    raw = b'{"mission": {"items": [' + b'{"command": 16, "params": [0]},' * 101 + b" cut"
    with pytest.raises(PayloadTooLarge, match="more than the limit of 100") as info:
        parse_mission(raw, filename="huge.plan", max_items=100)
    assert info.value.location == ("huge.plan",)
    with pytest.raises(InvalidInput, match="not JSON"):  # under the limit it is read, and fails
        parse_mission(raw, filename="huge.plan", max_items=1000)
