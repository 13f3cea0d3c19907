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
It measures; nothing is fitted to the simulator beyond the per-vehicle regressions above.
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


def _replay(argv: list[str]) -> dict[str, Any]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        status = flightmargin(argv)
    if status != 0:
        raise RuntimeError(f"flightmargin {' '.join(argv)} exited {status}")
    result: dict[str, Any] = json.loads(out.getvalue())
    return result


def in_flight(record: FlightRecord) -> dict[str, np.ndarray]:
    """In-flight samples: v_v, ground and air horizontal speed (m/s), power (W)."""
    keep, _ = in_flight_mask(record)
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


def _features(v_v: np.ndarray, v_h: np.ndarray) -> np.ndarray:
    return np.column_stack([np.ones_like(v_h), v_v, v_h, v_h * v_h])


def _completed(path: Path) -> bool:
    for line in path.open(encoding="utf-8"):
        if line.startswith("# metadata:"):
            return bool(json.loads(line.split(":", 1)[1])["end_reason"] == "mission_complete")
    return False


def vehicle_floor(vdir: Path) -> list[dict[str, float]]:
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
        if not _completed(path):
            continue  # the battery ended it: there is no mission energy to compare
        record = load_flight_log(path)
        s = in_flight(record)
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
        own = _replay(["replay", str(path), "--vehicle", str(profile), "--json"])
        flown = _replay(
            ["replay", str(path), "--vehicle", str(profile), "--mission", str(mission), "--json"]
        )
        row["replay, own velocities"] = float(own["max_abs_error_s"])
        row["replay, --mission"] = float(flown["max_abs_error_s"])
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("keep_dirs", nargs="+", type=Path, help="bench_population --keep-dir")
    args = parser.parse_args(argv)
    rows: list[dict[str, float]] = []
    for keep in args.keep_dirs:
        for vdir in sorted(keep.glob("vehicle-*")):
            rows += vehicle_floor(vdir)
    if not rows:
        print("no completed held-out flights in " + ", ".join(map(str, args.keep_dirs)))
        return 1
    print(f"{len(rows)} completed held-out flights")
    print("take-off floor |E_R - E^_R| / P_m with the velocities known, s (med / p90 / max):")
    for name in (*METHODS, "replay, own velocities", "replay, --mission"):
        if name == "replay, own velocities":
            print("whole-flight max |E_R - E^_R| / P_m, s (med / p90 / max):")
        v = np.array([r[name] for r in rows])
        print(f"  {name:32s} {np.median(v):5.1f} / {np.percentile(v, 90):5.1f} / {v.max():5.1f}")
    print("aims (bench_population, in flight): median <= 3.5 s, p90 <= 7 s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
