"""Mission upload parsing against ``json.loads`` of the same bytes, in the same run.

A 10,000-waypoint QGroundControl plan (4-space indented, as QGroundControl writes it) is
made from the box mission's waypoint; both sides are timed in CPU seconds (best of N: the
machine is shared) and the ratio is printed with issue 22's budget (parse <= 3x loads).

    python bench/bench_parse.py [-n 5] [--waypoints 10000]
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from collections.abc import Callable
from pathlib import Path

from app.services.missions import parse_mission

REPO = Path(__file__).resolve().parents[1]
BOX = REPO / "tests" / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
BUDGET = 3.0


def big_plan(n: int) -> bytes:
    plan = json.loads(BOX.read_text())
    items = plan["mission"]["items"]
    waypoint = items[1]
    body = []
    for k in range(n):
        w = copy.deepcopy(waypoint)
        w["doJumpId"] = k + 2
        w["params"][4] += k * 1e-5
        body.append(w)
    plan["mission"]["items"] = [items[0], *body, items[-1]]
    return json.dumps(plan, indent=4).encode()


def best_cpu_s(f: Callable[[], object], n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.process_time()
        f()
        times.append(time.process_time() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=5, help="runs of each (default 5)")
    ap.add_argument("--waypoints", type=int, default=10_000)
    args = ap.parse_args()
    raw = big_plan(args.waypoints)
    loads = best_cpu_s(lambda: json.loads(raw), args.n)
    parse = best_cpu_s(lambda: parse_mission(raw, filename="big.plan"), args.n)
    ratio = parse / loads
    print(f"{args.waypoints} waypoints, {len(raw) / 1e6:.1f} MB")
    print(f"json.loads     {loads * 1e3:8.1f} ms CPU")
    print(f"parse_mission  {parse * 1e3:8.1f} ms CPU  ({ratio:.1f}x; budget {BUDGET:g}x: "
          f"{'met' if ratio <= BUDGET else 'MISSED'})")  # fmt: skip


if __name__ == "__main__":
    main()
