"""``flightmargin fit-flight`` and ``make-vehicle --flight-model``: from logs to evaluate."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.sim.training import VALIDATION_MISSION_FILE

REPO = Path(__file__).resolve().parents[2]
PLAN = REPO / "app" / "sim" / "missions" / VALIDATION_MISSION_FILE
REAL_ULOG = REPO / "tests" / "data" / "logs" / "px4-real-esc_status_log.ulg"


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def ardupilot_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("flights")
    logs = []
    for seed in (1, 2):
        path = d / f"ardu-{seed}.csv"
        status, out, _ = _run(
            ["sim", "validation", "--navigator", "ardupilot", "--offline", "--log", str(path),
             "--seed", str(seed)]
        )  # fmt: skip
        assert status == 0 and "mission_complete" in out
        logs.append(path)
    return logs


def test_fit_make_vehicle_evaluate(ardupilot_logs: list[Path], tmp_path: Path) -> None:
    model = tmp_path / "flight.json"
    status, out, _ = _run(
        ["fit-flight", *map(str, ardupilot_logs), "--mission", str(PLAN), "--out", str(model)]
    )
    assert status == 0, out
    assert "flight model from 2 flight(s) (2 with their mission)" in out
    d = json.loads(model.read_text())
    assert d["kind"] == "flightmargin.flight_model/1"
    # ArduCopter's LAND_SPEED, measured; the refinement may trade it for the time of the
    # whole landing leg (its deceleration), within the bounds
    assert d["source"]["first_estimates"]["land_speed_mps"] == pytest.approx(0.5, rel=0.05)
    assert 0.3 < d["land_speed_mps"] < 0.7
    assert d["source"]["refined"]["refined"]
    vehicle = tmp_path / "ardu.json"
    status, out, _ = _run(["make-vehicle", "--out", str(vehicle), "--flight-model", str(model)])
    assert status == 0 and "flight model: fitted on 2 flight(s)" in out
    assert "flight_model" in json.loads(vehicle.read_text())
    _, with_model, _ = _run(["evaluate", str(PLAN), "--vehicle", str(vehicle), "--json"])
    _, without, _ = _run(["evaluate", str(PLAN), "--json"])
    a, b = json.loads(with_model), json.loads(without)
    assert a["flight_model"]["fitted"] and not b["flight_model"]["fitted"]
    # The ArduPilot-like navigator flies this mission in ~463 s; the PX4-like default says 375.
    assert 440 < a["mission_time_s"] < 510
    assert b["mission_time_s"] < 400
    assert a["mission_time_band_s"][0] < 463 < a["mission_time_band_s"][1]


def test_log_without_mission_progress_is_read_along_its_track(tmp_path: Path) -> None:
    # Until issue 21 this log was refused ("no flight with mission progress"): it has no
    # mission_result, but its track holds a route (6 items: take-off, 4 corners, landing).
    status, out, err = _run(["fit-flight", str(REAL_ULOG), "--out", str(tmp_path / "f.json")])
    assert status == 0, err
    assert "1 of them read along the route of their own track" in out
    assert "no mission progress; 6 items read along the route of its track" in out
    assert "legs at the measured speeds" in out
    d = json.loads((tmp_path / "f.json").read_text())
    assert d["source"]["from_track"] == 1


def test_m100_flights_are_fitted_along_their_tracks(tmp_path: Path) -> None:
    """Real DJI Matrice 100 flights (shared data, tests/m100.py): no mission progress, the
    programmed speed from parameters.csv (12 m/s, reached at about 0.97 of it)."""
    from tests.m100 import m100_file

    logs = [str(m100_file(n)) for n in (83, 141)]
    status, out, err = _run(["fit-flight", *logs, "--out", str(tmp_path / "m100.json")])
    assert status == 0, err
    assert out.count("legs at 12 m/s (programmed)") == 2
    d = json.loads((tmp_path / "m100.json").read_text())
    assert d["source"]["from_track"] == 2
    # the M100 climbs at about 3 m/s (its own rate, measured on the track) and flies 12 m/s
    # legs a little slower than programmed (83: 9.5-9.8 m/s, 141: 10.7-11.7 m/s)
    first = d["source"]["first_estimates"]
    assert 2.2 < first["takeoff_speed_mps"] < 3.6
    assert 0.75 < d["speed_ratio"] < 1.02
    # each flight's own route timed by the model within 10 %
    assert max(abs(e) for e in d["residuals"]["flight_time_rel_errors"]) < 0.10
    status, _, err = _run(["fit-flight", logs[0], "--speed-mps", "-1"])
    assert status == 2 and "--speed-mps must be in (0, 100] m/s" in err


def test_mission_count_must_match(ardupilot_logs: list[Path]) -> None:
    status, _, err = _run(
        ["fit-flight", *map(str, ardupilot_logs), "--mission", str(PLAN), "--mission", str(PLAN),
         "--mission", str(PLAN)]
    )  # fmt: skip
    assert status == 2 and "one mission for all logs or one per log" in err


def test_make_vehicle_refuses_a_bad_flight_model(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"kind": "flightmargin.flight_model/1", "speed_ratio": 9.0}))
    status, _, err = _run(
        ["make-vehicle", "--out", str(tmp_path / "v.json"), "--flight-model", str(bad)]
    )
    assert status == 2 and "speed_ratio" in err
    assert not (tmp_path / "v.json").exists()


def _with_cmd_mission(tmp_path: Path) -> tuple[Path, list[tuple[float, float, float]]]:
    """The mechanical-failure DataFlash log (ArduCopter 3.1, text) with a mission in its CMD
    messages, as ArduPilot logs an upload (one burst, before arming): take-off, the turning
    points of its own track (so that the flight flew it), land. The original log carries
    only the home item."""
    from app.core.mission.from_track import route_from_track
    from app.logs import load_flight_log

    src = REPO / "tests" / "data" / "logs" / "ardupilot-copter-mechanical_fail.log"
    rec = load_flight_log(src)
    r = route_from_track(rec["time_s"], rec["lat_deg"], rec["lon_deg"], rec["alt_m"],
                         rec["v_h_mps"], rec["in_air"] == 1)  # fmt: skip
    points = [(w.lat_deg, w.lon_deg, w.alt_rel_m) for w in r.waypoints]
    # FMT CMD: BBBBBeLL CTot,CNum,CId,COpt,Prm1,Alt,Lat,Lng
    tot = len(points) + 3
    rows = [f"CMD, {tot}, 0, 16, 0, 0, 0.00, {r.home_lat_deg:.7f}, {r.home_lon_deg:.7f}",
            f"CMD, {tot}, 1, 22, 0, 0, {r.takeoff_alt_m:.2f}, 0.0000000, 0.0000000"]  # fmt: skip
    for k, (lat, lon, alt) in enumerate(points, start=2):
        rows.append(f"CMD, {tot}, {k}, 16, 0, 0, {alt:.2f}, {lat:.7f}, {lon:.7f}")
    rows.append(f"CMD, {tot}, {tot - 1}, 21, 0, 0, 0.00, {r.land_lat_deg:.7f}, "
                f"{r.land_lon_deg:.7f}")  # fmt: skip
    lines = src.read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("CMD,"))
    lines[at : at + 1] = rows
    out = tmp_path / "with-mission.log"
    out.write_text("\n".join(lines) + "\n")
    return out, points


def test_fit_flight_reads_the_mission_in_ardupilot_cmd_messages(tmp_path: Path) -> None:
    from app.core.mission.parse import mission_from_dataflash_cmd
    from app.logs import load_flight_log

    log, points = _with_cmd_mission(tmp_path)
    rec = load_flight_log(log)
    rows = rec.metadata["mission_cmd"]
    assert [r["command"] for r in rows] == [16, 22, *[16] * len(points), 21]
    mission = mission_from_dataflash_cmd(rows, log.name)
    wps = [it for it in mission.items if it.command == 16]
    assert len(wps) == len(points)
    for it, (lat, lon, alt) in zip(wps, points, strict=True):
        assert it.lat_deg == pytest.approx(lat, abs=1e-6)
        assert it.lon_deg == pytest.approx(lon, abs=1e-6)
        assert it.alt_rel_m == pytest.approx(alt, abs=0.01)
    # no MISE and the CMD rows are an upload burst before arming: no mission progress, so the
    # progress is read where the track passes the mission's items
    assert not np.any(rec["mission_seq"] >= 0)
    status, out, err = _run(["fit-flight", str(log), "--out", str(tmp_path / "f.json")])
    assert status == 0, err
    assert f"mission read from its CMD messages ({len(points) + 2} items)" in out
    assert "no mission progress; read where the track passes the items" in out
    d = json.loads((tmp_path / "f.json").read_text())
    assert d["source"]["with_mission"] == 1 and d["source"]["from_track"] == 0
