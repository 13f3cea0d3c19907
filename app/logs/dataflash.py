"""ArduPilot DataFlash logs (binary ``.bin`` and text ``.log``) into a :class:`FlightRecord`.

Parsing is pymavlink's (``DFReader_binary`` / ``DFReader_text``, what
``mavutil.mavlink_connection`` opens for these files); its clock is not used, because
on 3.0.x text logs it crashes (GPS without ``Week``) and on 3.1 it steps every message
to the last GPS time. Instead:

**Time.** Each message gets a time from anchors, in this order of preference: ``TimeUS``
(µs since boot, modern logs); else ms since boot (``TimeMS`` of non-GPS messages, GPS
``T``); else the GPS time of week (GPS ``TimeMS``/``Time``, with ``Week`` when present).
Messages without a stamp of the chosen kind are placed by their position in the file,
linearly between the anchors around them (old logs write messages in time order at
steady rates, so file position is a clock), and before the first / after the last anchor
by the mean message rate (with a warning when battery messages are placed so). Millisecond
or GPS anchors that go backwards are dropped, with a warning; ``TimeUS`` is always used as
logged.

**Signals.**

* Battery: ``BAT`` (instance with the largest median current) else ``CURR``:
  ``Volt``, ``Curr``. Integer-typed fields (FMT ``h/H/i/I``, ArduCopter <= 3.x) are
  centi-units: divided by 100. A median voltage still above 100 V is taken as centi-volts
  too, with a warning.
* Velocity: ``XKF1``/``NKF1``/``EKF1`` ``VN, VE, VD`` (core 0), else GPS ``Spd`` and
  ``VZ`` (down positive, m/s), else for the vertical CTUN ``CRate``/``CRt`` (climb rate,
  cm/s up, so ``v_v = -CRate / 100``).
  The EKF's ``VN, VE`` are also kept as ``v_n_mps, v_e_mps``, and its wind estimate
  ``XKF2``/``NKF2``/``EKF2`` ``VWN, VWE`` (core 0, m/s, the velocity of the air) as
  ``wind_n_mps, wind_e_mps``.
* Thrust: CTUN ``ThO`` (0..1) or ``ThrOut`` (0..1000 in 3.x; divided by 1000 when its
  maximum exceeds 1.5).
* Altitude: ``POS.RelHomeAlt``, else GPS ``RelAlt``, else CTUN ``BAlt``/``BarAlt``.
  Position: ``POS`` else ``GPS`` ``Lat``/``Lng``. Attitude: ``ATT`` ``Roll, Pitch, Yaw``
  (deg).
* Armed: ``EV`` 10 (armed) / 11 (disarmed), or ``ARM.ArmState``. In air: ``EV`` 16
  (take-off) or 28 (not landed) until 18 (land complete) or 11 (disarmed). Without any
  of these the heuristic of :mod:`app.logs.build` is used. Before the first arming or
  take-off event the vehicle is taken as disarmed and on the ground.
* Mission: ``MISE.CNum`` (command started), else ``CMD.CNum`` logged while armed and
  not part of an upload burst (several CMD at one instant); item 0 (home) is ignored.
  The mission itself, as the log's CMD messages give it (the last row of each item), in
  ``metadata["mission_cmd"]`` (:func:`app.core.mission.parse.mission_from_dataflash_cmd`
  reads it; ``fit-flight`` uses it when no ``--mission`` is given).
"""

from __future__ import annotations

import contextlib
import io
import re
from collections import defaultdict
from typing import Any

import numpy as np

from app.core.record import FlightRecord
from app.logs.build import build_record
from app.logs.errors import LogError
from app.logs.resample import RawSignal

EV_ARMED, EV_DISARMED, EV_TAKEOFF, EV_LAND_COMPLETE, EV_NOT_LANDED = 10, 11, 16, 18, 28
WANTED = {
    "BAT", "CURR", "XKF1", "NKF1", "EKF1", "XKF2", "NKF2", "EKF2", "GPS", "CTUN", "POS",
    "ATT", "EV", "ARM", "MISE", "CMD", "MSG", "VER", "MODE",
}  # fmt: skip
INT_FORMATS = set("bBhHiI")


def _reader(path: str, binary: bool) -> Any:
    from pymavlink import DFReader  # adapters only

    base = DFReader.DFReader_binary if binary else DFReader.DFReader_text

    class _NoClock(base):  # type: ignore[misc, valid-type]
        def init_clock(self) -> None:  # times are assigned by this module
            self._rewind(keep_messages=True)
            self.clock = None

    return _NoClock(path)


def load_dataflash(path: str, *, binary: bool, require_current: bool = True) -> FlightRecord:
    """Import an ArduPilot DataFlash log; see the module docstring for rules.

    Raises
    ------
    LogError
        Not a DataFlash log, no usable clock, no battery/velocity data, or no current
        (unless ``require_current=False``).
    """
    warnings: list[str] = []
    noise = io.StringIO()
    try:
        with contextlib.redirect_stderr(noise), contextlib.redirect_stdout(noise):
            reader = _reader(path, binary)
            msgs: list[tuple[int, str, dict[str, Any]]] = []
            index = 0
            while True:
                m = reader.recv_msg()
                if m is None:
                    break
                index += 1
                mtype = m.get_type()
                if mtype in WANTED:
                    msgs.append((index, mtype, m.to_dict()))
    except LogError:
        raise
    except Exception as exc:  # pymavlink raises assorted errors on damaged files
        raise LogError(
            f"{path}: not a readable ArduPilot DataFlash log ({type(exc).__name__}: {exc})"
        ) from None
    skipped = [ln for ln in noise.getvalue().splitlines() if "Skipped" in ln]
    if skipped:
        warnings.append(f"{path}: {len(skipped)} damaged stretch(es) skipped ({skipped[0]})")
    if not msgs:
        raise LogError(f"{path}: no DataFlash messages found (is it a DataFlash log?)")
    formats = {name: fmt for name, fmt in reader.formats.items() if isinstance(name, str)}
    if binary:
        formats = {f.name: f for f in reader.formats.values()}

    metadata: dict[str, Any] = {
        "format": "ardupilot-dataflash-" + ("bin" if binary else "text"),
        "autopilot": "ArduPilot",
        "origins": {},
    }
    for _, mtype, d in msgs:
        text = str(d.get("Message", "")) if mtype == "MSG" else ""
        if mtype == "VER" and "FWS" in d:
            text = str(d["FWS"])
        hit = re.search(r"(Ardu\w+|Copter|Plane|Rover)\s+V?(\d+\.\d+(?:\.\d+)?)", text)
        if hit:
            metadata["firmware"] = hit.group(0)
            metadata["firmware_version"] = hit.group(2)
            break

    times = _message_times(msgs, warnings, path)
    by: dict[str, list[int]] = defaultdict(list)
    for k, (_, mtype, _) in enumerate(msgs):
        by[mtype].append(k)

    def col(mtype: str, field: str, *, where: Any = None) -> tuple[np.ndarray, np.ndarray]:
        ks = [k for k in by.get(mtype, []) if field in msgs[k][2]]
        if where is not None:
            ks = [k for k in ks if where(msgs[k][2])]
        t = times[ks] if ks else np.empty(0)
        y = np.array([_num(msgs[k][2][field]) for k in ks], dtype=float)
        return t, y

    def has(mtype: str, field: str) -> bool:
        return any(field in msgs[k][2] for k in by.get(mtype, [])[:1])

    sig: dict[str, RawSignal] = {}
    origins: dict[str, str] = metadata["origins"]

    def put(name: str, t: np.ndarray, y: np.ndarray, kind: str, origin: str) -> None:
        sig[name] = RawSignal.of(t, y, kind, origin)
        origins[name] = origin

    # --- battery
    bat_type = "BAT" if has("BAT", "Volt") else ("CURR" if has("CURR", "Volt") else None)
    if bat_type is None:
        warnings.append(f"{path}: no BAT or CURR messages: no battery voltage or current")
    else:
        where = None
        if bat_type == "BAT" and has("BAT", "Inst"):
            insts = sorted({int(msgs[k][2]["Inst"]) for k in by["BAT"]})
            best, best_med = insts[0], -np.inf
            for inst in insts:
                _, c = col("BAT", "Curr", where=lambda d, i=inst: int(d["Inst"]) == i)
                med = float(np.nanmedian(c)) if c.size else -np.inf
                if med > best_med:
                    best, best_med = inst, med
            metadata["battery_instance"] = best
            if len(insts) > 1:
                warnings.append(
                    f"{path}: {len(insts)} BAT instances; using instance {best} "
                    f"(largest median current) as the one powering the vehicle"
                )

            def where(d: dict[str, Any], i: int = best) -> bool:
                return int(d["Inst"]) == i

        fmt = formats.get(bat_type)
        for field, name, unit in (("Volt", "voltage_v", "V"), ("Curr", "current_a", "A")):
            t, y = col(bat_type, field, where=where)
            scale = 1.0
            if fmt is not None and field in fmt.columns:
                ch = fmt.format[fmt.columns.index(field)]
                if ch in INT_FORMATS:
                    scale = 0.01
                    metadata.setdefault("units_note", {})[field] = (
                        f"{bat_type}.{field} is an integer field ({ch!r}): centi-{unit}"
                    )
            y = y * scale
            if name == "voltage_v" and y.size and np.nanmedian(y) > 100.0:
                warnings.append(
                    f"{path}: {bat_type}.Volt median {np.nanmedian(y):.0f} is not a plausible "
                    "voltage; read as centi-volts"
                )
                y = y / 100.0
                scale *= 0.01
            if name == "current_a":
                y = np.where(y < -0.5, np.nan, y)  # -1 and below: sensor absent
            put(name, t, y, "linear", f"{bat_type}.{field} x {scale:g}")

    # --- velocity
    ekf = next((e for e in ("XKF1", "NKF1", "EKF1") if has(e, "VN")), None)
    if ekf is not None:

        def core0(d: dict[str, Any]) -> bool:
            return int(d.get("C", 0)) == 0

        t, vn = col(ekf, "VN", where=core0)
        _, ve = col(ekf, "VE", where=core0)
        _, vd = col(ekf, "VD", where=core0)
        put("v_h_mps", t, np.hypot(vn, ve), "linear", f"{ekf}.VN,VE")
        put("v_v_mps", t, vd, "linear", f"{ekf}.VD")
        put("v_n_mps", t, vn, "linear", f"{ekf}.VN")
        put("v_e_mps", t, ve, "linear", f"{ekf}.VE")
        wind = next((e for e in ("XKF2", "NKF2", "EKF2") if has(e, "VWN")), None)
        if wind is not None:
            t_w, w_n = col(wind, "VWN", where=core0)
            _, w_e = col(wind, "VWE", where=core0)
            put("wind_n_mps", t_w, w_n, "linear", f"{wind}.VWN")
            put("wind_e_mps", t_w, w_e, "linear", f"{wind}.VWE")
    elif has("GPS", "Spd"):
        t, spd = col("GPS", "Spd")
        put("v_h_mps", t, spd, "linear", "GPS.Spd")
        if has("GPS", "VZ"):
            t, vz = col("GPS", "VZ")
            put("v_v_mps", t, vz, "linear", "GPS.VZ")
    if "v_v_mps" not in sig:
        crate = "CRate" if has("CTUN", "CRate") else ("CRt" if has("CTUN", "CRt") else None)
        if crate is not None:
            t, cr = col("CTUN", crate)
            put("v_v_mps", t, -cr / 100.0, "linear", f"-CTUN.{crate} / 100")
        else:
            warnings.append(f"{path}: no vertical velocity (no EKF, GPS VZ or CTUN climb rate)")
    if "v_h_mps" not in sig:
        warnings.append(f"{path}: no horizontal velocity (no EKF or GPS messages)")

    # --- thrust
    for field in ("ThO", "ThrOut"):
        if has("CTUN", field):
            t, th = col("CTUN", field)
            scale = 1e-3 if th.size and np.nanmax(th) > 1.5 else 1.0
            put("thrust", t, th * scale, "linear", f"CTUN.{field} x {scale:g}")
            break

    # --- altitude, position, attitude
    if has("POS", "RelHomeAlt"):
        put("alt_m", *col("POS", "RelHomeAlt"), "linear", "POS.RelHomeAlt")
    elif has("GPS", "RelAlt"):
        put("alt_m", *col("GPS", "RelAlt"), "linear", "GPS.RelAlt")
    else:
        for field in ("BAlt", "BarAlt"):
            if has("CTUN", field):
                put("alt_m", *col("CTUN", field), "linear", f"CTUN.{field}")
                break
    pos = "POS" if has("POS", "Lat") else ("GPS" if has("GPS", "Lat") else None)
    if pos is not None:
        fix = (lambda d: int(d.get("Status", 3)) >= 3) if pos == "GPS" else None
        t, lat = col(pos, "Lat", where=fix)
        _, lng = col(pos, "Lng", where=fix)
        ok = (lat != 0) | (lng != 0)
        put("lat_deg", t[ok], lat[ok], "linear", f"{pos}.Lat")
        put("lon_deg", t[ok], lng[ok], "linear", f"{pos}.Lng")
    if has("ATT", "Roll"):
        for field, name in (("Roll", "roll_rad"), ("Pitch", "pitch_rad")):
            t, deg = col("ATT", field)
            put(name, t, np.radians(deg), "linear", f"ATT.{field}")
        t, yaw = col("ATT", "Yaw")
        put("yaw_rad", t, np.unwrap(np.radians(yaw)), "linear", "ATT.Yaw")

    # --- armed, in air, mission
    t_ev, ev = col("EV", "Id")
    arm_ev = np.isin(ev, (EV_ARMED, EV_DISARMED))
    t_first = float(np.min(times)) - 1.0  # logs start on the ground, disarmed

    def from_ground(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if y.size and y[0] == 1:
            return np.concatenate([[t_first], t]), np.concatenate([[0.0], y])
        return t, y

    if has("ARM", "ArmState"):
        put("armed", *col("ARM", "ArmState"), "hold", "ARM.ArmState")
    elif np.any(arm_ev):
        put(
            "armed",
            *from_ground(t_ev[arm_ev], (ev[arm_ev] == EV_ARMED).astype(float)),
            "hold",
            "EV 10/11",
        )
    air_ev = np.isin(ev, (EV_TAKEOFF, EV_NOT_LANDED, EV_LAND_COMPLETE, EV_DISARMED))
    if np.any(np.isin(ev, (EV_TAKEOFF, EV_NOT_LANDED, EV_LAND_COMPLETE))):
        up = np.isin(ev[air_ev], (EV_TAKEOFF, EV_NOT_LANDED)).astype(float)
        put("in_air", *from_ground(t_ev[air_ev], up), "hold", "EV 16/28 (up), 18/11 (down)")

    if has("MISE", "CNum"):
        put("mission_seq", *col("MISE", "CNum"), "hold", "MISE.CNum")
    elif has("CMD", "CNum"):
        t, cnum = col("CMD", "CNum")
        armed_sig = sig.get("armed")
        if t.size and armed_sig is not None:
            at = np.searchsorted(armed_sig.time_s, t, side="right") - 1
            armed_then = np.where(at >= 0, armed_sig.values[np.maximum(at, 0)], 0.0) == 1
            gaps = np.diff(t)
            burst = np.zeros(t.size, dtype=bool)
            burst[:-1] |= gaps < 0.05
            burst[1:] |= gaps < 0.05
            keep = armed_then & ~burst & (cnum > 0)  # item 0 is home, never flown to
            if np.any(keep):
                put("mission_seq", t[keep], cnum[keep], "hold", "CMD.CNum (while armed)")

    cmd_rows = _cmd_mission(msgs, by.get("CMD", []))
    if cmd_rows:
        metadata["mission_cmd"] = cmd_rows

    record = build_record(
        sig, source=path, warnings=warnings, metadata=metadata, require_current=require_current
    )
    yaw = record.data["yaw_rad"]
    record.data["yaw_rad"] = np.where(np.isfinite(yaw), np.angle(np.exp(1j * yaw)), np.nan)
    return record


def _cmd_mission(
    msgs: list[tuple[int, str, dict[str, Any]]], ks: list[int]
) -> list[dict[str, Any]]:
    """The mission the log carries as CMD messages: one row per ``CNum``, the last logged.

    ArduPilot logs every item of an uploaded mission (and each command as it starts) as
    ``CMD``: ``CNum`` the item (0 = home), ``CId`` the MAV_CMD, ``Prm1``-``Prm4`` where the
    firmware logs them (3.x logs ``Prm1`` only), ``Lat``/``Lng`` (deg), ``Alt`` (m: AMSL for
    home, else in ``Frame``, relative to home when the log has no frame). Empty without at
    least one item beyond home.
    """
    rows: dict[int, dict[str, Any]] = {}
    for k in ks:
        d = msgs[k][2]
        n, cid = _num(d.get("CNum")), _num(d.get("CId"))
        if not (np.isfinite(n) and np.isfinite(cid)) or n < 0:
            continue
        frame = _num(d.get("Frame"))
        rows[int(n)] = {
            "seq": int(n),
            "command": int(cid),
            "params": [_num(d.get(f"Prm{i}", 0.0)) for i in range(1, 5)],
            "lat_deg": _num(d.get("Lat")),
            "lon_deg": _num(d.get("Lng")),
            "alt_m": _num(d.get("Alt")),
            "frame": int(frame) if np.isfinite(frame) else None,
        }
    if not any(n > 0 for n in rows):
        return []
    return [rows[n] for n in sorted(rows)]


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _message_times(
    msgs: list[tuple[int, str, dict[str, Any]]], warnings: list[str], path: str
) -> np.ndarray:
    """Seconds on the log's clock for every message (module docstring, **Time**)."""
    n = len(msgs)
    idx = np.array([m[0] for m in msgs], dtype=float)
    candidates: list[tuple[str, list[int], list[float]]] = []
    us_k, us_t, ms_k, ms_t, gw_k, gw_t = [], [], [], [], [], []
    for k, (_, mtype, d) in enumerate(msgs):
        if "TimeUS" in d:
            us_k.append(k)
            us_t.append(float(d["TimeUS"]) * 1e-6)
        if mtype == "GPS":
            if "T" in d:
                ms_k.append(k)
                ms_t.append(float(d["T"]) * 1e-3)
            tow = d.get("TimeMS", d.get("Time"))
            if tow is not None and int(d.get("Status", 3)) >= 2:
                gw_k.append(k)
                gw_t.append(float(d.get("Week", 0)) * 604800.0 + float(tow) * 1e-3)
        elif "TimeMS" in d:
            ms_k.append(k)
            ms_t.append(float(d["TimeMS"]) * 1e-3)
    candidates = [
        ("TimeUS", us_k, us_t),
        ("ms since boot", ms_k, ms_t),
        ("GPS time of week", gw_k, gw_t),
    ]
    for label, ks, ts in candidates:
        if len(ks) < 2:
            continue
        order = np.argsort(ks, kind="stable")
        k_arr = np.asarray(ks)[order]
        t_arr = np.asarray(ts)[order]
        # keep a non-decreasing chain: a stamp below the running maximum is a glitch/reboot
        if label == "TimeUS":  # every message carries its own true stamp: trust it
            keep = np.ones(t_arr.size, dtype=bool)
        else:
            keep = t_arr >= np.maximum.accumulate(t_arr)
        if np.count_nonzero(~keep):
            warnings.append(
                f"{path}: {np.count_nonzero(~keep)} {label} stamps went backwards; ignored"
            )
        k_arr, t_arr = k_arr[keep], t_arr[keep]
        if t_arr[-1] - t_arr[0] <= 0:
            continue
        i_a = idx[k_arr]
        out = np.interp(idx, i_a, t_arr)
        # before the first and after the last stamp: extrapolate the mean message rate
        rate = (i_a[-1] - i_a[0]) / (t_arr[-1] - t_arr[0])
        before, after = idx < i_a[0], idx > i_a[-1]
        out[before] = t_arr[0] - (i_a[0] - idx[before]) / rate
        out[after] = t_arr[-1] + (idx[after] - i_a[-1]) / rate
        power = np.array([m[1] in ("CURR", "BAT") for m in msgs])
        n_out = int(np.count_nonzero(power & (before | after)))
        if n_out:
            warnings.append(
                f"{path}: {n_out} battery message(s) lie before the first or after the last "
                f"{label} stamp; placed by the mean message rate ({rate:.0f} msg/s), so "
                "their times are approximate"
            )
        return out
    raise LogError(
        f"{path}: no usable clock in {n} messages (no TimeUS, TimeMS or GPS time): "
        "cannot place samples in time"
    )
