"""PX4 ULog (``.ulg``) into a :class:`FlightRecord`, via ``pyulog``.

Topics and fields used (log clock = ``timestamp`` in µs; samples stamped 0 are dropped):

* ``battery_status``: ``voltage_v``; ``current_a``, where -1 (PX4's "unknown"), a
  non-finite value or ``connected == 0`` means missing. With several instances the one
  powering the vehicle is the one with the largest median current (ties: most voltage
  samples); ``metadata["battery_instance"]`` and a warning say which.
* ``vehicle_local_position``: ``vx, vy, vz`` (NED, m/s) give ``v_h_mps = hypot(vx, vy)``
  and ``v_v_mps = vz``; ``-z`` is ``alt_m`` (above the EKF origin, normally the take-off
  point).
  ``vx, vy`` are also kept as ``v_n_mps, v_e_mps``.
* ``vehicle_global_position``: ``lat``, ``lon``.
* ``wind`` (PX4 1.13 on) or ``wind_estimate`` (older): ``windspeed_north, windspeed_east``
  (m/s, the velocity of the air) as ``wind_n_mps, wind_e_mps``, when the EKF logged them.
* ``vehicle_thrust_setpoint``: ``|xyz[2]|``; older logs: ``actuator_controls_0``
  ``control[3]`` (both 0..1).
* ``vehicle_attitude``: quaternion ``q[0..3]`` (w, x, y, z) to roll, pitch, yaw (ZYX).
* ``vehicle_status``: ``arming_state == 2`` (ARMED) is armed.
* ``vehicle_land_detected``: ``landed == 0`` is in the air.
* ``mission_result``: ``seq_current`` while ``seq_total > 0``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.core.record import FlightRecord
from app.logs.build import build_record
from app.logs.errors import LogError
from app.logs.resample import RawSignal

TOPICS = [
    "battery_status",
    "vehicle_local_position",
    "vehicle_global_position",
    "vehicle_thrust_setpoint",
    "actuator_controls_0",
    "vehicle_attitude",
    "vehicle_status",
    "vehicle_land_detected",
    "mission_result",
    "wind",
    "wind_estimate",
]
ARMING_STATE_ARMED = 2


def _quat_to_euler(w, x, y, z):
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def load_ulog(path: str, *, require_current: bool = True) -> FlightRecord:
    """Import a PX4 ULog; see the module docstring for the topics and rules.

    Raises
    ------
    LogError
        Unreadable or truncated beyond use, no battery/velocity data, or no current
        (unless ``require_current=False``, which turns that into a warning).
    """
    from pyulog import ULog  # adapters only: app.core never imports pyulog

    try:
        ulog = ULog(path, TOPICS, disable_str_exceptions=True)
    except Exception as exc:  # pyulog raises bare exceptions on corrupt files
        raise LogError(f"{path}: not a readable PX4 ULog ({type(exc).__name__}: {exc})") from None
    warnings: list[str] = []
    metadata: dict[str, Any] = {
        "format": "px4-ulog",
        "autopilot": "PX4",
        "firmware": ulog.msg_info_dict.get("ver_sw", ""),
        "hardware": ulog.msg_info_dict.get("ver_hw", ""),
        "origins": {},
    }
    if getattr(ulog, "file_corruption", False):
        warnings.append(f"{path}: the ULog is corrupt or truncated in places; read what was intact")

    topics: dict[str, list[Any]] = {}
    for d in ulog.data_list:
        topics.setdefault(d.name, []).append(d)

    def series(name: str, instance: int = 0) -> dict[str, np.ndarray] | None:
        for d in topics.get(name, []):
            if d.multi_id == instance:
                ts = np.asarray(d.data["timestamp"], dtype=np.int64)
                keep = ts > 0
                out = {k: np.asarray(v)[keep] for k, v in d.data.items()}
                out["_t"] = ts[keep].astype(float) * 1e-6
                return out
        return None

    sig: dict[str, RawSignal] = {}
    origins: dict[str, str] = metadata["origins"]

    def put(col: str, t: np.ndarray, y: np.ndarray, kind: str, origin: str) -> None:
        sig[col] = RawSignal.of(t, y, kind, origin)
        origins[col] = origin

    # battery: pick the instance powering the vehicle
    batteries = []
    for d in topics.get("battery_status", []):
        b = series("battery_status", d.multi_id)
        if b is None or b["_t"].size == 0:
            continue
        cur = np.asarray(b["current_a"], dtype=float)
        bad = ~np.isfinite(cur) | (cur == -1.0)
        if "connected" in b:
            bad |= np.asarray(b["connected"]) == 0
        cur = np.where(bad, np.nan, cur)
        med = float(np.nanmedian(cur)) if np.any(~bad) else -np.inf
        batteries.append((med, b["_t"].size, d.multi_id, b, cur))
    if batteries:
        batteries.sort(key=lambda r: (r[0], r[1]), reverse=True)
        med, _, inst, b, cur = batteries[0]
        metadata["battery_instance"] = int(inst)
        if len(batteries) > 1:
            warnings.append(
                f"{path}: {len(batteries)} battery_status instances; using instance {inst} "
                f"(largest median current, {med:.1f} A) as the one powering the vehicle"
            )
        volt = np.asarray(b["voltage_v"], dtype=float)
        volt = np.where(volt > 0, volt, np.nan)  # 0 V is "not measured"
        put("voltage_v", b["_t"], volt, "linear", f"battery_status[{inst}].voltage_v")
        put("current_a", b["_t"], cur, "linear", f"battery_status[{inst}].current_a")
        if np.all(np.isnan(cur)):
            metadata["current_invalid"] = "battery_status current_a is -1 or non-finite"

    lp = series("vehicle_local_position")
    if lp is not None:
        vx, vy, vz = (np.asarray(lp[k], dtype=float) for k in ("vx", "vy", "vz"))
        put("v_h_mps", lp["_t"], np.hypot(vx, vy), "linear", "vehicle_local_position.vx,vy")
        put("v_v_mps", lp["_t"], vz, "linear", "vehicle_local_position.vz")
        put("v_n_mps", lp["_t"], vx, "linear", "vehicle_local_position.vx")
        put("v_e_mps", lp["_t"], vy, "linear", "vehicle_local_position.vy")
        put(
            "alt_m",
            lp["_t"],
            -np.asarray(lp["z"], dtype=float),
            "linear",
            "-vehicle_local_position.z",
        )

    gp = series("vehicle_global_position")
    if gp is not None:
        put("lat_deg", gp["_t"], gp["lat"], "linear", "vehicle_global_position.lat")
        put("lon_deg", gp["_t"], gp["lon"], "linear", "vehicle_global_position.lon")

    for topic in ("wind", "wind_estimate"):
        wind = series(topic)
        if wind is not None and wind["_t"].size and "windspeed_north" in wind:
            for col, field in (("wind_n_mps", "windspeed_north"), ("wind_e_mps", "windspeed_east")):
                y = np.asarray(wind[field], dtype=float)
                put(col, wind["_t"], y, "linear", f"{topic}.{field}")
            break

    th = series("vehicle_thrust_setpoint")
    if th is not None and "xyz[2]" in th:
        put(
            "thrust",
            th["_t"],
            np.abs(np.asarray(th["xyz[2]"], float)),
            "linear",
            "|vehicle_thrust_setpoint.xyz[2]|",
        )
    else:
        ac = series("actuator_controls_0")
        if ac is not None and "control[3]" in ac:
            put("thrust", ac["_t"], ac["control[3]"], "linear", "actuator_controls_0.control[3]")

    att = series("vehicle_attitude")
    if att is not None and "q[0]" in att:
        q = [np.asarray(att[f"q[{i}]"], dtype=float) for i in range(4)]
        roll, pitch, yaw = _quat_to_euler(*q)
        put("roll_rad", att["_t"], roll, "linear", "vehicle_attitude.q")
        put("pitch_rad", att["_t"], pitch, "linear", "vehicle_attitude.q")
        # yaw wraps at +-pi: interpolate the unwrapped angle, then wrap back below
        put("yaw_rad", att["_t"], np.unwrap(yaw), "linear", "vehicle_attitude.q")

    st = series("vehicle_status")
    if st is not None:
        armed = (np.asarray(st["arming_state"]) == ARMING_STATE_ARMED).astype(float)
        put("armed", st["_t"], armed, "hold", "vehicle_status.arming_state")
    ld = series("vehicle_land_detected")
    if ld is not None:
        put(
            "in_air",
            ld["_t"],
            (np.asarray(ld["landed"]) == 0).astype(float),
            "hold",
            "vehicle_land_detected.landed",
        )
    mr = series("mission_result")
    if mr is not None:
        seq = np.where(
            np.asarray(mr["seq_total"]) > 0, np.asarray(mr["seq_current"], float), np.nan
        )
        if np.any(np.isfinite(seq)):
            put("mission_seq", mr["_t"], seq, "hold", "mission_result.seq_current")

    if "v_h_mps" not in sig:
        warnings.append(f"{path}: no vehicle_local_position: no velocities")
    record = build_record(
        sig, source=path, warnings=warnings, metadata=metadata, require_current=require_current
    )
    yaw = record.data["yaw_rad"]
    record.data["yaw_rad"] = np.where(np.isfinite(yaw), np.angle(np.exp(1j * yaw)), np.nan)
    return record
