"""``VehicleSession`` with real MAVSDK against the simulated vehicle on 127.0.0.1.

Nothing is mocked: the simulated hexarotor flies the 42-waypoint validation mission
faster than real time over UDP, MAVSDK (C++ in-process) receives it, and the session's
estimates are checked against a replay of the very samples it fed its estimator.
"""

import asyncio
import itertools
import math
import time

import pytest

from app.profiles import load_vehicle
from app.vehicles.session import SessionSettings, VehicleSession, check_vehicle_url
from tests.live_replay import session_matches_replay
from tests.sim_link import (
    VehicleRunner,
    free_port,
    run_async,
    validation_vehicle,
    wait_until,
)

SPEEDUP = 10.0
VEHICLE = load_vehicle("paper-hexarotor")


def _run(coro):
    return run_async(asyncio.wait_for(coro, 90))


def test_live_estimates_equal_a_replay_of_the_samples_fed():
    async def main():
        port = free_port()
        veh = validation_vehicle(port, speedup=SPEEDUP)
        estimates, samples = [], []
        session = VehicleSession(
            "1", VEHICLE, url=f"udpin://127.0.0.1:{port}", on_estimate=estimates.append,
            on_sample=lambda k, s: samples.append((k, s)),
        )  # fmt: skip
        with VehicleRunner([veh]):
            t0 = time.monotonic()
            await session.start()
            await wait_until(lambda: session.estimator.mission_items, 15, "the mission download")
            await wait_until(lambda: len(samples) >= 60, 20, "60 telemetry samples")
            await asyncio.sleep(2.0)
            wall = time.monotonic() - t0
            await session.stop()
        return session, estimates, samples, wall, veh

    session, estimates, samples, wall, veh = _run(main())
    assert session.estimator.mission_items == 50
    mission = session.estimator.mission
    assert mission is not None
    assert mission.home.lat_deg == pytest.approx(veh.sim.mission.home.lat_deg, abs=1e-6)
    assert [k for k, _ in samples] == list(range(len(samples)))
    # >= 2 Hz of estimates over the whole session, each one live
    assert len(estimates) >= 2 * (wall - 1.0)
    # live once telemetry flows (before the first heartbeat a new session is stale by design;
    # a shared, loaded machine may also delay a heartbeat past 2 s now and then)
    flowing = [m for m in estimates if m["sample_index"] >= 0]
    assert sum(m["link"] == "live" for m in flowing) >= 0.9 * len(flowing)
    live = [m for m in estimates if m["soc_ekf"] is not None]
    assert len(live) >= 5
    # the vehicle's clock, not the wall's: the simulator runs SPEEDUP times faster (less when
    # the machine is loaded: it catches up in bursts), so its seconds outrun the wall's
    times = [s.time_s for _, s in samples]
    assert times == sorted(times)
    assert times[-1] - times[0] > 2.0 * (wall - 1.0)
    assert live[-1]["mission_seq"] > live[0]["mission_seq"]
    assert all(0.8 <= m["soc_cc"] <= 1.0 for m in live)
    # on the ground, before the mission and a rested sample, there is nothing to judge (issue 18)
    odd = [
        (m["phase"], m["verdict"], m["reason"])
        for m in live
        if not (
            m["verdict"] in ("GO", "CAUTION", "NO-GO")
            or (m["verdict"] == "UNKNOWN" and m["phase"] == "pre-flight")
        )
    ]
    assert not odd
    lo, hi = live[-1]["flight_time_margin_band_s"]
    assert lo <= live[-1]["flight_time_margin_s"] <= hi
    rows = [s for _, s in samples]
    n = session_matches_replay(live, rows, VEHICLE, session.estimator, mission=mission)
    assert n == len(live)


def test_link_loss_is_stale_within_3_s_and_the_estimate_resumes():
    async def main():
        port = free_port()
        estimates = []
        session = VehicleSession(
            "1", VEHICLE, url=f"udpin://127.0.0.1:{port}", on_estimate=estimates.append
        )
        runner = VehicleRunner([validation_vehicle(port, speedup=SPEEDUP)])
        runner.__enter__()
        await session.start()
        await wait_until(lambda: session.estimator.online is not None, 20, "the first estimates")
        await asyncio.sleep(1.0)
        runner.__exit__(None, None, None)  # the vehicle is gone: socket closed, no ticks
        killed = time.monotonic()
        await wait_until(lambda: session.link == "stale", 3.0, "the link to be marked stale")
        stale_after = time.monotonic() - killed
        await wait_until(lambda: estimates[-1]["link"] == "stale", 1.0, "a stale estimate")
        stale_msg = estimates[-1]
        n_before = session.estimator.n_samples
        with VehicleRunner([validation_vehicle(port, seed=3, speedup=SPEEDUP)]):
            back = time.monotonic()
            await wait_until(
                lambda: session.link == "live" and session.estimator.n_samples > n_before + 10,
                15, "the estimate to resume",
            )  # fmt: skip
            resumed_after = time.monotonic() - back
            await asyncio.sleep(1.0)
        await session.stop()
        return session, estimates, stale_after, stale_msg, resumed_after

    session, estimates, stale_after, stale_msg, resumed_after = _run(main())
    assert stale_after < 3.0
    assert stale_msg["verdict"] == "UNKNOWN" and "stale" in stale_msg["reason"]
    assert stale_msg["heartbeat_age_s"] >= 2.0
    # at least the reconnection after the restart (a loaded machine can delay a 1 Hz heartbeat
    # past the 2 s stale limit once more, which is a real stale period, counted as such)
    assert session.reconnects >= 1
    assert estimates[-1]["link"] == "live" and estimates[-1]["soc_ekf"] is not None
    # the same estimator went on: its sample count never restarted
    idx = [m["sample_index"] for m in estimates]
    assert idx == sorted(idx)
    assert session.mission_downloads >= 2  # downloaded again when the vehicle came back
    print(f"stale after {stale_after:.2f} s, resumed {resumed_after:.2f} s after restart")


def test_a_telemetry_dropout_is_predicted_through_and_marked_degraded():
    from app.sim.faults import parse_fault

    async def main():
        port = free_port()
        # 15 vehicle seconds of silence at 60 s (1.5 wall seconds), well after the warm-up
        veh = validation_vehicle(port, speedup=SPEEDUP, faults=(parse_fault("dropout=15@60"),))
        estimates = []
        session = VehicleSession(
            "1", VEHICLE, url=f"udpin://127.0.0.1:{port}", on_estimate=estimates.append
        )
        with VehicleRunner([veh]):
            await session.start()

            def bridged():  # the vehicle clock jumped over the injected 15 s of silence
                times = [m["time_s"] for m in estimates if m["time_s"] is not None]
                return any(b - a >= 10.0 for a, b in itertools.pairwise(times))

            await wait_until(bridged, 20, "samples after the dropout")
            n = session.estimator.n_samples
            await wait_until(
                lambda: session.estimator.n_samples > n + 10, 10, "samples after the gap"
            )
            await asyncio.sleep(1.0)
        await session.stop()
        return estimates

    estimates = _run(main())
    times = [m["time_s"] for m in estimates if m["time_s"] is not None]
    # the vehicle clock bridges the gap with its real length (about 15 s)
    k = next(i for i, (a, b) in enumerate(itertools.pairwise(times)) if b - a >= 10.0)
    before_gap = times[k]
    gap = [m for m in estimates if m["time_s"] == before_gap]
    # while silent, the estimate goes on from the last sample and says it is predicting
    assert any("predicted through" in m["degraded"] for m in gap), [m["degraded"] for m in gap]
    said = [m for m in estimates if "predicted through" in m["degraded"]]
    assert all(m["soc_ekf"] is not None for m in said)  # never said with nothing to predict
    assert estimates[-1]["degraded"] == ""


def test_replaying_a_recorded_flight_at_accelerated_time():
    from app.sim.training import validation_mission
    from tests.sim_link import validation_vehicle as _v

    sim = _v(free_port(), speedup=1.0).sim
    res = sim.run()
    record = res.record

    async def main():
        estimates, samples = [], []
        session = VehicleSession(
            "replay", VEHICLE, record=record, mission=validation_mission(), replay_speed=200.0,
            on_estimate=estimates.append, on_sample=lambda k, s: samples.append(s),
            settings=SessionSettings(estimate_rate_hz=10.0),
        )  # fmt: skip
        t0 = time.monotonic()
        await session.start()
        await wait_until(lambda: session.replay_finished, 30, "the replay to finish")
        await asyncio.sleep(0.3)
        await session.stop()
        return estimates, samples, time.monotonic() - t0, session

    estimates, samples, wall, session = _run(main())
    duration = float(record["time_s"][-1] - record["time_s"][0])
    assert len(samples) == len(record)
    assert wall < duration / 200.0 + 5.0
    live = [m for m in estimates if m["soc_ekf"] is not None]
    assert len(live) >= 10
    assert session_matches_replay(live, samples, VEHICLE, session.estimator) == len(live)
    assert math.isfinite(live[-1]["flight_time_margin_s"])


@pytest.mark.parametrize(
    "url",
    ["udpin://10.0.0.2:14540", "tcpin://127.0.0.1:5760", "udpout://127.0.0.1:14540", "udpin://x:1"],
)
def test_only_loopback_udpin_urls(url):
    with pytest.raises(ValueError, match=r"udpin://127\.0\.0\.1"):
        check_vehicle_url(url)


def test_all_interfaces_only_when_allowed():
    with pytest.raises(ValueError, match="every interface"):
        check_vehicle_url("udpin://0.0.0.0:14540")
    assert check_vehicle_url("udpin://0.0.0.0:14540", allow_all_interfaces=True)
    with pytest.raises(ValueError, match="every interface"):
        VehicleSession("1", VEHICLE, url="udpin://0.0.0.0:14540")
