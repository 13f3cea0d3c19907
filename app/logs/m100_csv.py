"""The per-flight CSVs of the DJI Matrice 100 delivery data set into a :class:`FlightRecord`.

Source: Rodrigues et al., *Data Collected with Package Delivery Quadcopter Drone*, Carnegie
Mellon University (2020), doi:10.1184/R1/12683453, described in *In-flight positional and
energy use data set of a DJI Matrice 100 quadcopter for small package delivery*, Scientific
Data 8, 155 (2021); CC BY 4.0. Files are read as published, plain or gzipped.

Columns used (header ``time,wind_speed,wind_angle,battery_voltage,battery_current,...``):

* ``time`` s from the start of the recording (about 5-10 Hz).
* ``battery_voltage`` V and ``battery_current`` A (positive while discharging), so
  ``power_w = voltage_v * current_a`` (:mod:`app.logs.build`).
* ``velocity_x/y/z`` are in the **body frame**: rotated with the attitude quaternion
  ``orientation_x/y/z/w`` they give the ground velocity east, north, up (checked against
  the GNSS track: their integral follows the track's length and the altitude's climb, where
  the raw ``velocity_z`` does not). They enter the record once, here, in NED:
  ``v_n_mps = north``, ``v_e_mps = east``, ``v_v_mps = -up`` (positive down),
  ``v_h_mps = hypot(north, east)``.
* ``position_x`` longitude, ``position_y`` latitude (deg), ``position_z`` altitude above sea
  level (m): ``alt_m`` is above the altitude at take-off (the ground the flight left).
* ``wind_speed`` (m/s): an anemometer on the drone measures the air relative to the moving
  vehicle, i.e. the **airspeed**; kept as ``airspeed_mps``. It is not a ground wind, so the
  record has no ``wind_n_mps``/``wind_e_mps``.
* The quaternion (ENU world, body forward-left-up) as NED roll, pitch and yaw.

There is no thrust, arming, landing or mission signal, so (:func:`airborne_mask`):

* ``armed`` while the motors draw current (above :data:`MOTORS_ON_A`);
* ``in_air`` from the motion and the current together: within one stretch of
  rotor-carrying current (above :data:`LIFT_FRACTION` of the flight's 95th-percentile current:
  the M100 hovers near 20 A and idles on the ground near 3 A; or less while it moves with its
  motors on, as when it brakes from cruise), from the first instant the
  INS sees motion (3-D speed above :data:`MOVING_MPS`) to the last, and only when that stretch
  climbs at least :data:`MIN_CLIMB_M`; a stretch the recording starts in (the data set's
  hover tests begin in the air) is airborne from its first sample when it moves at all, and
  one it ends in to its last. The motors spin up on the ground at hover current
  for seconds before the lift-off (a current threshold alone counts them as flight) and they
  idle after the touchdown (motion alone would stop at the last descent).

The flight's payload and programmed speed come from ``parameters.csv`` beside the file when it
lists the flight (``flight`` = the file name before ``.csv``): ``metadata["payload_kg"]``,
``["programmed_speed_mps"]``, ``["programmed_altitude_m"]``, ``["date"]``, ``["route"]``.
"""

from __future__ import annotations

import csv
import gzip
import io
from pathlib import Path
from typing import Any

import numpy as np

from app.core.record import FlightRecord
from app.logs.build import build_record
from app.logs.errors import LogError
from app.logs.resample import RawSignal

HEADER_PREFIX = "time,wind_speed,wind_angle,battery_voltage,battery_current"
REQUIRED = (
    "time", "wind_speed", "battery_voltage", "battery_current", "position_x", "position_y",
    "position_z", "orientation_x", "orientation_y", "orientation_z", "orientation_w",
    "velocity_x", "velocity_y", "velocity_z",
)  # fmt: skip
GZIP_MAGIC = b"\x1f\x8b"

MOTORS_ON_A = 0.5
"""Above this the ESCs drive the motors (the data set's ground tests: -0.2 A with the motors
off, 1.5 A spinning slowly without lift)."""
LIFT_FRACTION = 0.35
"""Current carrying the vehicle's weight, as a share of the flight's 95th-percentile current
(hover about 80 %, ground idle after touchdown about 15 %)."""
MOVING_MPS = 0.3
"""3-D INS speed above which the vehicle moves (at rest on the ground it reads 0.01-0.03)."""
MIN_CLIMB_M = 1.0
"""A stretch that never climbs this high is a ground run, not a flight."""
SMOOTH_S = 0.5


def read_text(path: str | Path) -> str:
    """The file's text, gunzipped when it starts with the gzip magic."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if raw[:2] == GZIP_MAGIC:
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise LogError(f"{p}: a gzip file that does not decompress ({exc})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise LogError(f"{p}: not a text CSV file") from None


def is_m100_header(first_line: str) -> bool:
    return first_line.replace(" ", "").startswith(HEADER_PREFIX)


def flight_parameters(path: str | Path) -> dict[str, Any]:
    """The row of ``parameters.csv`` beside ``path`` for this flight, in SI units ({} if none)."""
    p = Path(path)
    table = p.parent / "parameters.csv"
    flight = p.name.split(".csv")[0]
    if not table.is_file():
        return {}
    try:
        rows = list(csv.DictReader(table.read_text(encoding="utf-8-sig").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error):
        return {}
    row = next((r for r in rows if (r.get("flight") or "").strip() == flight), None)
    if row is None:
        return {}
    out: dict[str, Any] = {"parameters_file": str(table), "flight": flight}

    def number(key: str) -> float | None:
        try:
            v = float(row.get(key) or "nan")
        except ValueError:
            raise LogError(
                f"{table}: flight {flight}, column {key}: {row.get(key)!r} is not a number"
            ) from None
        return v if np.isfinite(v) else None

    payload_g = number("payload")
    if payload_g is not None:
        out["payload_kg"] = payload_g / 1000.0
    speed = number("speed")
    if speed is not None:
        out["programmed_speed_mps"] = speed
    altitude = number("altitude")
    if altitude is not None:
        out["programmed_altitude_m"] = altitude
    for key in ("date", "local_time", "route"):
        if row.get(key):
            out[key] = row[key].strip()
    return out


def _smooth(x: np.ndarray, t: np.ndarray, width_s: float) -> np.ndarray:
    """Centred moving average over about ``width_s`` (the raw clock jitters around 0.1 s)."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
    n = max(round(width_s / dt), 1)
    if n <= 1 or x.size < n:
        return x
    kernel = np.ones(n) / n
    return np.convolve(np.pad(x, (n // 2, n - 1 - n // 2), mode="edge"), kernel, mode="valid")


def body_to_enu(quat_xyzw: np.ndarray, v_body: np.ndarray) -> np.ndarray:
    """Rotate body-frame vectors, shape (3, N), by unit quaternions (x, y, z, w), shape (4, N)."""
    x, y, z, w = quat_xyzw
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    norm = np.where(norm > 0, norm, 1.0)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip
    return np.einsum("ijn,jn->in", rot, v_body)


def airborne_mask(
    time_s: np.ndarray, speed_mps: np.ndarray, v_up_mps: np.ndarray, current_a: np.ndarray
) -> np.ndarray:
    """The module's airborne rule on the raw samples, shape (N,)."""
    n = time_s.size
    air = np.zeros(n, dtype=bool)
    finite_i = current_a[np.isfinite(current_a)]
    if finite_i.size == 0:
        return air
    lift_a = max(LIFT_FRACTION * float(np.percentile(finite_i, 95)), MOTORS_ON_A)
    current = _smooth(np.nan_to_num(current_a), time_s, SMOOTH_S)
    moving = _smooth(np.nan_to_num(speed_mps), time_s, SMOOTH_S) > MOVING_MPS
    # braking from cruise draws less than hover for a second or two: still flying while
    # the vehicle moves with its motors on
    lifting = (current > lift_a) | (moving & (current > MOTORS_ON_A))
    dt = np.diff(time_s, prepend=time_s[0])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lifting.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        idx = np.flatnonzero(moving[start:stop])
        if idx.size == 0:
            continue
        # the recording began (or ended) in the air: no lift-off (touchdown) to find there
        a = start if start == 0 else start + int(idx[0])
        b = stop if stop == n else start + int(idx[-1]) + 1
        height = np.cumsum(np.nan_to_num(v_up_mps[a:b]) * dt[a:b])
        moved_s = float(np.sum(dt[start:stop][moving[start:stop]]))
        if float(np.max(height)) >= MIN_CLIMB_M or (start == 0 and moved_s >= 1.0):
            air[a:b] = True
    return air


def _quat_to_ned_euler(qx, qy, qz, qw):
    """Roll, pitch, yaw (NED, ZYX) of an ENU/forward-left-up quaternion."""
    roll = np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    # FLU -> FRD flips pitch; ENU yaw from east counter-clockwise -> NED from north clockwise
    yaw_ned = (np.pi / 2 - yaw + np.pi) % (2 * np.pi) - np.pi
    return roll, -pitch, yaw_ned


def load_m100_csv(
    path: str | Path, *, text: str | None = None, require_current: bool = True
) -> FlightRecord:
    """Import one flight CSV of the M100 data set; see the module docstring.

    Raises
    ------
    LogError
        Missing columns, non-numbers, no samples, naming the file, line and column.
    """
    p = str(path)
    body = read_text(path) if text is None else text
    lines = body.splitlines()
    if not lines or not is_m100_header(lines[0]):
        raise LogError(f"{p}: not a DJI Matrice 100 flight CSV (header {HEADER_PREFIX},...)")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise LogError(f"{p}: line 1: header lacks column(s) {', '.join(missing)}")
    try:
        arr = np.loadtxt(io.StringIO(body), delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except ValueError:
        for i, line in enumerate(lines[1:], start=2):
            cells = line.split(",")
            if not line.strip():
                continue
            if len(cells) != len(header):
                raise LogError(
                    f"{p}: line {i}: {len(cells)} fields, header has {len(header)}"
                ) from None
            for j, c in enumerate(cells):
                try:
                    float(c)
                except ValueError:
                    raise LogError(
                        f"{p}: line {i}, column {j + 1} ({header[j]}): {c!r} is not a number"
                    ) from None
        raise LogError(f"{p}: not a readable M100 flight CSV") from None
    if arr.shape[0] < 2:
        raise LogError(f"{p}: fewer than two samples after the header")
    col = {name: arr[:, k] for k, name in enumerate(header)}
    t = col["time"]
    back = np.flatnonzero(~(np.diff(t) > 0))
    if back.size:
        raise LogError(
            f"{p}: line {int(back[0]) + 3}, column 1 (time): time does not increase "
            f"({t[back[0]]:g} s then {t[back[0] + 1]:g} s)"
        )
    quat = np.vstack([col["orientation_x"], col["orientation_y"], col["orientation_z"],
                      col["orientation_w"]])  # fmt: skip
    east, north, up = body_to_enu(
        quat, np.vstack([col["velocity_x"], col["velocity_y"], col["velocity_z"]])
    )
    current = col["battery_current"]
    speed = np.sqrt(east**2 + north**2 + up**2)
    air = airborne_mask(t, speed, up, current)
    armed = (_smooth(np.nan_to_num(current), t, SMOOTH_S) > MOTORS_ON_A) | air
    alt = col["position_z"]
    ground_m = float(alt[np.flatnonzero(air)[0]]) if air.any() else float(alt[0])
    roll, pitch, yaw = _quat_to_ned_euler(*quat)

    origins: dict[str, str] = {}
    sig: dict[str, RawSignal] = {}

    def put(name: str, values: np.ndarray, origin: str, kind: str = "linear") -> None:
        sig[name] = RawSignal.of(t, values, kind, origin)
        origins[name] = origin

    rotated = "velocity_x/y/z rotated by orientation_x/y/z/w"
    put("voltage_v", col["battery_voltage"], "battery_voltage")
    put("current_a", current, "battery_current")
    put("v_n_mps", north, f"{rotated} (north)")
    put("v_e_mps", east, f"{rotated} (east)")
    put("v_h_mps", np.hypot(north, east), f"{rotated} (horizontal norm)")
    put("v_v_mps", -up, f"{rotated} (-up: NED down)")
    put("alt_m", alt - ground_m, "position_z above the take-off altitude")
    put("lat_deg", col["position_y"], "position_y")
    put("lon_deg", col["position_x"], "position_x")
    put("roll_rad", roll, "orientation quaternion (ENU/FLU to NED/FRD)")
    put("pitch_rad", pitch, "orientation quaternion (ENU/FLU to NED/FRD)")
    put("yaw_rad", yaw, "orientation quaternion (ENU/FLU to NED/FRD)")
    put("airspeed_mps", col["wind_speed"], "wind_speed (anemometer on the vehicle)")
    put("armed", armed.astype(float), f"battery_current above {MOTORS_ON_A} A", "hold")
    put("in_air", air.astype(float),
        "motion and rotor current (app.logs.m100_csv.airborne_mask)", "hold")  # fmt: skip

    metadata: dict[str, Any] = {
        "format": "dji-m100-csv",
        "autopilot": "DJI",
        "vehicle": "DJI Matrice 100",
        "dataset": "Rodrigues et al. 2020, doi:10.1184/R1/12683453 (CC BY 4.0)",
        "origins": origins,
        "takeoff_altitude_amsl_m": ground_m,
    }
    metadata.update(flight_parameters(path))
    warnings: list[str] = []
    if not air.any():
        warnings.append(
            f"{p}: no airborne stretch (no motion with rotor current climbing {MIN_CLIMB_M} m): "
            "a ground run"
        )
    return build_record(
        sig, source=p, warnings=warnings, metadata=metadata, require_current=require_current
    )
