"""Scale-out: two server processes on one PostgreSQL database and a real redis-server.

The vehicle's session runs in process A; a browser connected to process B sees its
estimates on ``/ws/vehicles/{id}`` and ``/ws/fleet``, and ``GET /api/vehicles/{id}/live``
on B returns them.
"""

from __future__ import annotations

import asyncio
import json
import time

import websockets

from tests.live.procs import ServerProcess, SimProcess, builtin_vehicle_id
from tests.sim_link import free_port as free_udp_port
from tests.sim_link import run_async


def test_a_browser_on_process_b_sees_the_vehicle_process_a_holds(
    tmp_path, postgres_server, redis_server
):
    url = postgres_server.create_database("live_two_processes")
    # A database index of its own: earlier tests on this redis-server leave their vehicles'
    # last estimates under the same keys, which /ws/fleet would replay on connect.
    redis_url = redis_server.url.rsplit("/", 1)[0] + "/9"
    env = {"DATABASE_URL": url, "REDIS_URL": redis_url, "FLIGHTMARGIN_API_TOKEN": ""}
    a = ServerProcess(env, tmp_path / "a.log")
    b = ServerProcess(env, tmp_path / "b.log")
    sim = None
    try:
        a.wait_ready()
        b.wait_ready()
        ca, cb = a.client(), b.client()
        vid = builtin_vehicle_id(ca)
        port = free_udp_port()
        r = ca.post(f"/api/vehicles/{vid}/connect", json={"url": f"udpin://127.0.0.1:{port}"})
        assert r.status_code == 200, r.text
        sim = SimProcess(port, speedup=10.0, seed=7)

        async def watch():
            async with (
                websockets.connect(f"{b.ws_base}/ws/vehicles/{vid}") as one,
                websockets.connect(f"{b.ws_base}/ws/fleet") as fleet,
            ):
                got_one, got_fleet = [], []
                end = time.monotonic() + 60
                while (
                    sum(m["soc_ekf"] is not None for m in got_one) < 5 or len(got_fleet) < 5
                ) and time.monotonic() < end:
                    for ws, out in ((one, got_one), (fleet, got_fleet)):
                        try:
                            out.append(json.loads(await asyncio.wait_for(ws.recv(), 0.5)))
                        except TimeoutError:
                            pass
                return got_one, got_fleet

        got_one, got_fleet = run_async(watch())
        assert sum(m["soc_ekf"] is not None for m in got_one) >= 5, (
            f"process B delivered {len(got_one)} estimates of the vehicle A holds"
        )
        assert len(got_fleet) >= 5
        assert all(m["vehicle_id"] == str(vid) for m in got_one + got_fleet)
        seqs = [m["seq"] for m in got_one]
        assert seqs == sorted(seqs)
        live_b = cb.get(f"/api/vehicles/{vid}/live")
        assert live_b.status_code == 200, live_b.text
        assert live_b.json()["seq"] >= got_one[0]["seq"]
        assert live_b.json()["flight_id"] == r.json()["flight_id"]
        # B holds no session itself: the estimates came over Redis
        assert cb.get("/api/live").json()["sessions"] == []
        assert cb.post(f"/api/vehicles/{vid}/disconnect").status_code == 404
        assert ca.post(f"/api/vehicles/{vid}/disconnect").status_code == 200
    finally:
        if sim is not None:
            sim.kill()
        a.stop()
        b.stop()
