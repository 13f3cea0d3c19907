"""End to end with real parts: simulator process -> MAVLink/UDP -> MAVSDK in the server
process -> estimator -> WebSocket, and the flight the server recorded in its database.

* The live values equal an independent ``OnlineEstimator`` replay of the telemetry the
  server recorded (``GET /api/flights/{id}``).
* Killing the simulator marks the vehicle stale within 3 s; restarting it resumes the
  estimate with the same estimator.
"""

from __future__ import annotations

import asyncio
import json
import time

import pytest
import websockets

from app.core.mission.parse import mission_from_native
from app.profiles import load_vehicle
from tests.live.procs import SimProcess, builtin_vehicle_id, collect
from tests.live_replay import assert_matches_replay, estimate_keys, replay_samples
from tests.sim_link import free_port as free_udp_port
from tests.sim_link import run_async

SPEEDUP = 10.0
CONTRACT_KEYS = {"soc_ekf", "flight_time_margin_s", "energy_required_j", "feasible", "link",
                 "mission_seq", "time_s"}  # fmt: skip


@pytest.mark.flaky(reruns=2)  # real processes and UDP timing on a shared machine
def test_simulator_to_websocket_equals_a_replay_of_what_the_server_recorded(server):
    client = server.client()
    vid = builtin_vehicle_id(client)
    port = free_udp_port()
    r = client.post(f"/api/vehicles/{vid}/connect", json={"url": f"udpin://127.0.0.1:{port}"})
    assert r.status_code == 200, r.text
    flight_id = r.json()["flight_id"]
    sim = SimProcess(port, speedup=SPEEDUP, seed=4)
    try:
        msgs = run_async(
            collect(
                f"{server.ws_base}/ws/vehicles/{vid}",
                lambda m: sum(x["soc_ekf"] is not None for x in m) >= 30
                and m[-1]["mission_seq"] >= 8,
                60, "30 estimates up to mission item 8",
            )
        )  # fmt: skip
        live = client.get(f"/api/vehicles/{vid}/live")
        assert live.status_code == 200
        last = live.json()
        assert CONTRACT_KEYS <= set(last)
        assert last["link"] == "live" and isinstance(last["feasible"], bool)
        assert last["seq"] >= msgs[-1]["seq"]
    finally:
        sim.kill()
    assert client.post(f"/api/vehicles/{vid}/disconnect").status_code == 200
    assert client.post(f"/api/vehicles/{vid}/disconnect").status_code == 404

    est = [m for m in msgs if m["soc_ekf"] is not None]
    assert all(CONTRACT_KEYS <= set(m) for m in est)
    assert all(m["flight_id"] == flight_id and m["vehicle_id"] == str(vid) for m in msgs)
    # >= 2 Hz per vehicle (wall), from the first estimate to the last
    span = est[-1]["wall_time"] - est[0]["wall_time"]
    assert len(est) >= 2 * span - 1
    flights = client.get("/api/flights", params={"vehicle_id": vid}).json()
    assert flights[0]["id"] == flight_id and flights[0]["state"] == "ended"
    flight = client.get(f"/api/flights/{flight_id}").json()
    assert flight["n_samples"] == len(flight["samples"]) > 50
    assert [s["k"] for s in flight["samples"]] == list(range(flight["n_samples"]))
    assert flight["n_estimates"] == len(flight["estimates"]) >= len(msgs)
    mission = mission_from_native(flight["mission"])
    vehicle = load_vehicle("paper-hexarotor")
    expected = replay_samples(
        flight["samples"], vehicle, soc0=flight["soc0"],
        sample_period_s=flight["sample_period_s"], mission=mission,
        at=estimate_keys(est),
    )  # fmt: skip
    assert assert_matches_replay(est, expected) == len(est)
    # what was streamed is what was stored
    stored = {m["seq"]: m for m in flight["estimates"]}
    assert all(stored[m["seq"]]["flight_time_margin_s"] == m["flight_time_margin_s"] for m in est)
    down = client.get(f"/api/flights/{flight_id}", params={"max_points": 10}).json()
    assert 5 <= len(down["samples"]) <= 10 and len(down["estimates"]) <= 10


@pytest.mark.flaky(reruns=2)  # real processes and UDP timing on a shared machine
def test_killing_the_simulator_is_stale_within_3_s_and_a_restart_resumes(server):
    client = server.client()
    vid = builtin_vehicle_id(client)
    port = free_udp_port()
    assert (
        client.post(
            f"/api/vehicles/{vid}/connect", json={"url": f"udpin://127.0.0.1:{port}"}
        ).status_code
        == 200
    )

    async def scenario():
        sim = SimProcess(port, speedup=SPEEDUP, seed=5)
        marks: dict[str, float] = {}
        out: list[dict] = []
        try:
            async with websockets.connect(f"{server.ws_base}/ws/vehicles/{vid}") as ws:

                async def until(pred, timeout_s, what):
                    end = time.monotonic() + timeout_s
                    while time.monotonic() < end:
                        try:
                            m = json.loads(
                                await asyncio.wait_for(ws.recv(), end - time.monotonic())
                            )
                        except TimeoutError:
                            break
                        out.append(m)
                        if pred(m):
                            return m
                    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")

                await until(lambda m: m["soc_ekf"] is not None and m["link"] == "live", 40,
                            "a live estimate")  # fmt: skip
                sim.kill()
                marks["killed"] = time.monotonic()
                stale = await until(lambda m: m["link"] == "stale", 5, "a stale estimate")
                marks["stale"] = time.monotonic()
                sim = SimProcess(port, speedup=SPEEDUP, seed=6)
                marks["restarted"] = time.monotonic()
                resumed = await until(
                    lambda m: m["link"] == "live" and m["sample_index"] > stale["sample_index"] + 5,
                    40, "the estimate to resume",
                )  # fmt: skip
                marks["resumed"] = time.monotonic()
        finally:
            sim.kill()
        return marks, stale, resumed, out

    marks, stale, resumed, _out = run_async(scenario())
    assert marks["stale"] - marks["killed"] < 3.0
    assert stale["verdict"] == "UNKNOWN" and "stale" in stale["reason"]
    assert resumed["soc_ekf"] is not None and resumed["flight_id"] == stale["flight_id"]
    # a decided verdict, not the stale UNKNOWN; the restarted simulator sits on the ground
    # after the first one had flown, which the phases read as landed when it is seen first
    # (a reboot starting a new flight is issue 18's, not done)
    assert resumed["verdict"] in ("GO", "CAUTION", "NO-GO", "LANDED")
    status = client.get("/api/live").json()
    assert any(s["vehicle_id"] == str(vid) and s["connected"] for s in status["sessions"])
    print(
        f"stale {marks['stale'] - marks['killed']:.2f} s after the kill; resumed "
        f"{marks['resumed'] - marks['restarted']:.2f} s after the restart"
    )
