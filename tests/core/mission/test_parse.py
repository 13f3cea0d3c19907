"""Parsers: every real mission file, the formats' variants, and bad input."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path
from typing import Any

import pytest

from app.core.mission import commands as cmd
from app.core.mission.legs import plan_legs
from app.core.mission.model import HomePosition, MissionItem
from app.core.mission.parse import (
    MissionError,
    mission_from_items,
    mission_from_native,
    mission_to_native,
    parse_mission_text,
    read_mission_file,
)
from app.core.mission.profile import velocity_profile
from app.core.vehicle import NavigationLimits
from tests.core.mission.helpers import HOME_LAT, HOME_LON, haversine, offset, wpl

DATA = Path(__file__).resolve().parents[2] / "data" / "missions"
NAV = NavigationLimits()

# file: (items after unrolling, items in file, jumps, home lat, home lon, home alt, hover speed)
EXPECTED = {
    "MAVSDK-Python__example-mission.plan": (
        5,
        5,
        0,
        47.397763168426465,
        8.545600849401296,
        None,
        5.0,
    ),
    "MAVSDK__qgroundcontrol_sample.plan": (6, 6, 0, 47.3977507, 8.5456075, 488.93101752001763, 5.0),
    "MAVSDK__qgroundcontrol_sample_with_survey.plan": (
        13,
        13,
        0,
        47.39801775617688,
        8.545149580000002,
        483.4261075265049,
        5.0,
    ),
    "PX4-Autopilot__MC_mission_box.plan": (6, 6, 0, 47.397742, 8.545594, 488.0, 5.0),
    "ardupilot__copter_mission.txt": (15, 13, 3, -35.362881, 149.165222, 582.0, None),
    "ardupilot__mission_pyramids.plan": (10, 10, 0, 29.976462, 31.1338234, 50.0, 5.0),
    "qgroundcontrol__100Waypoints.waypoints.txt": (
        99,
        99,
        0,
        34.577822,
        -112.469101,
        584.380005,
        None,
    ),
    "qgroundcontrol__ArduPilotSITL-ArduCopter.plan": (11, 11, 0, -35.363261, 149.16523, 584.0, 5.0),
    "qgroundcontrol__MissionPlanner.waypoints": (5, 5, 0, 47.660459, -122.103167, 5.21, None),
    "qgroundcontrol__PX4SITL-PX4-MultiRotor.plan": (11, 11, 0, 47.397, 8.5455, 488.056, 5.0),
    "uavf__TestArcMission.waypoints": (5, 5, 0, 33.642727, -117.825239, None, None),
}
REFUSED = {"MAVSDK__qgroundcontrol_sample_with_structured_scan.plan": "StructureScan"}


def test_every_shared_file_is_covered() -> None:
    names = {p.name for p in DATA.iterdir() if p.name != "README.md"}
    assert names == set(EXPECTED) | set(REFUSED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_real_file_counts_home_speeds(name: str) -> None:
    n_items, n_file, jumps, lat, lon, alt, hover = EXPECTED[name]
    m = read_mission_file(DATA / name)
    assert len(m.items) == n_items
    assert m.n_file_items == n_file
    assert m.jumps_unrolled == jumps
    assert m.home.lat_deg == pytest.approx(lat, abs=1e-9)
    assert m.home.lon_deg == pytest.approx(lon, abs=1e-9)
    if alt is None:
        assert m.home.alt_amsl_m is None
    else:
        assert m.home.alt_amsl_m == pytest.approx(alt, abs=1e-6)
    assert m.hover_speed_mps == hover
    if name.endswith(".plan"):
        assert m.cruise_speed_mps == 15.0


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_refused_files_say_why(name: str) -> None:
    with pytest.raises(MissionError) as err:
        read_mission_file(DATA / name)
    msg = str(err.value)
    assert REFUSED[name] in msg and name in msg and "mission.items[1]" in msg


def test_do_jump_unrolled_three_times() -> None:
    m = read_mission_file(DATA / "ardupilot__copter_mission.txt")
    seqs = [it.source_index for it in m.items]
    assert seqs == [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 11, 11, 11, 13]
    assert all(it.command != cmd.DO_JUMP for it in m.items)
    # LOITER_TIME at lat=lon=0 takes the previous waypoint's position
    loiter = m.items[3]
    assert loiter.command == cmd.NAV_LOITER_TIME
    assert (loiter.lat_deg, loiter.lon_deg) == (-35.364652, 149.163501)


def test_survey_transect_points() -> None:
    m = read_mission_file(DATA / "MAVSDK__qgroundcontrol_sample_with_survey.plan")
    wps = [it for it in m.items if it.command == cmd.NAV_WAYPOINT]
    assert len(wps) == 8
    assert [it.command for it in m.items].count(206) == 4
    assert wps[0].lat_deg == pytest.approx(47.397705960554916)
    assert wps[0].lon_deg == pytest.approx(8.546339694155481)
    assert all(it.alt_rel_m == 50 for it in wps)


def test_altitude_frames_converted_and_warned() -> None:
    m = read_mission_file(DATA / "qgroundcontrol__PX4SITL-PX4-MultiRotor.plan")
    by_seq = {it.source_index: it for it in m.items}
    assert by_seq[4].alt_rel_m == pytest.approx(638.056 - 488.056)  # frame 0 AMSL
    assert by_seq[6].alt_rel_m == 80.0  # above terrain, params[6] null: Altitude used
    assert any("frame 10" in w for w in m.warnings)
    ap = read_mission_file(DATA / "qgroundcontrol__ArduPilotSITL-ArduCopter.plan")
    assert any("spline" in w for w in ap.warnings)


def test_zero_positions_take_previous_or_home() -> None:
    pyr = read_mission_file(DATA / "ardupilot__mission_pyramids.plan")
    assert (pyr.items[0].lat_deg, pyr.items[0].lon_deg) == (29.976462, 31.1338234)
    uavf = read_mission_file(DATA / "uavf__TestArcMission.waypoints")
    assert any("0/0" in w for w in uavf.warnings)
    assert uavf.items[0].command == cmd.NAV_TAKEOFF
    assert (uavf.items[0].lat_deg, uavf.items[0].lon_deg) == (33.642727, -117.825239)


def _independent_path_m(name: str) -> float:
    """Haversine sum over the file's own coordinates: home, each positioned item, home on RTL."""
    text = (DATA / name).read_text()
    points: list[tuple[float, float]] = []
    if name.endswith(".plan"):
        mission = json.loads(text)["mission"]
        points.append(tuple(mission["plannedHomePosition"][:2]))
        flat: list[dict[str, Any]] = []
        for it in mission["items"]:
            flat += it["TransectStyleComplexItem"]["Items"] if it["type"] == "ComplexItem" else [it]
        for it in flat:
            if it["command"] in (16, 19, 21, 22, 82) and (it["params"][4], it["params"][5]) != (
                0,
                0,
            ):
                points.append((it["params"][4], it["params"][5]))
            if it["command"] == 20:
                points.append(points[0])
    else:
        rows = [line.split() for line in text.splitlines()[1:] if line.strip()]
        points.append((float(rows[0][8]), float(rows[0][9])))
        for r in rows[1:]:
            c, lat, lon = int(r[3]), float(r[8]), float(r[9])
            if c in (16, 19, 21, 22) and (lat, lon) != (0.0, 0.0):
                points.append((lat, lon))
            if c == 20:
                points.append(points[0])
    return sum(haversine(*a, *b) for a, b in itertools.pairwise(points))


@pytest.mark.parametrize(
    ("name", "km"),
    [
        ("PX4-Autopilot__MC_mission_box.plan", 0.06745),
        ("MAVSDK__qgroundcontrol_sample.plan", 0.0),
        ("MAVSDK__qgroundcontrol_sample_with_survey.plan", 0.0),
        ("qgroundcontrol__PX4SITL-PX4-MultiRotor.plan", 21.99),
        ("qgroundcontrol__MissionPlanner.waypoints", 0.0),
        ("qgroundcontrol__100Waypoints.waypoints.txt", 824.37),
    ],
)
def test_path_length_matches_independent_haversine(name: str, km: float) -> None:
    m = read_mission_file(DATA / name)
    flown = float(velocity_profile(plan_legs(m, NAV), NAV).horizontal_m.sum())
    expected = _independent_path_m(name)
    # takeoff points within the acceptance radius of home are flown from home: <= 2 m
    assert flown == pytest.approx(expected, rel=1e-6, abs=2.0 * NAV.acceptance_radius_m)
    if km:
        assert flown / 1000 == pytest.approx(km, rel=2e-3)


def test_wpl_crlf_spaces_and_native_round_trip() -> None:
    lat, lon = offset(100.0, 0.0)
    text = wpl(
        [
            (22, 3, 0, 0, 0, 0, 0, 0, 10),
            (16, 3, 0, 0, 0, 0, lat, lon, 10),
            (20, 3, 0, 0, 0, 0, 0, 0, 0),
        ]
    )
    a = parse_mission_text(text, "a.waypoints")
    b = parse_mission_text(text.replace("\t", "   ").replace("\n", "\r\n"), "b.waypoints")
    assert a.items == b.items
    assert len(a.items) == 3 and a.home.alt_amsl_m == 488.0
    native = json.loads(json.dumps(mission_to_native(a)))
    c = mission_from_native(native)
    assert c.items == a.items
    assert parse_mission_text(json.dumps(native), "c.json").items == a.items


def test_mission_from_items_matches_file_path() -> None:
    lat, lon = offset(50.0, 20.0)
    items = [
        MissionItem(1, 22, 3, (0, 0, 0, 0), 0.0, 0.0, 15.0),
        MissionItem(2, 16, 0, (2.0, 0, 0, 0), lat, lon, 488.0 + 20.0),  # AMSL from a vehicle
        MissionItem(3, 21, 3, (0, 0, 0, 0), 0.0, 0.0, 0.0),
    ]
    m = mission_from_items(items, HomePosition(HOME_LAT, HOME_LON, 488.0))
    assert m.items[1].alt_rel_m == pytest.approx(20.0)
    assert m.items[2].lat_deg == lat  # land at lat=lon=0: where it is
    text = wpl(
        [
            (22, 3, 0, 0, 0, 0, 0, 0, 15),
            (16, 3, 2.0, 0, 0, 0, lat, lon, 20),
            (21, 3, 0, 0, 0, 0, 0, 0, 0),
        ]
    )
    f = parse_mission_text(text, "f.waypoints")
    assert [(i.command, i.lat_deg, i.lon_deg) for i in f.items] == [
        (i.command, i.lat_deg, i.lon_deg) for i in m.items
    ]
    assert f.items[1].alt_rel_m == pytest.approx(m.items[1].alt_rel_m)


def test_qgc_v1_coordinate_items() -> None:
    lat, lon = offset(80.0, 0.0)
    plan = {
        "fileType": "Plan",
        "mission": {
            "plannedHomePosition": [HOME_LAT, HOME_LON, 488.0],
            "items": [
                {
                    "type": "missionItem",
                    "id": 1,
                    "command": 22,
                    "frame": 3,
                    "param1": 0,
                    "param2": 0,
                    "param3": 0,
                    "param4": 0,
                    "coordinate": [HOME_LAT, HOME_LON, 20],
                },
                {
                    "type": "missionItem",
                    "id": 2,
                    "command": 16,
                    "frame": 3,
                    "param1": 5,
                    "param2": 0,
                    "param3": 0,
                    "param4": 0,
                    "coordinate": [lat, lon, 20],
                },
            ],
        },
    }
    m = parse_mission_text(json.dumps(plan), "old.plan")
    assert [it.source_index for it in m.items] == [1, 2]
    assert m.items[1].params[0] == 5 and m.items[1].lat_deg == lat
    assert m.hover_speed_mps is None


def test_unknown_command_is_a_warning() -> None:
    lat, lon = offset(30.0, 0.0)
    m = parse_mission_text(
        wpl(
            [
                (22, 3, 0, 0, 0, 0, 0, 0, 10),
                (31337, 3, 0, 0, 0, 0, 0, 0, 0),
                (16, 3, 0, 0, 0, 0, lat, lon, 10),
            ]
        ),
        "u.waypoints",
    )
    assert len(m.items) == 3
    assert any("unknown command 31337" in w and "seq 2" in w for w in m.warnings)


# ----------------------------------------------------------------------------- bad input


def _err(text: str, name: str = "bad.plan") -> str:
    with pytest.raises(MissionError) as err:
        parse_mission_text(text, name)
    assert isinstance(err.value, ValueError)
    return str(err.value)


def _plan(items: list[dict[str, object]], home: list[object] | None = None) -> str:
    return json.dumps(
        {
            "fileType": "Plan",
            "mission": {"items": items, "plannedHomePosition": home or [HOME_LAT, HOME_LON, 488.0]},
        }
    )


def _wp(
    lat: object, lon: object, alt: object = 20, command: int = 16, frame: int = 3
) -> dict[str, object]:
    return {
        "type": "SimpleItem",
        "command": command,
        "frame": frame,
        "params": [0, 0, 0, None, lat, lon, alt],
    }


def test_bad_not_json() -> None:
    msg = _err("this is { not json", "x.plan")
    assert "x.plan" in msg and "not JSON" in msg and "QGC WPL" in msg


def test_bad_no_items() -> None:
    msg = _err(_plan([]))
    assert "no items" in msg and "mission.items" in msg
    assert "no items" in _err("QGC WPL 110\n", "w.waypoints")


def test_bad_nan_and_out_of_range_coordinates() -> None:
    msg = _err(_plan([_wp(HOME_LAT, HOME_LON), _wp(float("nan"), HOME_LON)]))
    assert "mission.items[1]" in msg and "latitude" in msg and "nan" in msg
    msg = _err(_plan([_wp(HOME_LAT, 181.5)]))
    assert "mission.items[0]" in msg and "longitude" in msg and "181.5" in msg
    text = wpl([(16, 3, 0, 0, 0, 0, 95.0, HOME_LON, 10)])
    msg = _err(text, "w.waypoints")
    assert "line 3 (seq 1)" in msg and "latitude" in msg
    msg = _err("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tabc\t8.5\t488\t1\n", "w.waypoints")
    assert "line 2" in msg and "field latitude" in msg and "'abc'" in msg


def test_bad_altitude_below_home() -> None:
    msg = _err(_plan([_wp(HOME_LAT, HOME_LON, 20), _wp(HOME_LAT, HOME_LON, -12)]))
    assert "mission.items[1]" in msg and "below home" in msg and "altitude" in msg
    # AMSL below the home altitude
    msg = _err(_plan([_wp(HOME_LAT, HOME_LON, 470.0, frame=0)]))
    assert "below home" in msg and "-18.0" in msg


def test_bad_no_navigation_items() -> None:
    camera = {"type": "SimpleItem", "command": 206, "frame": 2, "params": [25, 0, 1, 0, 0, 0, 0]}
    msg = _err(_plan([camera, camera]))
    assert "no navigation item" in msg


def test_bad_file_over_size_limit(tmp_path: Path) -> None:
    big = tmp_path / "big.plan"
    big.write_text(_plan([_wp(HOME_LAT, HOME_LON)] * 40))
    with pytest.raises(MissionError, match=r"big\.plan.*larger than the 1000 byte limit"):
        read_mission_file(big, max_bytes=1000)
    huge = tmp_path / "huge.waypoints"
    huge.write_bytes(b"QGC WPL 110\n" + b" " * 5_000_001)
    with pytest.raises(MissionError, match="larger than the 5000000 byte limit"):
        read_mission_file(huge)
    with pytest.raises(MissionError, match="cannot read"):
        read_mission_file(tmp_path / "missing.plan")


def test_bad_infinite_and_dangling_do_jump() -> None:
    lat, lon = offset(20.0, 0.0)
    rows = [
        (22, 3, 0, 0, 0, 0, 0, 0, 10),
        (16, 3, 0, 0, 0, 0, lat, lon, 10),
        (177, 3, 2, -1, 0, 0, 0, 0, 0),
    ]
    msg = _err(wpl(rows), "loop.waypoints")
    assert (
        "loop.waypoints" in msg and "line 5 (seq 3)" in msg and "param2" in msg and "forever" in msg
    )
    rows[-1] = (177, 3, 42, 2, 0, 0, 0, 0, 0)
    assert "target 42" in _err(wpl(rows), "loop.waypoints")


def test_bad_amsl_without_home_altitude() -> None:
    msg = _err(_plan([_wp(HOME_LAT, HOME_LON, 500.0, frame=0)], home=[HOME_LAT, HOME_LON, None]))
    assert "home altitude is unknown" in msg


def test_bad_structure_and_values() -> None:
    assert "not a QGroundControl plan" in _err("[1, 2]")
    assert "field command" in _err(
        _plan([{"type": "SimpleItem", "command": "x", "frame": 3, "params": [0] * 7}])
    )
    assert "params" in _err(
        _plan([{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0]}])
    )
    assert "frame 1" in _err(_plan([_wp(HOME_LAT, HOME_LON, 10, frame=1)]))
    assert "position is null" in _err(_plan([_wp(None, HOME_LON)]))
    assert math.isnan(
        parse_mission_text(_plan([_wp(HOME_LAT, HOME_LON)]), "ok.plan").items[0].params[3]
    )
