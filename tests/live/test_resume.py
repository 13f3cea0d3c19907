"""A server restart in flight: the new server resumes the flight from the saved state.

Real processes: the simulator flies the validation mission at 5x over UDP; a server
(uvicorn, SQLite file) monitors it and records the flight; the server is killed
(SIGKILL: a crash, the last batch lost) or stopped (SIGINT: a clean shutdown), and a new
server on the same database claims the flight, reconnects the vehicle and goes on.

Asserted: the same flight goes on (no new one); its sample and estimate counters go on;
and every estimate the new server streams equals a replay, through the core's
OnlineEstimator, of all the samples the flight recorded from take-off: had the estimator
started again (a new SoC_0 from the voltage, empty windows, no Eq. (33) history, no time
correction), it would not.
"""

from __future__ import annotations

import signal
import sqlite3
import time

import pytest

from app.core.mission.parse import mission_from_native
from app.profiles import load_vehicle
from tests.live.procs import ServerProcess, SimProcess, builtin_vehicle_id, collect
from tests.live_replay import assert_matches_replay, estimate_keys, replay_samples
from tests.sim_link import free_port as free_udp_port
from tests.sim_link import run_async


def _server(tmp_path, name):
    env = {"DATABASE_URL": f"sqlite:///{tmp_path / 'live.db'}", "REDIS_URL": "",
           "FLIGHTMARGIN_API_TOKEN": "", "FLIGHTMARGIN_RESUME_STALE_S": "1"}  # fmt: skip
    return ServerProcess(env, tmp_path / f"{name}.log").wait_ready()


def _estimating(msgs):
    return [m for m in msgs if m["soc_ekf"] is not None and m["link"] == "live"]


@pytest.mark.flaky(reruns=2)  # real processes and UDP timing on a shared machine
@pytest.mark.parametrize("how", ["crash", "shutdown"])
def test_a_restarted_server_resumes_the_flight_from_its_saved_state(tmp_path, how):
    first = _server(tmp_path, "first")
    second = None
    port = free_udp_port()
    sim = SimProcess(port, speedup=5.0, seed=2)
    try:
        client = first.client()
        vid = builtin_vehicle_id(client)
        url = {"url": f"udpin://127.0.0.1:{port}"}
        assert client.post(f"/api/vehicles/{vid}/connect", json=url).status_code == 200
        before = run_async(
            collect(
                f"{first.ws_base}/ws/vehicles/{vid}",
                lambda m: len(_estimating(m)) >= 10 and m[-1]["mission_items"] > 0, 60,
                "10 estimates with the mission",
            )
        )  # fmt: skip
        time.sleep(1.5)  # at least one batch with the mission and the estimator running
        flight_id = _estimating(before)[-1]["flight_id"]
        if how == "crash":
            first.proc.send_signal(signal.SIGKILL)
            first.proc.wait(timeout=10)
        else:
            first.stop()
        with sqlite3.connect(tmp_path / "live.db") as db:  # what the first server left
            saved = db.execute(
                "SELECT n_samples, n_estimates, state, estimator_state IS NOT NULL FROM flights"
                " WHERE id = ?", (flight_id,),
            ).fetchone()  # fmt: skip
        second = _server(tmp_path, "second")
        client = second.client()
        after = run_async(
            collect(
                f"{second.ws_base}/ws/vehicles/{vid}",
                lambda m: len(_estimating(m)) >= 8, 30, "8 estimates after the restart",
            )
        )  # fmt: skip
        assert sim.proc.poll() is None, "the flight ended before the resumed estimates"
        sim.kill()
        assert client.post(f"/api/vehicles/{vid}/disconnect").status_code == 200  # last batch
        flights = client.get("/api/flights", params={"vehicle_id": vid}).json()
        flight = client.get(f"/api/flights/{flight_id}").json()
    finally:
        sim.kill()
        if second is not None:
            second.stop()
        first.stop()

    resumed = _estimating(after)
    assert all(m["flight_id"] == flight_id for m in resumed)
    # nothing is "live" before the vehicle is heard: a resumed estimate is stale until then
    unheard = [m for m in before + after if m.get("heartbeat_age_s") is None]
    assert all(m["link"] == "stale" for m in unheard), unheard[:2]
    assert [f["id"] for f in flights] == [flight_id], "a new flight was started"
    # left to resume: "recording" after a crash, "interrupted" after a clean shutdown
    n_samples, n_estimates, state, has_state = saved
    assert state == ("recording" if how == "crash" else "interrupted") and has_state
    # the counters go on from the saved batch: nothing restarted at 0
    assert n_samples > 0
    assert min(m["sample_index"] for m in resumed) >= n_samples - 1
    assert min(m["seq"] for m in resumed) >= n_estimates
    assert flight["state"] == "ended"
    assert [s["k"] for s in flight["samples"]] == sorted({s["k"] for s in flight["samples"]})
    # the resumed estimates are the estimator that ran from take-off, fed what was recorded
    expected = replay_samples(
        flight["samples"], load_vehicle("paper-hexarotor"), soc0=flight["soc0"],
        sample_period_s=flight["sample_period_s"],
        mission=mission_from_native(flight["mission"]), at=estimate_keys(resumed),
    )  # fmt: skip
    assert assert_matches_replay(resumed, expected) == len(resumed)
