"""The connect contract (issue 18): ``POST /api/vehicles/{id}/connect?sysid=N`` picks one
vehicle of several behind one port; a session without a system id may not take a port
others share; a refused connect stores no flight. A real server, real simulator processes,
real MAVSDK."""

from __future__ import annotations

import pytest

from tests.live.procs import SimProcess, builtin_vehicle_id, collect
from tests.sim_link import free_port as free_udp_port
from tests.sim_link import run_async


def _second_vehicle(client, vid: int, name: str) -> int:
    base = client.get(f"/api/vehicles/{vid}").json()
    body = {k: base[k] for k in ("battery_id", "power_model_id", "margin", "navigation",
                                 "mass_kg", "rotors")}  # fmt: skip
    r = client.post("/api/vehicles", json={**body, "name": name})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


@pytest.mark.flaky(reruns=2)  # real processes and UDP timing on a shared machine
def test_sysid_in_the_query_parts_two_vehicles_on_one_port(server):
    client = server.client()
    a = builtin_vehicle_id(client)
    b = _second_vehicle(client, a, "second-copter")
    c = _second_vehicle(client, a, "third-copter")
    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    sims = [SimProcess(port, speedup=8.0, seed=5, sysid=1),
            SimProcess(port, speedup=8.0, seed=6, sysid=2)]  # fmt: skip
    try:
        for vid, sysid in ((a, 1), (b, 2)):
            r = client.post(f"/api/vehicles/{vid}/connect?sysid={sysid}", json={"url": url})
            assert r.status_code == 200, r.text
            assert r.json()["url"] == f"{url}?sysid={sysid}"
        for vid, sysid in ((a, 1), (b, 2)):
            msgs = run_async(collect(
                f"{server.ws_base}/ws/vehicles/{vid}",
                lambda m: sum(x["sample_index"] is not None for x in m) >= 5, 60,
                f"telemetry of system {sysid}",
            ))  # fmt: skip
            assert all(m["vehicle_id"] == str(vid) for m in msgs)
        flights = len(client.get("/api/flights").json())
        # without a system id, the shared port is refused, and nothing is stored
        r = client.post(f"/api/vehicles/{c}/connect", json={"url": url})
        assert r.status_code == 422, r.text
        assert "sysid" in r.json()["message"] and r.json()["location"] == ["body", "url"]
        # the query and the URL disagreeing is refused where it is wrong
        r = client.post(f"/api/vehicles/{c}/connect?sysid=3", json={"url": f"{url}?sysid=4"})
        assert r.status_code == 422 and r.json()["location"] == ["query", "sysid"], r.text
        # a system already monitored is refused to another vehicle, and nothing is stored
        r = client.post(f"/api/vehicles/{c}/connect?sysid=1", json={"url": url})
        assert r.status_code == 422 and "another vehicle's session" in r.text, r.text
        assert len(client.get("/api/flights").json()) == flights
        assert client.get(f"/api/vehicles/{c}/live").status_code == 404
    finally:
        for s in sims:
            s.kill()
        for vid in (a, b):
            client.post(f"/api/vehicles/{vid}/disconnect")
