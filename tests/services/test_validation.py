"""Issue 8's validation list, one test per class, at the library level (the API inherits
it); CLI checks where the exit code is the point."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.core.power import FuzzySubsystem, PowerModel
from app.core.record import FlightRecord
from app.logs.csv_record import write_record_csv
from app.logs.loader import load_flight_log
from app.services.batteries import fit_battery
from app.services.documents import (
    dump_battery,
    dump_power_model,
    load_json_bytes,
    parse_battery,
    parse_power_model,
    parse_vehicle,
)
from app.services.errors import InvalidInput
from app.services.evaluation import check_soc0, evaluate
from app.services.missions import parse_mission
from app.services.power_models import LogInput, load_log
from app.services.replay import replay
from app.services.vehicles import builtin_document, builtin_vehicle, compose_vehicle

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "tests" / "data" / "missions"
BOX = MISSIONS / "PX4-Autopilot__MC_mission_box.plan"
HPPC = REPO / "tests" / "data" / "battery" / "ornl-cell-hppc-25c.csv"
MECH = REPO / "tests" / "data" / "logs" / "ardupilot-copter-mechanical_fail.log"


def _set(doc: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    o = d
    for k in path[:-1]:
        o = o[k]
    if value is _DELETE:
        del o[path[-1]]
    else:
        o[path[-1]] = value
    return d


_DELETE = object()


# --------------------------------------------------------------------- wrong GO: vehicles

VEHICLE_NONSENSE = [
    (("mass_kg",), 0.0, "field mass_kg: must be at least 0.01"),
    (("mass_kg",), -1.8, "field mass_kg: must be at least 0.01"),
    (("battery", "cells_series"), 2.5, "field battery.cells_series: must be an integer"),
    (("battery", "capacity_ah"), "4", "field battery.capacity_ah: must be a number"),
    (("battery", "capacity_ah"), 1e12, "field battery.capacity_ah: must be at most"),
    (("kind",), "flightmargin.vehicle-of-sorts/1", "field kind: has an unknown kind"),
    (("kind",), _DELETE, "field kind: no 'kind'"),
    (("margin",), _DELETE, "field margin: is missing"),
    (
        ("battery", "ocv_of_soc", "rules", 0, "slope"),
        math.nan,
        "field battery.ocv_of_soc.rules[0].slope: must be a finite number",
    ),
    (
        ("power_model", "subsystem2", "consequents", 0, 2),
        math.nan,
        "field power_model.subsystem2.consequents[0][2]: must be a finite number",
    ),
]


@pytest.mark.parametrize(("path", "value", "message"), VEHICLE_NONSENSE)
def test_wrong_go_vehicle_profiles_are_refused(path, value, message: str) -> None:
    doc = _set(builtin_document("paper-hexarotor"), path, value)
    with pytest.raises(InvalidInput) as info:
        parse_vehicle(doc, source="v.json")
    assert message in str(info.value)
    assert info.value.location[0] == "v.json"


def test_wrong_go_vehicle_nan_in_json_text_is_refused_and_cli_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    text = json.dumps(builtin_document("paper-hexarotor"))
    text = text.replace('"slope": ', '"slope": NaN, "_": ', 1)
    with pytest.raises(InvalidInput, match="NaN is not a JSON number"):
        load_json_bytes(text.encode(), source="v.json")
    for k, (path, value, message) in enumerate(VEHICLE_NONSENSE):
        doc = _set(builtin_document("paper-hexarotor"), path, value)
        f = tmp_path / f"v{k}.json"
        f.write_text(json.dumps(doc))  # NaN written as the literal NaN by json.dumps
        assert main(["evaluate", str(BOX), "--vehicle", str(f)]) == 2, message
        cap = capsys.readouterr()
        assert "GO" not in cap.out and "Traceback" not in cap.err


# --------------------------------------------------------------------- wrong GO: missions


def _plan(items: list[dict[str, Any]], home: tuple[float, float] = (47.4, 8.5)) -> bytes:
    return json.dumps(
        {
            "fileType": "Plan",
            "version": 1,
            "mission": {
                "version": 2,
                "firmwareType": 12,
                "plannedHomePosition": [home[0], home[1], 400.0],
                "items": items,
            },
        }
    ).encode()


def _item(command: int, params: list[Any], seq: int) -> dict[str, Any]:
    return {
        "type": "SimpleItem",
        "command": command,
        "frame": 3,
        "params": params,
        "doJumpId": seq,
        "autoContinue": True,
    }


def test_wrong_go_missions_are_refused() -> None:
    zero = _plan(
        [_item(22, [0, 0, 0, 0, 0, 0, 20], 1)]
        + [_item(16, [0, 0, 0, 0, 0, 0, 20], k) for k in (2, 3, 4)]
        + [_item(20, [0] * 7, 5)]
    )
    with pytest.raises(InvalidInput) as info:
        parse_mission(zero, filename="zero.plan")
    assert "every waypoint (3) is at latitude = longitude = 0" in info.value.message
    assert info.value.location[:2] == ("zero.plan", "mission.items[1]")

    no_params = _plan([_item(22, [0, 0, 0, 0, 47.4, 8.5, 20], 1), {"type": "SimpleItem",
                       "command": 16, "doJumpId": 2}])  # fmt: skip
    with pytest.raises(InvalidInput, match="neither 'params'") as info:
        parse_mission(no_params, filename="np.plan")
    assert info.value.location == ("np.plan", "mission.items[1]", "field params")

    loiter = _plan([_item(22, [0, 0, 0, 0, 47.4, 8.5, 20], 1),
                    _item(19, [-600, 0, 0, 0, 47.401, 8.5, 20], 2)])  # fmt: skip
    with pytest.raises(InvalidInput, match="-600 s is not a time") as info:
        parse_mission(loiter, filename="l.plan")
    assert info.value.location[-1] == "field param1 (loiter time, s)"

    speed = _plan([_item(22, [0, 0, 0, 0, 47.4, 8.5, 20], 1),
                   _item(178, [1, -5, -1, 0, 0, 0, 0], 2),
                   _item(16, [0, 0, 0, 0, 47.401, 8.5, 20], 3)])  # fmt: skip
    with pytest.raises(InvalidInput, match="speed -5 m/s must be >= 0"):
        parse_mission(speed, filename="s.plan")


def test_some_waypoints_at_zero_are_warned() -> None:
    plan = _plan(
        [_item(22, [0, 0, 0, 0, 47.4, 8.5, 20], 1), _item(16, [0, 0, 0, 0, 47.401, 8.5, 20], 2),
         _item(16, [0, 0, 0, 0, 0, 0, 20], 3), _item(20, [0] * 7, 4)]
    )  # fmt: skip
    m = parse_mission(plan, filename="p.plan")
    assert any("1 waypoint(s) at latitude = longitude = 0" in w for w in m.warnings)


# --------------------------------------------------------------------- wrong GO: chains


def test_wrong_go_constant_voltage_pulse_test_does_not_fit(tmp_path: Path) -> None:
    lines = HPPC.read_text().splitlines()
    header = lines[0].split(",")
    col = header.index("Voltage(V)")
    flat = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        cells[col] = "3.700"
        flat.append(",".join(cells))
    with pytest.raises(InvalidInput) as info:
        fit_battery("\n".join(flat).encode(), source="flat.csv")
    assert "terminal voltage hardly changes" in info.value.message
    assert info.value.location == ("flat.csv", "field Voltage(V)")


def test_wrong_go_flat_ocv_battery_and_negative_hover_power_are_refused() -> None:
    battery = builtin_vehicle("paper-hexarotor").battery
    doc = dump_battery(battery)
    for rule in doc["ocv_of_soc"]["rules"]:
        rule["slope"], rule["intercept"] = 0.0, 11.1
    with pytest.raises(InvalidInput, match=r"OCV\(SoC\) must rise|OCV\(SoC\) is flat"):
        parse_battery(doc, source="flat.json")
    doc = dump_battery(battery)
    doc["ecm"]["r_i_ohm"] = 1e-6  # 0.001 mOhm, the constant-voltage "fit"
    with pytest.raises(InvalidInput, match="not a real cell's internal resistance"):
        parse_battery(doc, source="ri.json")

    pm = builtin_vehicle("paper-hexarotor").power_model
    neg = dump_power_model(pm)
    for row in neg["subsystem2"]["consequents"]:
        row[-1] = -400.0
    with pytest.raises(InvalidInput, match="hover power") as info:
        parse_power_model(neg, source="neg.json")
    assert info.value.location == ("neg.json", "field subsystem2")


# --------------------------------------------------------------------- loaders that disagree


def test_one_loader_replay_and_make_vehicle_refuse_the_same(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    neg = dump_power_model(builtin_vehicle("paper-hexarotor").power_model)
    for row in neg["subsystem2"]["consequents"]:
        row[-1] = -400.0
    f = tmp_path / "neg.json"
    f.write_text(json.dumps(neg))
    assert main(["make-vehicle", "--out", str(tmp_path / "v.json"), "--power-model", str(f)]) == 2
    err_make = capsys.readouterr().err
    assert main(["replay", str(MECH), "--vehicle", "paper-hexarotor", "--power-model", str(f)]) == 2
    err_replay = capsys.readouterr().err
    assert err_make.split("error: ")[1] == err_replay.split("error: ")[1]
    assert not (tmp_path / "v.json").exists()


def test_one_soc0_rule_evaluate_and_sim_agree(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    for bad in (0.0, -0.1, 1.5, math.nan):
        with pytest.raises(InvalidInput, match=r"must be a state of charge in \(0, 1\]"):
            check_soc0(bad)
    assert main(["evaluate", str(BOX), "--soc0", "0"]) == 2
    e = capsys.readouterr().err
    assert main(["sim", str(BOX), "--soc0", "0", "--offline", "--log", "/dev/null"]) == 2
    s = capsys.readouterr().err
    assert e.split("error: ")[1] == s.split("error: ")[1]
    assert "--soc0 must be a state of charge in (0, 1]" in e


# --------------------------------------------------------------------- tracebacks


def test_deep_json_is_refused_by_every_reader(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    deep = b'{"a": ' * 50_000 + b"1" + b"}" * 50_000
    for parse in (parse_vehicle, parse_battery, parse_power_model):
        with pytest.raises(InvalidInput, match="nested"):
            parse(load_json_bytes(deep, source="d.json"), source="d.json")
    with pytest.raises(InvalidInput, match="nested"):
        parse_mission(deep, filename="d.plan")
    f = tmp_path / "deep.json"
    f.write_bytes(deep)
    out = str(tmp_path / "v.json")
    for argv in (
        ["evaluate", str(f)],
        ["evaluate", str(BOX), "--vehicle", str(f)],
        ["make-vehicle", "--out", out, "--battery", str(f)],
        ["make-vehicle", "--out", out, "--power-model", str(f)],
        ["make-vehicle", "--out", out, "--from", str(f)],
        ["replay", str(MECH), "--vehicle", str(f)],
        ["replay", str(MECH), "--vehicle", "paper-hexarotor", "--power-model", str(f)],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "nested" in err and "Traceback" not in err and "RecursionError" not in err


def test_huge_csv_field_and_huge_current_and_infinite_interval() -> None:
    lines = HPPC.read_text().splitlines()
    cells = lines[1].split(",")
    cells[-2] = "x" * 200_000  # the Data column: over the csv module's 128 KiB field limit
    big = "\n".join([lines[0], ",".join(cells), *lines[2:]]).encode()
    with pytest.raises(InvalidInput, match="not a readable CSV"):
        fit_battery(big, source="big.csv")
    record = load_flight_log(MECH)
    air = np.flatnonzero(record["in_air"] == 1)
    data = {k: np.array(v) for k, v in record.data.items()}
    data["current_a"][air[5]] = 1e300
    with pytest.raises(InvalidInput, match="current_a is 1e\\+300 A"):
        load_log(("huge.csv", _record_csv(record, data)))
    with pytest.raises(InvalidInput) as info:
        replay(record, builtin_vehicle("paper-hexarotor"), interval_s=math.inf)
    assert info.value.location == ("interval_s",)


def test_cli_interval_inf_names_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    assert main(["replay", str(MECH), "--vehicle", "paper-hexarotor", "--interval", "inf"]) == 2
    err = capsys.readouterr().err
    assert "--interval must be a number of seconds in (0, 3600], got inf" in err
    assert "waypoint_interval_s" not in err


# --------------------------------------------------------------------- nonsense in records


def _record_csv(record: FlightRecord, data: dict[str, np.ndarray], **valid: Any) -> bytes:
    import tempfile

    rec = dataclasses.replace(record, data=data, valid={**record.valid, **valid})
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "r.csv"
        write_record_csv(rec, path)
        return path.read_bytes()


def test_nonsense_records_are_refused() -> None:
    record = load_flight_log(MECH)
    air = np.flatnonzero(record["in_air"] == 1)
    base = {k: np.array(v) for k, v in record.data.items()}

    inf = copy.deepcopy(base)
    inf["current_a"][air[10:20]] = np.inf
    neg = copy.deepcopy(base)
    neg["current_a"] = -neg["current_a"]
    neg["power_w"] = neg["voltage_v"] * neg["current_a"]
    zero_v = copy.deepcopy(base)
    k = air[np.argmax(base["power_w"][air])]
    zero_v["voltage_v"][k] = 0.0
    one = {c: v[air[10] : air[10] + 1] for c, v in base.items()}
    clock = copy.deepcopy(base)
    clock["time_s"] = clock["time_s"] * 1e13
    cases = [
        (inf, {}, "current_a is inf A"),
        (neg, {}, "in flight"),
        (zero_v, {}, "voltage_v is 0 V beside power_w"),
        (clock, {}, "is it in microseconds or epoch time"),
    ]
    for data, valid, message in cases:
        with pytest.raises(InvalidInput, match=message):
            load_log(LogInput("bad.csv", _record_csv(record, data, **valid)))
    single = dataclasses.replace(
        record, data=one, valid={c: v[air[10] : air[10] + 1] for c, v in record.valid.items()}
    )
    with pytest.raises(InvalidInput, match="only 1 sample"):
        load_log(LogInput("one.csv", _record_csv(single, one, **single.valid)))


def test_record_csv_with_a_byte_order_mark_loads() -> None:
    record = load_flight_log(MECH)
    raw = _record_csv(record, {k: np.array(v) for k, v in record.data.items()})
    rec = load_log(("bom.csv", b"\xef\xbb\xbf" + raw))
    assert len(rec) == len(record)


# --------------------------------------------------------------------- unclear messages


def test_non_positive_power_on_a_segment_names_the_power_model() -> None:
    v = builtin_vehicle("paper-hexarotor")
    s2 = v.power_model.subsystem2
    # positive at hover, negative in fast forward flight: passes the hover check
    theta = np.array(s2.consequents)
    theta[:, 1] = -200.0  # W per m/s of horizontal speed
    bad = dataclasses.replace(
        v.power_model,
        subsystem2=FuzzySubsystem(centers=s2.centers, m=s2.m, consequents=theta, inputs=s2.inputs),
    )
    mission = parse_mission(BOX.read_bytes(), filename=BOX.name)
    with pytest.raises(InvalidInput) as info:
        evaluate(mission, dataclasses.replace(v, power_model=bad))
    assert "power model predicts" in info.value.message and "m/s" in info.value.message
    assert info.value.location[-1] == "field power_model"
    assert "P_m must be positive" not in str(info.value)


def test_scipy_failure_is_named(tmp_path: Path) -> None:
    lines = HPPC.read_text().splitlines()
    short = "\n".join(lines[:50]).encode()  # a charge, no pulse discharge
    with pytest.raises(InvalidInput) as info:
        fit_battery(short, source="short.csv")
    assert info.value.location[0] == "short.csv"


def test_compose_refuses_a_v_b_s_no_cell_has() -> None:
    base = builtin_vehicle("paper-hexarotor")
    with pytest.raises(InvalidInput) as info:
        compose_vehicle(base=base, cells_series=8, v_b_s_v=9.6)
    assert "1.20 V per cell" in info.value.message


def test_power_model_type_is_checked() -> None:
    pm = builtin_vehicle("paper-hexarotor").power_model
    assert isinstance(parse_power_model(dump_power_model(pm), source="p"), PowerModel)


def test_a_battery_resistance_table_is_read_back_and_a_bad_one_refused() -> None:
    battery = builtin_vehicle("paper-hexarotor").battery
    doc = dump_battery(battery)
    doc["resistance_scale"] = {"soc": [0.0, 0.1, 0.3], "factor": [2.0, 1.3, 1.0]}
    back = parse_battery(copy.deepcopy(doc), source="scale.json")
    assert back.resistance_scale is not None and back.resistance_scale.factor == (2.0, 1.3, 1.0)
    assert dump_battery(back)["resistance_scale"] == doc["resistance_scale"]
    for bad in (
        {"soc": [0.3, 0.1], "factor": [1.0, 1.2]},
        {"soc": [0.0, 0.5], "factor": [1.0, 0.0]},
        {"soc": [0.0, 0.5, 0.9], "factor": [1.0, 1.2]},
    ):
        doc["resistance_scale"] = bad
        with pytest.raises(InvalidInput):
            parse_battery(copy.deepcopy(doc), source="bad-scale.json")
