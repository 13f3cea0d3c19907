"""``MavsdkMonitor`` and ``flightmargin monitor`` with real MAVSDK against the simulator.

Nothing is mocked: the simulated hexarotor flies the 42-waypoint validation mission at
10x real time over 127.0.0.1 UDP, and MAVSDK (C++ in-process) talks to it.
"""

import json
import math
import time

import pytest

from app.cli import main
from app.core.mission import commands as cmd
from app.profiles import load_vehicle
from app.vehicles.mavsdk_monitor import MavsdkMonitor, VehicleLinkError, check_monitor_url
from tests.sim_link import VehicleRunner, free_port, validation_vehicle

SPEEDUP = 10.0


def test_monitor_downloads_the_mission_and_predicts_while_flying():
    port = free_port()
    veh = validation_vehicle(port, speedup=SPEEDUP)
    t0 = time.monotonic()
    with VehicleRunner([veh]):
        with MavsdkMonitor(
            load_vehicle("paper-hexarotor"), url=f"udpin://0.0.0.0:{port}", time_scale=SPEEDUP
        ) as mon:
            assert mon.n_raw_items == 50
            assert mon.mission is not None
            assert sum(1 for i in mon.mission.items if i.command in cmd.POSITIONAL) == 42
            assert mon.mission.home.lat_deg == pytest.approx(veh.sim.mission.home.lat_deg)
            assert mon.mission.home.alt_amsl_m == pytest.approx(2245.0)
            ups = list(mon.updates(duration_s=10.0))
    assert time.monotonic() - t0 <= 20.0
    assert len(ups) >= 5
    assert all(0.85 <= u.soc <= 1.1 for u in ups)
    assert all(math.isfinite(u.energy_required_j) and u.energy_required_j > 0 for u in ups)
    assert ups[-1].mission_seq > ups[0].mission_seq
    # E_R and the verdict follow the 1 s power error and vary between updates; they are
    # checked for being well-formed here, and for their values by the replay tests.
    assert all(isinstance(u.feasible, bool) for u in ups)
    assert all(math.isfinite(u.flight_time_margin_s) for u in ups)
    assert [u.time_s for u in ups] == sorted(u.time_s for u in ups)


def test_cli_monitor_prints_json_lines_for_the_duration(capsys):
    port = free_port()
    with VehicleRunner([validation_vehicle(port, seed=2, speedup=SPEEDUP)]):
        status = main(
            [
                "monitor",
                "--url",
                f"udpin://127.0.0.1:{port}",
                "--duration-s",
                "4",
                "--time-scale",
                str(SPEEDUP),
                "--json-lines",
            ]
        )
    out = capsys.readouterr().out.splitlines()
    assert status == 0
    rows = [json.loads(line) for line in out]
    assert len(rows) >= 2
    assert all(isinstance(r["feasible"], bool) and r["energy_required_j"] > 0 for r in rows)
    assert all(0.85 <= r["soc"] <= 1.1 for r in rows)


@pytest.mark.parametrize(
    "url",
    ["udpin://10.0.0.2:14540", "tcpin://127.0.0.1:5760", "udpout://127.0.0.1:14540", "udpin://x:1"],
)
def test_cli_refuses_non_loopback_or_non_udpin_urls(url, capsys):
    assert main(["monitor", "--url", url, "--duration-s", "1"]) == 2
    err = capsys.readouterr().err
    assert "flightmargin monitor: error:" in err and url in err
    with pytest.raises(ValueError):
        check_monitor_url(url)


def test_no_vehicle_is_a_clear_bounded_error():
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(
        VehicleLinkError, match=rf"no vehicle heartbeat on udpin://127.0.0.1:{port}"
    ):
        MavsdkMonitor(
            load_vehicle("paper-hexarotor"), url=f"udpin://127.0.0.1:{port}", connect_timeout_s=1.0
        ).connect()
    assert time.monotonic() - t0 < 5.0
