"""The simulated vehicle on MAVLink (pymavlink), over UDP loopback only.

It looks like a PX4 hexarotor in AUTO.MISSION to a ground station or MAVSDK: it streams
HEARTBEAT, SYS_STATUS, BATTERY_STATUS, GLOBAL_POSITION_INT, LOCAL_POSITION_NED,
ATTITUDE, VFR_HUD (with throttle), ACTUATOR_OUTPUT_STATUS, EXTENDED_SYS_STATE,
HOME_POSITION and MISSION_CURRENT; it answers the mission download and upload
protocols (MISSION_REQUEST_LIST / MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT
/ MISSION_ACK), MAV_CMD_REQUEST_MESSAGE and MAV_CMD_SET_MESSAGE_INTERVAL.

Message intervals are wall-clock (what a ground station expects); ``time_boot_ms`` is
simulated time, so with ``speedup`` > 1 the vehicle's clock runs fast.
"""

from __future__ import annotations

import ipaddress
import math
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")  # ACTUATOR_OUTPUT_STATUS (id 375) needs MAVLink 2

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from app.core.mission import commands as cmd
from app.core.mission.model import Mission, MissionItem
from app.core.mission.parse import mission_from_items
from app.sim.sensors import PowerSensor
from app.sim.simulator import Simulator

PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_MISSION = 4
PX4_CUSTOM_MODE_AUTO_MISSION = (PX4_MAIN_MODE_AUTO << 16) | (PX4_SUB_MODE_AUTO_MISSION << 24)

DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}


def check_loopback_url(url: str) -> str:
    """Accept only ``udpout:`` / ``udpin:`` URLs on a loopback address.

    Raises
    ------
    ValueError
        For any other scheme or host (the simulator never talks off this machine).
    """
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in ("udpout", "udpin") or not host or not port.isdigit():
        raise ValueError(f"URL {url!r}: expected udpout:127.0.0.1:PORT or udpin:127.0.0.1:PORT")
    if not 0 < int(port) < 65536:
        raise ValueError(f"URL {url!r}: port out of range")
    if host != "localhost":
        try:
            if not ipaddress.ip_address(host).is_loopback:
                raise ValueError
        except ValueError:
            raise ValueError(
                f"URL {url!r}: the simulator only uses loopback addresses (127.0.0.1)"
            ) from None
    return url


def served_items(mission: Mission) -> list[MissionItem]:
    """The items a PX4 vehicle stores for this mission, one per source index, in order."""
    seen: set[int] = set()
    out = []
    for it in sorted(mission.items, key=lambda i: i.source_index):
        if it.source_index not in seen:
            seen.add(it.source_index)
            out.append(it)
    return out


class MavlinkVehicle:
    """A :class:`Simulator` behind a pymavlink connection.

    Parameters
    ----------
    sim : Simulator
    url : str
        ``udpout:127.0.0.1:14540`` (send to a ground station listening with
        ``udpin://0.0.0.0:14540``) or ``udpin:127.0.0.1:PORT``.
    sysid : int
        MAVLink system id (several vehicles: one id and port each).
    speedup : float
        Simulated seconds per wall second.
    """

    def __init__(
        self,
        sim: Simulator,
        *,
        url: str = "udpout:127.0.0.1:14540",
        sysid: int = 1,
        speedup: float = 1.0,
    ) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"system id must be 1..255, got {sysid}")
        if not speedup > 0:
            raise ValueError("speedup must be positive")
        self.sim = sim
        self.sysid = sysid
        self.speedup = float(speedup)
        self.conn: Any = mavutil.mavlink_connection(
            check_loopback_url(url), source_system=sysid, source_component=1, dialect="common"
        )
        self.mav = self.conn.mav
        self.items = served_items(sim.mission)
        self.rates = dict(DEFAULT_RATES_HZ)
        self._next_send: dict[int, float] = {}
        self._wall0: float | None = None
        self._upload: dict[str, Any] | None = None
        self.mission_downloads = 0
        self.mission_uploads = 0
        # Telemetry reports what the power module measures (same calibration errors as
        # the log), with its own noise stream so the offline record stays reproducible.
        self.sensor = PowerSensor(sim.config.sensors, sim.rng.spawn(1)[0])
        self.sensor.gain, self.sensor.offset_a = sim.sensor.gain, sim.sensor.offset_a

    # ------------------------------------------------------------------ running

    def close(self) -> None:
        self.conn.close()

    def run(
        self, *, max_wall_s: float | None = None, linger_s: float = 2.0, tick_s: float = 0.005
    ) -> None:
        """Fly until the flight ends (then ``linger_s`` of heartbeats) or ``max_wall_s``."""
        start = time.monotonic()
        ended_at: float | None = None
        while True:
            now = time.monotonic()
            if max_wall_s is not None and now - start >= max_wall_s:
                return
            self.tick(now)
            if self.sim.finished:
                ended_at = ended_at or now
                if now - ended_at >= linger_s:
                    return
            time.sleep(tick_s)

    def tick(self, now: float | None = None) -> None:
        """One loop: advance the simulation to wall time, answer messages, stream."""
        now = time.monotonic() if now is None else now
        if self._wall0 is None:
            self._wall0 = now
        target = int((now - self._wall0) * self.speedup / self.sim.config.dt_s)
        steps = min(target - self.sim.step_index, 4000)
        if steps > 0 and not self.sim.finished:
            self.sim.advance(steps)
        silent = self._in_dropout()
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                break
            if not silent:
                self._handle(msg, now)
        if silent:
            return
        self._upload_retry(now)
        for msg_id, hz in self.rates.items():
            if hz <= 0:
                continue
            due = self._next_send.get(msg_id, 0.0)
            if now >= due:
                self._send(msg_id)
                self._next_send[msg_id] = max(due + 1.0 / hz, now)

    def _in_dropout(self) -> bool:
        t = self.sim.time_s
        return any(
            f.kind == "dropout" and f.time_s <= t < f.time_s + f.value for f in self.sim.faults
        )

    # ------------------------------------------------------------------ state helpers

    def _s(self, key: str, default: Any = 0.0) -> Any:
        return self.sim.latest.get(key, default)

    def _boot_ms(self) -> int:
        return int(self.sim.time_s * 1000) & 0xFFFFFFFF

    def _latlon_alt(self) -> tuple[float, float, float]:
        home = self.sim.mission.home
        p = self._s("pos_ned_m", None)
        n, e, d = (0.0, 0.0, 0.0) if p is None else (float(p[0]), float(p[1]), float(p[2]))
        lat = home.lat_deg + math.degrees(n / 6_371_008.8)
        lon = home.lon_deg + math.degrees(e / (6_371_008.8 * math.cos(math.radians(home.lat_deg))))
        return lat, lon, -d

    def _armed(self) -> bool:
        return (bool(self._s("armed", True)) and not self.sim.finished) or (
            self.sim.finished
            and bool(self._s("armed", False))
            and self.sim.end_reason == "time_limit"
        )

    def _in_air(self) -> bool:
        return bool(self._s("in_air", False)) and not self.sim.finished

    # ------------------------------------------------------------------ sending

    def _send(self, msg_id: int) -> None:
        m = self.mav
        sim = self.sim
        vel = self._s("vel_ned_mps", None)
        vn, ve, vd = (
            (0.0, 0.0, 0.0) if vel is None else (float(vel[0]), float(vel[1]), float(vel[2]))
        )
        yaw = float(self._s("yaw_rad"))
        hdg_deg = math.degrees(yaw) % 360.0
        volt = float(
            self.sensor.voltage_v(
                np.array([float(self._s("voltage_v", sim.battery.rest_voltage_v()))])
            )[0]
        )
        cur = float(self.sensor.current_a(np.array([float(self._s("current_a"))]))[0])
        consumed_ah = float(self._s("consumed_ah"))
        cap = sim.vehicle.battery.capacity_ah
        remaining = max(0, min(100, round(100 * (sim.config.soc0 - consumed_ah / cap))))
        lat, lon, alt = self._latlon_alt()
        home_alt = sim.home_alt_amsl_m
        armed = self._armed()
        in_air = self._in_air()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            base = (
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            )
            state = mavlink.MAV_STATE_ACTIVE if in_air else mavlink.MAV_STATE_STANDBY
            m.heartbeat_send(
                mavlink.MAV_TYPE_HEXAROTOR,
                mavlink.MAV_AUTOPILOT_PX4,
                base,
                PX4_CUSTOM_MODE_AUTO_MISSION,
                state,
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            m.sys_status_send(
                0, 0, 0, 200, int(volt * 1000), int(cur * 100), remaining, 0, 0, 0, 0, 0, 0
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            cells = self._s("cell_voltage_v", None)
            n_cells = sim.vehicle.battery.cells_series
            cv = (
                [int(volt * 1000 / n_cells)] * n_cells
                if cells is None
                else [int(c * 1000) for c in cells]
            )
            voltages = (cv + [65535] * 10)[:10]
            energy_hj = int(sim.energy_drawn_j / 100)
            m.battery_status_send(
                0,
                mavlink.MAV_BATTERY_FUNCTION_ALL,
                mavlink.MAV_BATTERY_TYPE_LIPO,
                32767,
                voltages,
                int(cur * 100),
                int(consumed_ah * 1000),
                energy_hj,
                remaining,
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            m.global_position_int_send(
                self._boot_ms(),
                int(lat * 1e7),
                int(lon * 1e7),
                int((home_alt + alt) * 1000),
                int(alt * 1000),
                int(vn * 100),
                int(ve * 100),
                int(vd * 100),
                int(hdg_deg * 100) % 36000,
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p = self._s("pos_ned_m", None)
            x, y, z = (0.0, 0.0, 0.0) if p is None else (float(p[0]), float(p[1]), float(p[2]))
            m.local_position_ned_send(self._boot_ms(), x, y, z, vn, ve, vd)
        elif msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            m.attitude_send(
                self._boot_ms(),
                float(self._s("roll_rad")),
                float(self._s("pitch_rad")),
                yaw,
                0.0,
                0.0,
                0.0,
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            w = self._s("wind_ned_mps", None)
            air = math.hypot(
                vn - (0.0 if w is None else float(w[0])), ve - (0.0 if w is None else float(w[1]))
            )
            throttle = round(100 * float(self._s("duty"))) if armed else 0
            m.vfr_hud_send(
                air, math.hypot(vn, ve), int(hdg_deg) % 360, throttle, home_alt + alt, -vd
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS:
            duty = float(self._s("duty")) if armed else 0.0
            pwm = [1000.0 + 1000.0 * duty] * sim.vehicle.rotors
            m.actuator_output_status_send(
                int(sim.time_s * 1e6), (1 << sim.vehicle.rotors) - 1, (pwm + [0.0] * 32)[:32]
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = (
                mavlink.MAV_LANDED_STATE_IN_AIR if in_air else mavlink.MAV_LANDED_STATE_ON_GROUND
            )
            m.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        elif msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            home = sim.mission.home
            m.home_position_send(
                int(home.lat_deg * 1e7),
                int(home.lon_deg * 1e7),
                int(home_alt * 1000),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(sim.time_s * 1e6),
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            seq = int(self._s("mission_seq", 0))
            done = sim.navigator.mission_complete_time_s is not None
            m.mission_current_send(
                max(seq, 0),
                len(self.items),
                mavlink.MISSION_STATE_COMPLETE if done else mavlink.MISSION_STATE_ACTIVE,
                1,
            )
        elif msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            )
            m.autopilot_version_send(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid)

    # ------------------------------------------------------------------ receiving

    def _for_me(self, msg: Any) -> bool:
        target = getattr(msg, "target_system", self.sysid)
        return target in (0, self.sysid)

    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or not self._for_me(msg):
            return
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        m = self.mav
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, src_sys, src_comp)
        elif kind == "MISSION_REQUEST_LIST":
            mtype = getattr(msg, "mission_type", 0)
            count = len(self.items) if mtype == mavlink.MAV_MISSION_TYPE_MISSION else 0
            m.mission_count_send(src_sys, src_comp, count, mtype)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(int(msg.seq), src_sys, src_comp, getattr(msg, "mission_type", 0))
        elif kind == "MISSION_ACK" and self._upload is None:
            self.mission_downloads += 1
        elif kind == "MISSION_COUNT":
            mtype = getattr(msg, "mission_type", 0)
            if mtype != mavlink.MAV_MISSION_TYPE_MISSION or msg.count == 0:
                m.mission_ack_send(src_sys, src_comp, mavlink.MAV_MISSION_ACCEPTED, mtype)
                return
            self._upload = {
                "count": int(msg.count),
                "items": {},
                "src": (src_sys, src_comp),
                "next": 0.0,
            }
            self._upload_retry(now, force=True)
        elif kind == "MISSION_ITEM_INT" and self._upload is not None:
            self._upload["items"][int(msg.seq)] = msg
            self._upload_retry(now, force=True)
        elif kind == "MISSION_CLEAR_ALL":
            m.mission_ack_send(
                src_sys, src_comp, mavlink.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0)
            )

    def _send_item(self, seq: int, sys_: int, comp: int, mtype: int) -> None:
        if mtype != mavlink.MAV_MISSION_TYPE_MISSION or not 0 <= seq < len(self.items):
            self.mav.mission_ack_send(sys_, comp, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = self.items[seq]
        positional = it.command in cmd.POSITIONAL or it.command == cmd.NAV_RETURN_TO_LAUNCH
        frame = (
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if positional else mavlink.MAV_FRAME_MISSION
        )
        x = round(it.lat_deg * 1e7) if positional else 0
        y = round(it.lon_deg * 1e7) if positional else 0
        z = float(it.alt_rel_m) if positional else 0.0
        current = 1 if seq == max(int(self._s("mission_seq", 0)), 0) else 0
        p = [float(v) if math.isfinite(v) else 0.0 for v in it.params]
        self.mav.mission_item_int_send(
            sys_,
            comp,
            seq,
            frame,
            it.command,
            current,
            int(it.autocontinue),
            p[0],
            p[1],
            p[2],
            p[3],
            x,
            y,
            z,
            mtype,
        )

    def _upload_retry(self, now: float, force: bool = False) -> None:
        up = self._upload
        if up is None or (not force and now < up["next"]):
            return
        sys_, comp = up["src"]
        missing = [k for k in range(up["count"]) if k not in up["items"]]
        if missing:
            self.mav.mission_request_int_send(
                sys_, comp, missing[0], mavlink.MAV_MISSION_TYPE_MISSION
            )
            up["next"] = now + 0.5
            return
        self._upload = None
        try:
            mission = self._mission_from_upload([up["items"][k] for k in range(up["count"])])
            self.sim.set_mission(mission)
        except ValueError:
            self.mav.mission_ack_send(
                sys_, comp, mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_TYPE_MISSION
            )
            return
        self.items = served_items(mission)
        self.mission_uploads += 1
        self.mav.mission_ack_send(
            sys_, comp, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION
        )

    def _mission_from_upload(self, msgs: Sequence[Any]) -> Mission:
        home = self.sim.mission.home
        items = [
            MissionItem(
                source_index=int(g.seq) + 1,
                command=int(g.command),
                frame=int(g.frame),
                params=(float(g.param1), float(g.param2), float(g.param3), float(g.param4)),
                lat_deg=g.x / 1e7,
                lon_deg=g.y / 1e7,
                alt_rel_m=float(g.z),
                autocontinue=bool(g.autocontinue),
            )
            for g in msgs
        ]
        return mission_from_items(
            items, home, source=f"upload to system {self.sysid}", firmware="px4"
        )

    def _command(self, msg: Any, sys_: int, comp: int) -> None:
        c = int(msg.command)
        result = mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            wanted = int(msg.param1)
            if wanted in self.rates or wanted == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._send(wanted)
            else:
                result = mavlink.MAV_RESULT_UNSUPPORTED
        elif c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            wanted, interval_us = int(msg.param1), float(msg.param2)
            if wanted not in DEFAULT_RATES_HZ:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            elif interval_us < 0:
                self.rates[wanted] = 0.0
            elif interval_us == 0:
                self.rates[wanted] = DEFAULT_RATES_HZ[wanted]
            else:
                self.rates[wanted] = min(1e6 / interval_us, 50.0)
                self._next_send[wanted] = 0.0
        elif c == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self.mav.command_ack_send(c, result, 0, 0, sys_, comp)


def run_many(
    vehicles: Sequence[MavlinkVehicle], *, max_wall_s: float | None = None, tick_s: float = 0.005
) -> None:
    """Run several vehicles (each with its own system id and port) in one loop."""
    start = time.monotonic()
    while not all(v.sim.finished for v in vehicles):
        now = time.monotonic()
        if max_wall_s is not None and now - start >= max_wall_s:
            return
        for v in vehicles:
            v.tick(now)
        time.sleep(tick_s)
