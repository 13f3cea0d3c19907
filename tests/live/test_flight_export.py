"""A flight recorded over real MAVSDK replays offline to the same figures (issue 18), and
its report puts the pre-flight prediction beside what was flown (issue 20).

Simulator process -> MAVLink/UDP -> MAVSDK in a server process -> recorded flight; then
``GET /api/flights/{id}/record.csv``, and that file through the code ``monitor --replay``
runs (:func:`app.vehicles.session.record_samples` into a ``LiveEstimator``), through
``flightmargin replay`` and ``flightmargin train-power``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from app.core.mission.parse import mission_from_native
from app.logs.csv_record import read_record_csv
from app.profiles import load_vehicle
from app.vehicles.estimate import LiveEstimator
from app.vehicles.session import record_samples
from tests.live.procs import ROOT, SimProcess, builtin_vehicle_id, collect
from tests.live_replay import KEYS
from tests.sim_link import free_port as free_udp_port
from tests.sim_link import run_async

PLAN = ROOT / "tests" / "data" / "missions" / "MAVSDK__qgroundcontrol_sample.plan"
SPEEDUP = 5.0


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app", *args], cwd=ROOT, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip


@pytest.mark.flaky(reruns=2)  # real processes and UDP timing on a shared machine
def test_a_recorded_flight_exports_replays_to_the_live_figures_and_reports(server, tmp_path):
    client = server.client()
    vid = builtin_vehicle_id(client)
    mission = client.post("/api/missions", files={"file": (PLAN.name, PLAN.read_bytes())})
    assert mission.status_code == 201, mission.text
    ev = client.post(
        f"/api/missions/{mission.json()['id']}/evaluations", json={"vehicle_id": vid, "soc0": 1.0}
    )
    assert ev.status_code == 201, ev.text
    evaluation = ev.json()
    port = free_udp_port()
    r = client.post(
        f"/api/vehicles/{vid}/connect",
        json={"url": f"udpin://127.0.0.1:{port}", "evaluation_id": evaluation["id"]},
    )
    assert r.status_code == 200, r.text
    flight_id = r.json()["flight_id"]
    sim = SimProcess(port, speedup=SPEEDUP, seed=3, mission=str(PLAN))
    try:
        msgs = run_async(
            collect(
                f"{server.ws_base}/ws/vehicles/{vid}",
                lambda m: bool(m) and m[-1].get("flight_ended") is True,
                240, "the flight to end (landed and disarmed)",
            )
        )  # fmt: skip
        # a few more samples at the simulator's stopped clock: the repeated times
        run_async(
            collect(f"{server.ws_base}/ws/vehicles/{vid}", lambda m: len(m) >= 3, 30, "3 more")
        )
    finally:
        sim.kill()
    assert client.post(f"/api/vehicles/{vid}/disconnect").status_code == 200
    assert msgs

    # ------------------------------------------------------------------ the export
    got = client.get(f"/api/flights/{flight_id}/record.csv")
    assert got.status_code == 200, got.text
    assert got.headers["content-type"].startswith("text/csv")
    path = tmp_path / "flight.csv"
    path.write_bytes(got.content)
    record = read_record_csv(path)
    meta = record.metadata
    assert meta["autopilot"] == "PX4" and meta["flight_id"] == flight_id
    assert meta["evaluation_id"] == evaluation["id"]
    flight = client.get(f"/api/flights/{flight_id}").json()
    assert meta["samples_recorded"] == flight["n_samples"]
    assert meta["samples_repeated_time"] > 0  # the simulator's clock stopped after landing
    assert len(record) == flight["n_samples"] - meta["samples_repeated_time"]

    # ------------------------------------------------------------------ monitor --replay's path
    vehicle = load_vehicle("paper-hexarotor")
    est = LiveEstimator(vehicle)  # SoC_0 from the first battery sample, as live
    est.set_mission(mission_from_native(meta["mission"]), len(meta["mission"]["items"]))
    samples = record_samples(record)
    k_of = [int(k) for k in record["sample_k"]]
    first_repeat = next(
        (j for j, k in enumerate(k_of) if k != j), len(k_of)
    )  # before it, the export is the recording sample for sample
    live = {
        m["sample_index"]: m
        for m in flight["estimates"]
        if m["mission_items"] > 0 and 0 <= m["sample_index"] < first_repeat
    }
    assert len(live) > 20
    checked = 0
    for j, s in enumerate(samples[:first_repeat]):
        est.feed(s)
        if j in live:
            mine = est.estimate()
            for key in KEYS:
                a, b = live[j][key], mine[key]
                if a is None or b is None:
                    assert a is None and b is None, f"sample {j}: {key} live {a} replay {b}"
                    continue
                assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), (
                    f"sample {j}: {key} live {a} replay {b}"
                )
            assert live[j]["phase"] == mine["phase"]
            checked += 1
    assert checked == len(live)
    assert est.soc0 == meta["soc0"]
    # the landing is in the export: the last sample of the stopped instant
    assert record["in_air"][-1] == 0 and record["armed"][-1] == 0

    # ------------------------------------------------------------------ flightmargin replay
    out = _cli("replay", str(path), "--vehicle", "paper-hexarotor", "--json")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["prediction_source"] == "mission profile"  # the mission from the record
    assert abs(rep["soc"]["soc0"] - meta["soc0"]) < 0.01
    # the waypoints of the replay against the live estimate at the same sample
    in_flight = {
        m["sample_index"]: m
        for m in flight["estimates"]
        if m["phase"] == "in flight" and m["mission_items"] > 0
    }
    t_live = {round(samples[k].time_s, 6): m for k, m in in_flight.items() if k < len(samples)}
    t0 = float(record["time_s"][0])
    for row in rep["timeline"]:
        assert row["margin_s"] < 2000, row  # not the 5884 s of the ArduPilot numbering
    close = [
        (row, t_live[key])
        for row in rep["timeline"]
        if (key := round(row["time_s"] - t0, 6)) in t_live
    ]
    for row, m in close:
        assert (
            abs(row["margin_s"] - m["flight_time_margin_s"])
            <= 0.15 * abs(m["flight_time_margin_s"]) + 15
        ), (row, m["flight_time_margin_s"])

    # ------------------------------------------------------------------ train-power takes it
    model = tmp_path / "model.json"
    import shutil

    shutil.copy(path, "/tmp/fr_dbg.csv")
    out = _cli(
        "train-power",
        str(path),
        "--out",
        str(model),
        "--particles",
        "6",
        "--iterations",
        "5",
        "--no-progress",
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(model.read_text())

    # ------------------------------------------------------------------ the report
    rep = client.get(f"/api/flights/{flight_id}/report")
    assert rep.status_code == 200, rep.text
    report = rep.json()
    assert report["evaluation"]["id"] == evaluation["id"]
    assert report["evaluation"]["matched"] == "named at connect"
    assert report["predicted"]["flight_time_margin_s"] == evaluation["flight_time_margin_s"]
    flown = report["flown"]
    assert flown["flight_time_s"] > 60 and flown["energy_j"] > 0
    assert 0 < flown["soc_landing"] < meta["soc0"]
    assert flown["margin_left_s"] > 0
    assert set(report["comparison"]) == {"energy", "time", "margin"}
    assert len(report["live"]) == flight["n_estimates"]
