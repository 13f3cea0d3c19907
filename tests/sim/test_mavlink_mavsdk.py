"""A real MAVSDK client (mavsdk 4.x, C++ in-process) against the simulator over 127.0.0.1 UDP.

Nothing is mocked: if mavsdk does not import, these tests fail.
"""

import threading
import time

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.telemetry import Telemetry
from pymavlink import mavutil

from app.sim.mavlink_vehicle import check_loopback_url, run_many
from tests.sim_link import VehicleRunner, free_port, validation_vehicle, wait_for


def test_mavsdk_connects_gets_battery_velocity_throttle_and_downloads_mission():
    port = free_port()
    veh = validation_vehicle(port)
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        with VehicleRunner([veh]):
            mav.add_any_connection(f"udpin://0.0.0.0:{port}")
            system = mav.first_autopilot(10.0)
            assert system is not None
            assert system.get_system_id() == 1
            tel = Telemetry(system)
            # Wait for the takeoff climb so the velocity and throttle are non-trivial.
            bat = wait_for(
                lambda: (b := tel.battery()) and b.voltage_v > 10 and b.current_battery_a > 10 and b
            )
            assert 10.0 < bat.voltage_v < 12.7
            assert 10.0 < bat.current_battery_a < 40.0
            assert 0.0 <= bat.capacity_consumed_ah < 1.0
            vel = wait_for(lambda: (v := tel.velocity_ned()) and abs(v.down_m_s) > 0.3 and v)
            assert -3.5 < vel.down_m_s < 2.0
            fw = wait_for(
                lambda: (f := tel.fixedwing_metrics()) and f.throttle_percentage > 0.3 and f
            )
            assert 0.3 < fw.throttle_percentage < 0.9  # VFR_HUD throttle (MAVSDK gives a fraction)
            items = MissionRaw(system).download_mission()
            assert len(items) == len(veh.items) == 50
            assert [i.seq for i in items] == list(range(50))
            assert items[0].command == 22 and items[-1].command == 21
            assert sum(1 for i in items if i.command in (16, 21, 22)) == 42
            first_wp = next(i for i in items if i.command == 16)
            assert first_wp.z == pytest.approx(20.0)
            assert abs(first_wp.x / 1e7 - veh.sim.mission.home.lat_deg) < 1e-3
            assert wait_for(lambda: veh.mission_downloads >= 1, 3.0)
    finally:
        mav.destroy()


def test_pymavlink_ground_station_uploads_mission_and_sets_interval():
    port = free_port()
    veh = validation_vehicle(port, sysid=7)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="common")
    try:
        with VehicleRunner([veh]):
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb is not None and gcs.target_system == 7
            assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
            assert hb.type == mavutil.mavlink.MAV_TYPE_HEXAROTOR
            assert hb.custom_mode == (4 << 16) | (4 << 24)
            # SET_MESSAGE_INTERVAL: BATTERY_STATUS at 20 Hz.
            gcs.mav.command_long_send(7, 1, 511, 0, 147, 50_000, 0, 0, 0, 0, 0)
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack.command == 511 and ack.result == 0
            t0 = time.monotonic()
            n = 0
            while time.monotonic() - t0 < 1.0:
                if gcs.recv_match(type="BATTERY_STATUS", blocking=True, timeout=0.2):
                    n += 1
            assert n >= 10
            # REQUEST_MESSAGE HOME_POSITION.
            gcs.mav.command_long_send(7, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)
            home = gcs.recv_match(type="HOME_POSITION", blocking=True, timeout=5)
            assert home.altitude == 2245000
            # Upload a 3-item mission: takeoff, waypoint at 30 m, land.
            lat, lon = (
                int(veh.sim.mission.home.lat_deg * 1e7),
                int(veh.sim.mission.home.lon_deg * 1e7),
            )
            plan = [(22, lat, lon, 10.0), (16, lat + 300, lon, 30.0), (21, lat + 300, lon, 0.0)]
            gcs.mav.mission_count_send(7, 1, len(plan), 0)
            for _ in plan:
                req = gcs.recv_match(
                    type=["MISSION_REQUEST_INT", "MISSION_REQUEST"], blocking=True, timeout=5
                )
                c, x, y, z = plan[req.seq]
                gcs.mav.mission_item_int_send(7, 1, req.seq, 6, c, 0, 1, 0, 0, 0, 0, x, y, z, 0)
            ack = gcs.recv_match(type="MISSION_ACK", blocking=True, timeout=5)
            assert ack.type == 0
            assert veh.mission_uploads == 1 and len(veh.items) == 3
            gcs.mav.mission_request_list_send(7, 1, 0)
            count = gcs.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
            assert count.count == 3
    finally:
        gcs.close()


def test_two_vehicles_with_own_sysid_and_port():
    ports = [free_port(), free_port()]
    vehicles = [
        validation_vehicle(ports[0], sysid=1, speedup=20),
        validation_vehicle(ports[1], sysid=2, speedup=20),
    ]
    gcss = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{p}", source_system=255) for p in ports]
    try:
        th = threading.Thread(
            target=run_many, args=(vehicles,), kwargs={"max_wall_s": 3.0}, daemon=True
        )
        th.start()
        ids = [
            g.recv_match(type="HEARTBEAT", blocking=True, timeout=5).get_srcSystem() for g in gcss
        ]
        th.join(5)
        assert ids == [1, 2]
        assert all(v.sim.time_s > 20 for v in vehicles)  # speedup 20 over ~3 s
    finally:
        for g in gcss:
            g.close()
        for v in vehicles:
            v.close()


def test_only_loopback_urls_are_accepted():
    assert check_loopback_url("udpout:127.0.0.1:14540")
    for bad in (
        "udpout:10.0.0.2:14540",
        "tcp:127.0.0.1:5760",
        "udpout:example.com:1",
        "udpout:127.0.0.1",
    ):
        with pytest.raises(ValueError):
            check_loopback_url(bad)
