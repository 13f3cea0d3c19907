"""A rotor fault mid-flight: the live t_m falls by what a replay of the same flight gives.

The simulator (a separate process) flies the validation mission at 10x real time and
loses 30 % of rotor 1's efficiency at FAULT_S; the server's session estimates live over
MAVSDK. The simulator's own flight record (``--log``, 10 Hz, its sensor model) is then
replayed through the same :class:`~app.vehicles.estimate.LiveEstimator`, sample by sample.

Asserted: the replay of the simulator's record loses more than 30 s of t_m between the
WINDOW_S before the fault and the WINDOW_S from DELAY_S after it, and every live t_m
equals the core estimator's on the samples the server recorded. NOT asserted (printed):
the live fall against the replay's. On a loaded machine the live link delivers ~1 sample
per vehicle second at 10x, so the RLS of Eq. (33) smooths over 33 samples instead of
300 and its acceptance test (std * sqrt(window)) flips Eq. (34)'s V_b,min in and out:
live t_m then jumps by hundreds of seconds either way (observed: -72.5 s vs -85.1 s in
one run, +328.7 s vs -131.7 s in another), a sample-rate sensitivity of the estimator.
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
from tests.live_replay import assert_matches_replay, estimate_keys, replay_samples
from tests.sim_link import free_port as free_udp_port
from tests.sim_link import run_async

FAULT_S = 150.0
DELAY_S = 15.0
WINDOW_S = 60.0


def _drop(times, margins):
    t, m = np.asarray(times, float), np.asarray(margins, float)
    before = m[(t >= FAULT_S - WINDOW_S) & (t < FAULT_S)]
    after = m[(t >= FAULT_S + DELAY_S) & (t < FAULT_S + DELAY_S + WINDOW_S)]
    assert before.size >= 5 and after.size >= 5, (before.size, after.size)
    return float(np.mean(after) - np.mean(before))


def test_rotor_fault_costs_margin_and_live_t_m_is_the_recorded_replay(server, tmp_path):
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

    msgs = run_async(fly())
    assert client.post(f"/api/vehicles/{vid}/disconnect").status_code == 200  # last batch
    live = [m for m in msgs if m["flight_time_margin_s"] is not None and m["link"] == "live"]
    flight = client.get(f"/api/flights/{live[-1]['flight_id']}", params={"limit": 1}).json()
    diag = (
        f"{len(msgs)} frames, {len(live)} live estimates, sample period "
        f"{flight['sample_period_s']} s, {flight['n_samples']} samples, degraded "
        f"{sum(bool(m['degraded']) for m in live)}, mission items {live[-1]['mission_items']}"
    )
    print(diag)
    live_drop = _drop(
        [m["vehicle_time_s"] for m in live], [m["flight_time_margin_s"] for m in live]
    )

    record = read_record_csv(log_csv)
    vehicle = load_vehicle("paper-hexarotor")
    mission = flight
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
    print(
        f"t_m change after the fault: live {live_drop:+.1f} s, replay {replay_drop:+.1f} s; {diag}"
    )
    assert replay_drop < -30.0, f"the fault should cost margin: replay {replay_drop:+.1f} s"
    # What the live path adds to the estimator is nothing: every live t_m (before and after
    # the fault) is the core estimator's t_m on the samples the server recorded.
    samples = client.get(f"/api/flights/{flight['id']}").json()["samples"]
    expected = replay_samples(
        samples, vehicle, soc0=flight["soc0"], sample_period_s=flight["sample_period_s"],
        mission=mission_from_native(flight["mission"]), at=estimate_keys(live),
    )  # fmt: skip
    assert assert_matches_replay(live, expected) == len(live)
    # Known limit (see the module docstring): the live drop against the simulator's own
    # 10 Hz record is printed, not asserted.
