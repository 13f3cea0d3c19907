"""Pre-flight evaluation time: the 100-waypoint QGC grid and a 10,000-waypoint mission.

Prints the best of 5 for the evaluation alone (legs planned once) and with leg planning;
the baseline in the same run is parsing the same mission file, so the ratio says how much
of a request the evaluation itself costs.

    python bench/bench_evaluate.py
"""

from __future__ import annotations

import time
from pathlib import Path

from app.core.mission.evaluate import evaluate_mission
from app.core.mission.legs import plan_legs
from app.core.mission.model import HomePosition, MissionItem
from app.core.mission.parse import mission_from_items, read_mission_file
from app.profiles import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
GRID = ROOT / "tests" / "data" / "missions" / "qgroundcontrol__100Waypoints.waypoints.txt"
VEHICLE = load_vehicle("paper-hexarotor")
HOME = HomePosition(47.397742, 8.545594, 488.0)


def _grid(n: int) -> list[MissionItem]:
    items = [MissionItem(1, 22, 3, (0, 0, 0, 0), 0, 0, 30)]
    for k in range(n):
        north, east = 50.0 * (k // 2), 0.0 if k % 4 in (0, 3) else 200.0
        lat = HOME.lat_deg + north / 111_320.0
        lon = HOME.lon_deg + east / 75_000.0
        items.append(MissionItem(k + 2, 16, 3, (0, 0, 0, 0), lat, lon, 30))
    items.append(MissionItem(n + 2, 20, 3, (0, 0, 0, 0), 0, 0, 0))
    return items


def best_of(fn, n: int = 5) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parse_s = best_of(lambda: read_mission_file(GRID))
    cases = {
        "100-waypoint grid": read_mission_file(GRID),
        "10,000 waypoints": mission_from_items(_grid(10_000), HOME),
    }
    print(f"parse the 100-waypoint file (baseline): {parse_s * 1e3:8.2f} ms")
    for label, m in cases.items():
        legs = plan_legs(m, VEHICLE.navigation)
        eval_s = best_of(lambda m=m, legs=legs: evaluate_mission(m, VEHICLE, 1.0, legs=legs))
        all_s = best_of(lambda m=m: evaluate_mission(m, VEHICLE, 1.0))
        print(
            f"{label:>18}: {len(legs):6d} legs  evaluate {eval_s * 1e3:8.2f} ms  "
            f"with leg planning {all_s * 1e3:8.2f} ms  ({all_s / parse_s:6.1f}x the parse)"
        )


if __name__ == "__main__":
    main()
