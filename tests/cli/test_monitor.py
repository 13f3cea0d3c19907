"""``flightmargin monitor`` on a real MAVSDK session against the simulator on 127.0.0.1."""

import json
import threading
import time

import pytest

from app.cli import main
from tests.sim_link import VehicleRunner, free_port, validation_vehicle

SPEEDUP = 10.0


def test_monitor_prints_estimates_and_says_stale_when_the_vehicle_goes(capsys):
    port = free_port()
    runner = VehicleRunner([validation_vehicle(port, seed=2, speedup=SPEEDUP)])
    runner.__enter__()
    # the vehicle disappears 6 s in; the monitor runs 10 s
    killer = threading.Timer(6.0, runner.__exit__, args=(None, None, None))
    killer.start()
    try:
        status = main(
            ["monitor", "--url", f"udpin://127.0.0.1:{port}", "--duration-s", "10",
             "--json-lines"]
        )  # fmt: skip
    finally:
        killer.cancel()
        runner.__exit__(None, None, None)
    assert status == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    est = [r for r in rows if r["soc_ekf"] is not None]
    assert len(est) >= 4
    assert all(0.8 <= r["soc_cc"] <= 1.0 for r in est)
    assert any(r["link"] == "live" and r["verdict"] in ("GO", "CAUTION", "NO-GO") for r in est)
    # after the vehicle went: stale, and never a GO on the dead link
    assert rows[-1]["link"] == "stale"
    assert all(r["verdict"] == "UNKNOWN" for r in rows if r["link"] == "stale")


def test_monitor_readable_lines(capsys):
    port = free_port()
    with VehicleRunner([validation_vehicle(port, seed=3, speedup=SPEEDUP)]):
        assert main(["monitor", "--url", f"udpin://127.0.0.1:{port}", "--duration-s", "5"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert any(
        line.startswith(f"connected on udpin://127.0.0.1:{port}: mission of 50 items")
        for line in out
    )
    assert any(" live " in line and line.rstrip().endswith(("GO", "CAUTION", "NO-GO"))
               for line in out)  # fmt: skip


@pytest.mark.parametrize(
    "url",
    ["udpin://10.0.0.2:14540", "tcpin://127.0.0.1:5760", "udpout://127.0.0.1:14540",
     "udpin://0.0.0.0:14540"],
)  # fmt: skip
def test_monitor_refuses_non_loopback_urls(url, capsys):
    assert main(["monitor", "--url", url, "--duration-s", "1"]) == 2
    err = capsys.readouterr().err
    assert "flightmargin monitor: error:" in err and url in err


def test_monitor_without_a_vehicle_is_a_clear_bounded_error(capsys):
    port = free_port()
    t0 = time.monotonic()
    status = main(
        ["monitor", "--url", f"udpin://127.0.0.1:{port}", "--connect-timeout-s", "1",
         "--duration-s", "10"]
    )  # fmt: skip
    assert status == 2
    assert f"no vehicle telemetry on udpin://127.0.0.1:{port} within 1 s" in capsys.readouterr().err
    assert time.monotonic() - t0 < 6.0


def test_monitor_replays_a_recorded_flight_at_accelerated_time(tmp_path, capsys):
    log = tmp_path / "flight.csv"
    assert main(["sim", "validation", "--offline", "--log", str(log), "--seed", "4"]) == 0
    capsys.readouterr()
    t0 = time.monotonic()
    status = main(
        ["monitor", "--replay", str(log), "--speed", "100", "--json-lines",
         "--estimate-rate-hz", "5"]
    )  # fmt: skip
    wall = time.monotonic() - t0
    assert status == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    est = [r for r in rows if r["soc_ekf"] is not None]
    assert len(est) >= 10
    assert est[-1]["time_s"] > 300  # the whole ~376 s flight went through
    assert wall < 30
    assert all(r["mission_items"] == 0 for r in rows)  # no --mission: hover predicted
    assert "hover assumed" in est[-1]["reason"]
