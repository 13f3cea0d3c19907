"""A rotor fault mid-flight: the live t_m falls by what a replay of the same flight gives.

The simulator (a separate process) flies the validation mission at 10x real time and
loses 30 % of rotor 1's efficiency at FAULT_S; the server's session estimates live over
MAVSDK. The simulator's own flight record (``--log``, 10 Hz, its sensor model) is then
replayed through the same :class:`~app.vehicles.estimate.LiveEstimator`, sample by sample.

Stated bound: from DELAY_S after the fault (three e~_p windows of 5 s), the mean live
t_m over WINDOW_S falls against the WINDOW_S before the fault by the replay's fall,
within TOLERANCE_S. t_m follows e~_p, a 5 s moving average, so single values swing by
tens of seconds in both; window means compare the persistent change, which is the
paper's point (Section 4.3).
"""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
import websockets

from app.core.mission.parse import mission_from_native
from app.logs.csv_record import read_record_csv
from app.profiles import load_vehicle
from app.vehicles.estimate import LiveEstimator
from app.vehicles.session import record_samples
from tests.live.procs import SimProcess, builtin_vehicle_id
from tests.sim_link import free_port as free_udp_port

FAULT_S = 150.0
DELAY_S = 15.0
WINDOW_S = 60.0
TOLERANCE_S = 40.0


def _drop(times, margins):
    t, m = np.asarray(times, float), np.asarray(margins, float)
    before = m[(t >= FAULT_S - WINDOW_S) & (t < FAULT_S)]
    after = m[(t >= FAULT_S + DELAY_S) & (t < FAULT_S + DELAY_S + WINDOW_S)]
    assert before.size >= 5 and after.size >= 5, (before.size, after.size)
    return float(np.mean(after) - np.mean(before))


def test_rotor_fault_live_margin_falls_as_the_replay_of_the_same_flight(server, tmp_path):
    client = server.client()
    vid = builtin_vehicle_id(client)
    port = free_udp_port()
    assert (
        client.post(
            f"/api/vehicles/{vid}/connect", json={"url": f"udpin://127.0.0.1:{port}"}
        ).status_code
        == 200
    )
    log_csv = tmp_path / "flight.csv"

    async def fly():
        sim = SimProcess(
            port, speedup=10.0, seed=3, log_csv=log_csv,
            extra=("--fault", f"rotor-efficiency=0.7@{FAULT_S:g}"),
        )  # fmt: skip
        out = []
        try:
            async with websockets.connect(f"{server.ws_base}/ws/vehicles/{vid}") as ws:
                end = time.monotonic() + 120
                while sim.proc.poll() is None:
                    assert time.monotonic() < end, "the simulated flight did not end in 120 s"
                    try:
                        out.append(json.loads(await asyncio.wait_for(ws.recv(), 0.5)))
                    except TimeoutError:
                        pass
        finally:
            sim.kill()
        return out

    msgs = asyncio.run(fly())
    live = [m for m in msgs if m["flight_time_margin_s"] is not None and m["link"] == "live"]
    live_drop = _drop(
        [m["vehicle_time_s"] for m in live], [m["flight_time_margin_s"] for m in live]
    )

    record = read_record_csv(log_csv)
    vehicle = load_vehicle("paper-hexarotor")
    mission = client.get(f"/api/flights/{live[-1]['flight_id']}", params={"limit": 1}).json()
    est = LiveEstimator(vehicle)
    est.set_mission(mission_from_native(mission["mission"]))
    times, margins = [], []
    lo, hi = FAULT_S - WINDOW_S, FAULT_S + DELAY_S + WINDOW_S
    for k, s in enumerate(record_samples(record)):
        est.feed(s)
        # one estimate per vehicle second in the windows (the live ones come every ~5 s)
        if est.online is not None and k % 10 == 0 and lo <= s.vehicle_time_s < hi:
            m = est.estimate()
            times.append(s.vehicle_time_s)
            margins.append(m["flight_time_margin_s"])
    replay_drop = _drop(times, margins)
    print(f"t_m change after the fault: live {live_drop:+.1f} s, replay {replay_drop:+.1f} s")
    assert replay_drop < -30.0, f"the fault should cost margin: replay {replay_drop:+.1f} s"
    assert abs(live_drop - replay_drop) <= TOLERANCE_S, (
        f"live t_m changed by {live_drop:+.1f} s, the replay of the same flight by "
        f"{replay_drop:+.1f} s (tolerance {TOLERANCE_S:g} s)"
    )
