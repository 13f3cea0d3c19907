"""Vehicles behind one port (a MAVLink router): one MAVSDK link, told apart by system id.

Two simulated vehicles, system ids 1 and 2, send to the same UDP port; two sessions listen
on ``udpin://127.0.0.1:PORT?sysid=1`` and ``?sysid=2``. Each must get its own vehicle's
telemetry and mission (the estimates equal a replay of what each one fed), and the pair
must cost one link of :data:`app.vehicles.session.MAX_MAVLINK_LINKS`.
"""

from __future__ import annotations

import asyncio

import pytest

from app.profiles import load_vehicle
from app.vehicles import session as session_mod
from app.vehicles.bridge import ThreadBridge
from app.vehicles.session import (
    MavsdkLink,
    VehicleLinkError,
    VehicleSession,
    check_vehicle_url,
    split_system_id,
)
from tests.live_replay import session_matches_replay
from tests.sim_link import (
    VehicleRunner,
    free_port,
    run_async,
    validation_vehicle,
    wait_until,
)

VEHICLE = load_vehicle("paper-hexarotor")


def test_the_system_id_in_the_url():
    assert split_system_id("udpin://127.0.0.1:14550") == ("udpin://127.0.0.1:14550", None)
    assert split_system_id("udpin://127.0.0.1:14550?sysid=7") == ("udpin://127.0.0.1:14550", 7)
    assert check_vehicle_url("udpin://127.0.0.1:14550?sysid=7").endswith("?sysid=7")
    for bad in ("?sysid=0", "?sysid=256", "?sysid=x", "?port=3"):
        with pytest.raises(ValueError, match="sysid=N"):
            check_vehicle_url("udpin://127.0.0.1:14550" + bad)


def test_two_vehicles_on_one_port_each_get_their_own_estimate():
    port = free_port()
    base_links = session_mod.mavlink_links_open()

    async def main():
        # different missions' timing: seed and speed differ, so the two records differ
        vehicles = [
            validation_vehicle(port, sysid=1, seed=11, speedup=8.0),
            validation_vehicle(port, sysid=2, seed=12, speedup=10.0),
        ]
        out = {}
        sessions = {}
        for sysid in (1, 2):
            est, samples = [], []
            out[sysid] = (est, samples)
            sessions[sysid] = VehicleSession(
                str(sysid), VEHICLE, url=f"udpin://127.0.0.1:{port}?sysid={sysid}",
                on_estimate=est.append, on_sample=lambda k, s, samples=samples: samples.append(s),
            )  # fmt: skip
        with VehicleRunner(vehicles):
            for s in sessions.values():
                await s.start()
            links_while = session_mod.mavlink_links_open()
            for sysid, s in sessions.items():
                await wait_until(lambda s=s: s.estimator.mission_items, 20, f"mission of {sysid}")
                await wait_until(lambda sysid=sysid: len(out[sysid][1]) >= 60, 30, "60 samples")
            await asyncio.sleep(1.0)
            # a system taken by a running session is refused to another, not shared
            loop = asyncio.get_running_loop()
            third = MavsdkLink(
                f"udpin://127.0.0.1:{port}?sysid=1", loop=loop, bridge=ThreadBridge(loop, 16),
                on_event=lambda *_: None, rate_hz=10.0,
            )  # fmt: skip
            with pytest.raises(VehicleLinkError, match="another vehicle's session"):
                third.open()
            third.close()
            for s in sessions.values():
                await s.stop()
        return sessions, out, links_while

    sessions, out, links_while = run_async(asyncio.wait_for(main(), 120))
    assert links_while == base_links + 1  # one link for both
    assert session_mod.mavlink_links_open() == base_links  # released with the last user
    first = {}
    for sysid, s in sessions.items():
        est, samples = out[sysid]
        assert s.estimator.mission_items == 50
        live = [m for m in est if m["soc_ekf"] is not None]
        assert len(live) >= 5
        assert session_matches_replay(live, samples, VEHICLE, s.estimator) == len(live)
        first[sysid] = [(x.time_s, x.v_h_mps, x.voltage_v) for x in samples[:40]]
    # each session saw its own vehicle: their telemetry differs (other seeds and speeds)
    assert first[1] != first[2]


def test_one_session_per_system_of_a_shared_port():
    url = f"udpin://127.0.0.1:{free_port()}?sysid=3"

    async def run() -> None:
        loop = asyncio.get_running_loop()
        links = [
            MavsdkLink(url, loop=loop, bridge=ThreadBridge(loop, 16),
                       on_event=lambda *_: None, rate_hz=10.0)
            for _ in range(3)
        ]  # fmt: skip
        a, b, c = links
        a.open()
        try:
            with pytest.raises(VehicleLinkError, match=r"system 3 .* another vehicle's session"):
                b.open()
            a.close()  # the system is free again, and the shared instance gone
            assert session_mod.mavlink_links_open() == base
            c.open()
        finally:
            for link in links:
                link.close()

    base = session_mod.mavlink_links_open()
    run_async(run())
    assert session_mod.mavlink_links_open() == base
