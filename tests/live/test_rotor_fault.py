"""A rotor fault mid-flight: the live t_m falls by what a replay of the same flight gives.

The simulator (a separate process) flies the validation mission at 10x real time and
loses 30 % of rotor 1's efficiency at FAULT_S; the server's session estimates live over
MAVSDK. The simulator's own flight record (``--log``, 10 Hz, its sensor model) is then
replayed through the same :class:`~app.vehicles.estimate.LiveEstimator`, sample by sample.

Asserted, with the fall measured as the mean t_m over the WINDOW_S from DELAY_S after the
fault less the mean over the WINDOW_S before it:

* the replay of the simulator's record loses more than 30 s of t_m;
* the live fall is the replay's within TOLERANCE_S, the replay estimated at the vehicle
  times of the live estimates (the live link delivers ~1 sample per vehicle second at
  10x, the record 10);
* every live t_m equals the core estimator's on the samples the server recorded.

The second holds because the estimator's windows and forgetting run in seconds of the
vehicle's clock, not in samples, and Eq. (33) is refused when Eq. (32) rules its line out
(before that, the sparser live samples made t_m jump by hundreds of seconds: +328.7 s live
against -131.7 s replayed in one run).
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
TOLERANCE_S = 30.0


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
    # The simulator's 10 Hz record, estimated at the vehicle times the live estimates were
    # made (t_m moves by tens of seconds between estimates with e~_p, Eq. (15): comparing
    # at the same instants leaves only what the link changed: its rate, quantisation, drops)
    lo, hi = FAULT_S - WINDOW_S, FAULT_S + DELAY_S + WINDOW_S
    instants = [m["vehicle_time_s"] for m in live if lo <= m["vehicle_time_s"] < hi]
    times, margins = [], []
    for s in record_samples(record):
        est.feed(s)
        while instants and s.vehicle_time_s >= instants[0] and est.online is not None:
            times.append(instants.pop(0))
            margins.append(est.estimate()["flight_time_margin_s"])
    replay_drop = _drop(times, margins)
    print(
        f"t_m change after the fault: live {live_drop:+.1f} s, replay {replay_drop:+.1f} s; {diag}"
    )
    assert replay_drop < -30.0, f"the fault should cost margin: replay {replay_drop:+.1f} s"
    # The live fall is the replay's: same estimator, samples 10x sparser and quantised by
    # MAVLink (mV, cA, % throttle). Measured 1-15 s apart over four runs; 30 s stated.
    assert abs(live_drop - replay_drop) <= TOLERANCE_S, (live_drop, replay_drop)
    # What the live path adds to the estimator is nothing: every live t_m (before and after
    # the fault) is the core estimator's t_m on the samples the server recorded.
    samples = client.get(f"/api/flights/{flight['id']}").json()["samples"]
    # the recording ends when the vehicle has landed and disarmed (issue 18): the estimates
    # after it, of a vehicle still connected, are not part of the flight
    live = [m for m in live if m["sample_index"] < len(samples)]
    assert live[-1]["flight_ended"] or live[-1]["sample_index"] == len(samples) - 1
    expected = replay_samples(
        samples, vehicle, soc0=flight["soc0"], sample_period_s=flight["sample_period_s"],
        mission=mission_from_native(flight["mission"]), at=estimate_keys(live),
    )  # fmt: skip
    assert assert_matches_replay(live, expected) == len(live)
    # Known limit (see the module docstring): the live drop against the simulator's own
    # 10 Hz record is printed, not asserted.
