"""Benchmark: how much of the take-off energy error is the wind (issue 9's in-flight aim).

Run after ``python bench/bench_population.py --keep-dir DIR`` (which keeps each vehicle's
training and held-out flights, its fitted profile and missions)::

    python bench/bench_wind_floor.py DIR [DIR ...]

``bench_population`` reports the in-flight ``max |E_R - E^_R| / P_m`` over the waypoints of
a flight, and its first waypoint is take-off, where E^_R is still the pre-flight estimate.
So no in-flight correction can bring that figure below the take-off error. This bench
measures that floor when the velocities of the whole flight are known exactly (no
navigation or timing error): for each held-out flight that completed its mission,
``|mean measured power - mean predicted power| / mean measured power x flight time``, in
seconds, for

* ``constant``: the training flights' mean power;
* ``linear, ground speed``: least squares of power on (1, v_v, v_h, v_h^2) with v_h the
  horizontal ground speed, as FlightMargin's inputs are;
* ``trained model, ground speed``: the profile's own subsystem 1 (what ``train-power``
  wrote) on the flight's velocities;
* ``linear, airspeed (true wind)``: the same regression with v_h replaced by the horizontal
  airspeed ``|v_ground - w|``, from the simulator's true wind columns (``wind_n_mps``,
  ``wind_e_mps``) and the ground velocity differentiated from latitude and longitude. An
  oracle: a real autopilot gives a noisy estimate of the wind, and a forecast before
  take-off is rougher still.

Beside them it runs ``flightmargin replay FLIGHT`` without ``--mission`` (the estimator
predicting from the flight's own velocities) and with it, for the whole in-flight maximum.

**Before take-off, on the planned segments** (``flightmargin evaluate --json``: its segments,
and its legs for each segment's heading), what a wind-aware model would give the go/no-go:
the linear regression on ground speed, the one on airspeed with the flight's true mean wind
as the forecast (the simulator's ``wind_mean_kmh`` and ``wind_from_deg``), the same with a
forecast error (speed x (1 + 0.3 z), direction + 9 z degrees, z standard normal, seeded),
and the airspeed model with no wind given (calm assumed); and the ground-speed plan's mean
power over the time the flight really took (what a perfect time model would give). It measures;
nothing is fitted to the simulator beyond the per-vehicle regressions above.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.cli import main as flightmargin
from app.core.record import FlightRecord
from app.logs.loader import load_flight_log
from app.logs.training import in_flight_mask
from app.profiles import load_vehicle

EARTH_RADIUS_M = 6_371_000.0
METHODS = (
    "constant",
    "linear, ground speed",
    "trained model, ground speed",
    "linear, airspeed (true wind)",
)


def cli_json(argv: list[str], *, ok: tuple[int, ...] = (0,)) -> dict[str, Any]:
    """``flightmargin ARGV --json`` in this process; ``ok`` the exit statuses that still
    carry a report (``evaluate`` exits 1 for a NO-GO)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        status = flightmargin(argv)
    if status not in ok:
        raise RuntimeError(f"flightmargin {' '.join(argv)} exited {status}")
    result: dict[str, Any] = json.loads(out.getvalue())
    return result


def in_flight(record: FlightRecord, *, whole_flight: bool = False) -> dict[str, np.ndarray]:
    """v_v, ground and air horizontal speed (m/s) and power (W) of the samples training
    selects (:func:`app.logs.training.in_flight_mask`), or with ``whole_flight`` of every
    airborne sample (take-off to landing, what a mission's energy covers)."""
    keep = (record["in_air"] == 1) if whole_flight else in_flight_mask(record)[0]
    t = record["time_s"]
    lat = np.radians(record["lat_deg"])
    v_n = np.gradient(lat, t) * EARTH_RADIUS_M
    v_e = np.gradient(np.radians(record["lon_deg"]), t) * EARTH_RADIUS_M * np.cos(lat)
    v_air = np.hypot(v_n - record["wind_n_mps"], v_e - record["wind_e_mps"])
    return {
        "v_v": record["v_v_mps"][keep],
        "v_h": record["v_h_mps"][keep],
        "v_air": v_air[keep],
        "power": record["power_w"][keep],
    }


def planned_airspeed_mps(report: dict[str, Any], wind_n_mps: float, wind_e_mps: float) -> Any:
    """Horizontal airspeed of each planned segment: its leg's heading at its ground speed,
    against a steady wind (vertical segments and holds fly in the wind itself)."""
    legs = report["legs"]
    north = np.diff([0.0, *(lg["north_m"] for lg in legs)])
    east = np.diff([0.0, *(lg["east_m"] for lg in legs)])
    length = np.hypot(north, east)
    moving = length > 0.5
    u_n = np.where(moving, north / np.where(moving, length, 1.0), 0.0)
    u_e = np.where(moving, east / np.where(moving, length, 1.0), 0.0)
    leg = np.array([seg["leg"] for seg in report["segments"]])
    v_h = np.array([seg["v_h_mps"] for seg in report["segments"]])
    return np.hypot(v_h * u_n[leg] - wind_n_mps, v_h * u_e[leg] - wind_e_mps)


def _features(v_v: np.ndarray, v_h: np.ndarray) -> np.ndarray:
    return np.column_stack([np.ones_like(v_h), v_v, v_h, v_h * v_h])


def _metadata(path: Path) -> dict[str, Any]:
    for line in path.open(encoding="utf-8"):
        if line.startswith("# metadata:"):
            meta: dict[str, Any] = json.loads(line.split(":", 1)[1])
            return meta
    return {}


def vehicle_floor(vdir: Path, rng: np.random.Generator) -> list[dict[str, float]]:
    """Per completed held-out flight of one kept vehicle: the floor of each method, in s."""
    profile = vdir / "vehicle-flight.json"
    if not profile.exists():
        profile = vdir / "vehicle.json"
    model = load_vehicle(str(profile)).power_model
    train = [in_flight(load_flight_log(p)) for p in sorted(vdir.glob("train-*.csv"))]
    cat = {k: np.concatenate([s[k] for s in train]) for k in train[0]}
    coef_ground = np.linalg.lstsq(_features(cat["v_v"], cat["v_h"]), cat["power"], rcond=None)[0]
    coef_air = np.linalg.lstsq(_features(cat["v_v"], cat["v_air"]), cat["power"], rcond=None)[0]
    p_const = float(np.mean(cat["power"]))
    rows = []
    for path in sorted(vdir.glob("val-*.csv")):
        meta = _metadata(path)
        if meta.get("end_reason") != "mission_complete":
            continue  # the battery ended it: there is no mission energy to compare
        record = load_flight_log(path)
        s = in_flight(record, whole_flight=True)
        dt = float(np.median(np.diff(record["time_s"])))
        flight_s = s["power"].size * dt
        p_meas = float(np.mean(s["power"]))
        predicted = {
            "constant": p_const,
            "linear, ground speed": float(np.mean(_features(s["v_v"], s["v_h"]) @ coef_ground)),
            "trained model, ground speed": float(np.mean(model.power_now_w(s["v_v"], s["v_h"]))),
            "linear, airspeed (true wind)": float(
                np.mean(_features(s["v_v"], s["v_air"]) @ coef_air)
            ),
        }
        row = {m: abs(p_meas - p) / p_meas * flight_s for m, p in predicted.items()}
        mission = next(vdir.glob(f"{path.stem}-*"))
        own = cli_json(["replay", str(path), "--vehicle", str(profile), "--json"])
        flown = cli_json(
            ["replay", str(path), "--vehicle", str(profile), "--mission", str(mission), "--json"]
        )
        row["replay, own velocities"] = float(own["max_abs_error_s"])
        row["replay, --mission"] = float(flown["max_abs_error_s"])
        # before take-off, on evaluate's planned segments
        report = cli_json(
            ["evaluate", str(mission), "--vehicle", str(profile), "--json"], ok=(0, 1)
        )
        seg = report["segments"]
        v_v = np.array([x["v_v_mps"] for x in seg])
        v_h = np.array([x["v_h_mps"] for x in seg])
        dur = np.array([x["duration_s"] for x in seg])
        energy_j = float(np.sum(s["power"]) * dt)  # take-off to landing, as the plan

        speed, toward = meta["wind_mean_kmh"] / 3.6, np.radians(meta["wind_from_deg"] + 180.0)
        noisy_speed = speed * max(0.0, 1.0 + 0.3 * rng.standard_normal())
        noisy_toward = toward + np.radians(9.0) * rng.standard_normal()
        exact = planned_airspeed_mps(report, speed * np.cos(toward), speed * np.sin(toward))
        rough = planned_airspeed_mps(
            report, noisy_speed * np.cos(noisy_toward), noisy_speed * np.sin(noisy_toward)
        )
        ground_w = _features(v_v, v_h) @ coef_ground
        row["pre: linear, ground speed, flown time"] = (
            abs(energy_j - float(np.sum(ground_w * dur)) / float(np.sum(dur)) * flight_s) / p_meas
        )
        planned_w = {
            "pre: linear, ground speed": ground_w,
            "pre: airspeed, exact forecast": _features(v_v, exact) @ coef_air,
            "pre: airspeed, rough forecast": _features(v_v, rough) @ coef_air,
            "pre: airspeed, no wind given": _features(v_v, v_h) @ coef_air,
        }
        for name, power_w in planned_w.items():
            row[name] = abs(energy_j - float(np.sum(power_w * dur))) / p_meas
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("keep_dirs", nargs="+", type=Path, help="bench_population --keep-dir")
    parser.add_argument("--seed", type=int, default=0, help="of the forecast errors")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rows: list[dict[str, float]] = []
    for keep in args.keep_dirs:
        for vdir in sorted(keep.glob("vehicle-*")):
            rows += vehicle_floor(vdir, rng)
    if not rows:
        print("no completed held-out flights in " + ", ".join(map(str, args.keep_dirs)))
        return 1
    print(f"{len(rows)} completed held-out flights")
    print("take-off floor |E_R - E^_R| / P_m with the velocities known, s (med / p90 / max):")
    pre = [k for k in rows[0] if k.startswith("pre: ")]
    for name in (*METHODS, "replay, own velocities", "replay, --mission", *pre):
        if name == "replay, own velocities":
            print("whole-flight max |E_R - E^_R| / P_m, s (med / p90 / max):")
        if name == pre[0]:
            print("before take-off, evaluate's planned segments, |E_R - E^_R| / P_m, s:")
        v = np.array([r[name] for r in rows])
        print(f"  {name:32s} {np.median(v):5.1f} / {np.percentile(v, 90):5.1f} / {v.max():5.1f}")
    print("aims (bench_population, in flight): median <= 3.5 s, p90 <= 7 s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
