"""Normalised telemetry samples, assembled from decoded MAVLink messages.

A vehicle streams several messages at their own rates. :class:`TelemetryAssembler` keeps
the latest of each and emits one :class:`Sample` per ``LOCAL_POSITION_NED`` (the
velocity the power model needs, with the vehicle's ``time_boot_ms``), combining it with
the latest ``BATTERY_STATUS`` (pack voltage = sum of the cells, current), ``VFR_HUD``
(throttle = delta_T), ``MISSION_CURRENT`` and ``GLOBAL_POSITION_INT``.

Normalisation follows the project's record conventions (:mod:`app.core.record`): NED
velocities (``v_v_mps`` positive down), current positive while discharging, thrust in
0..1, ``mission_seq`` -1 when unknown. What is missing is never invented:

* a battery message not new since the previous sample, or with an unknown voltage or
  current, gives ``battery_valid = False`` (the EKF predicts through; Eq. (24));
* a NaN velocity or power is held from the last finite value and the sample is marked
  ``degraded`` with the reason.

Time is the vehicle's own clock (``time_boot_ms``) accumulated by :class:`VehicleClock`,
so a simulator running faster than real time integrates its own seconds, and a link
that drops while the vehicle flies on bridges the gap with the right duration.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict, dataclass
from typing import Any

UNKNOWN_CELL_MV = 65535
MAV_AUTOPILOT_INVALID = 8
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAX_CLOCK_JUMP_S = 600.0
"""A vehicle clock jump beyond this (or backwards) is a reboot, not a gap."""


@dataclass(frozen=True)
class Sample:
    """One normalised telemetry sample, what :class:`app.core.online.OnlineEstimator` takes.

    Attributes
    ----------
    time_s : float
        Session time on the vehicle's clock (s, from the first sample).
    v_v_mps, v_h_mps : float
        NED vertical (positive down) and horizontal ground speed (m/s), finite.
    voltage_v, current_a : float
        Pack terminal voltage (V) and current (A, + discharging); NaN when unknown.
    power_w : float
        ``voltage_v * current_a`` (W), finite (held over a gap).
    thrust : float
        Collective thrust command delta_T in 0..1, NaN when unknown.
    battery_valid : bool
        A fresh, complete battery measurement (the EKF corrects on it).
    mission_seq : int
        ``MISSION_CURRENT.seq`` (PX4: item index - 1), -1 unknown.
    lat_deg, lon_deg, alt_m : float
        Position (alt above home, m), NaN when unknown.
    in_air : bool
    degraded : str
        Empty, or why this sample holds values it did not measure.
    armed : bool
        ``HEARTBEAT``'s ``MAV_MODE_FLAG_SAFETY_ARMED`` (True until a heartbeat says).
    vehicle_time_s : float
        The vehicle's own clock (``time_boot_ms`` / 1000), NaN for a replayed record.
    received_at : float
        Server UNIX time at which the sample arrived (latency measurements).
    """

    time_s: float
    v_v_mps: float
    v_h_mps: float
    voltage_v: float
    current_a: float
    power_w: float
    thrust: float
    battery_valid: bool
    mission_seq: int
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    in_air: bool = True
    degraded: str = ""
    armed: bool = True
    vehicle_time_s: float = math.nan
    received_at: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class VehicleClock:
    """Session seconds from the vehicle's ``time_boot_ms``, surviving reboots and gaps.

    A forward step up to :data:`MAX_CLOCK_JUMP_S` is real time passing (a link gap while
    the vehicle flew on); a backward step or a bigger jump is a reboot or a different
    vehicle, and the session clock then moves on by one ``fallback_dt_s`` only.
    """

    def __init__(self, fallback_dt_s: float = 0.1) -> None:
        self.fallback_dt_s = fallback_dt_s
        self._last_boot_s: float | None = None
        self.time_s = 0.0
        self.resets = 0

    def state_dict(self) -> dict[str, Any]:
        """What a restarted server needs to go on with the same session seconds."""
        return {"time_s": self.time_s, "last_boot_s": self._last_boot_s, "resets": self.resets}

    def load_state(self, state: dict[str, Any]) -> None:
        self.time_s = float(state["time_s"])
        last = state["last_boot_s"]
        self._last_boot_s = None if last is None else float(last)
        self.resets = int(state["resets"])

    def advance(self, boot_s: float) -> float:
        last = self._last_boot_s
        self._last_boot_s = boot_s
        if last is None:
            return self.time_s
        step = boot_s - last
        if step < 0 or step > MAX_CLOCK_JUMP_S:
            self.resets += 1
            step = self.fallback_dt_s
        self.time_s += step
        return self.time_s


def _f(fields: dict[str, Any], key: str) -> float:
    try:
        value = float(fields[key])
    except (KeyError, TypeError, ValueError):
        return math.nan
    return value


class TelemetryAssembler:
    """Latest value of each message; :meth:`on_message` returns a sample at each position.

    Thread-safe: MAVSDK may call back from more than one thread.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.clock = VehicleClock()
        self._voltage_v = math.nan
        self._current_a = math.nan
        self._battery_fresh = False
        self._thrust = math.nan
        self._seq = -1
        self.mission_total = 0
        self._lat = self._lon = self._alt = math.nan
        # Not in the air until EXTENDED_SYS_STATE says so: a take-off is taken only from
        # a reported landed state (app.core.verdict's phases), never from a default.
        self._in_air = False
        self._armed = True
        self._last_v = (0.0, 0.0)
        self._last_power_w = math.nan
        self.messages = 0

    def clock_state(self) -> dict[str, Any]:
        """The session clock's state, read under the lock MAVSDK's threads take."""
        with self._lock:
            return self.clock.state_dict()

    def load_clock_state(self, state: dict[str, Any]) -> None:
        with self._lock:
            self.clock.load_state(state)

    def on_message(self, name: str, fields: dict[str, Any]) -> Sample | None:
        """Take one decoded message (``MavlinkDirect`` JSON fields); a sample or ``None``."""
        with self._lock:
            self.messages += 1
            if name == "LOCAL_POSITION_NED":
                return self._sample(fields)
            if name == "BATTERY_STATUS":
                cells = fields.get("voltages") or []
                mv = [c for c in cells if isinstance(c, int | float) and c != UNKNOWN_CELL_MV]
                cur_ca = _f(fields, "current_battery")
                self._voltage_v = sum(mv) / 1000.0 if mv else math.nan
                self._current_a = cur_ca / 100.0 if cur_ca != -1 else math.nan
                self._battery_fresh = True
            elif name == "VFR_HUD":
                thr = _f(fields, "throttle")
                self._thrust = thr / 100.0 if 0 <= thr <= 100 else math.nan
            elif name == "MISSION_CURRENT":
                self._seq = int(_f(fields, "seq")) if math.isfinite(_f(fields, "seq")) else -1
                total = _f(fields, "total")
                self.mission_total = int(total) if math.isfinite(total) else 0
            elif name == "GLOBAL_POSITION_INT":
                lat, lon = _f(fields, "lat"), _f(fields, "lon")
                if (lat, lon) != (0.0, 0.0):
                    self._lat, self._lon = lat * 1e-7, lon * 1e-7
                self._alt = _f(fields, "relative_alt") / 1000.0
            elif name == "HEARTBEAT":
                # the autopilot's, not a gimbal's or a camera's (MAV_AUTOPILOT_INVALID = 8)
                if int(_f(fields, "autopilot") or 0) != MAV_AUTOPILOT_INVALID:
                    base_mode = int(_f(fields, "base_mode") or 0)
                    self._armed = bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            elif name == "EXTENDED_SYS_STATE":
                self._in_air = int(_f(fields, "landed_state") or 0) in (2, 3, 4)
            return None

    def _sample(self, fields: dict[str, Any]) -> Sample:
        boot_s = _f(fields, "time_boot_ms") / 1000.0
        t = self.clock.advance(boot_s if math.isfinite(boot_s) else 0.0)
        why: list[str] = []
        vn, ve, vd = _f(fields, "vx"), _f(fields, "vy"), _f(fields, "vz")
        v_h, v_v = math.hypot(vn, ve), vd
        if math.isfinite(v_h) and math.isfinite(v_v):
            self._last_v = (v_v, v_h)
        else:
            v_v, v_h = self._last_v
            why.append("velocity unknown, held")
        volt, cur = self._voltage_v, self._current_a
        valid = self._battery_fresh and math.isfinite(volt) and math.isfinite(cur) and volt > 0
        if self._battery_fresh and not valid:
            why.append("battery voltage/current unknown")
        self._battery_fresh = False
        power = volt * cur
        if valid and math.isfinite(power):
            self._last_power_w = power
        else:
            power = self._last_power_w
        if not math.isfinite(power):
            power = 0.0
            why.append("no power measured yet")
        return Sample(
            time_s=t, v_v_mps=float(v_v), v_h_mps=float(v_h), voltage_v=volt, current_a=cur,
            power_w=float(power), thrust=self._thrust, battery_valid=bool(valid),
            mission_seq=self._seq, lat_deg=self._lat, lon_deg=self._lon, alt_m=self._alt,
            in_air=self._in_air, degraded="; ".join(why), armed=self._armed,
            vehicle_time_s=boot_s,
            received_at=time.time(),
        )  # fmt: skip
