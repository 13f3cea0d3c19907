"""``flightmargin plan-from-log LOG --out route.plan``: the mission flown in a recorded flight."""

from __future__ import annotations

import argparse
from typing import Any

from app.cli import UserError, emit

FLAGS = {
    "tolerance_m": "--tolerance-m",
    "alt_tolerance_m": "--alt-tolerance-m",
    "speed_mps": "--speed-mps",
    "climb_rate_mps": "--climb-rate-mps",
}


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plan-from-log",
        help="turn a recorded flight into a mission (.plan): turning points, altitudes, speeds",
        description=(
            "Read a flight log (any format import-log reads), find the turning points of its "
            "horizontal track (Ramer-Douglas-Peucker at --tolerance-m), their altitudes, the "
            "ground speed of each leg, the dwell at each corner, the climb rate at take-off "
            "and the descent steps to the touchdown, and write them as a QGroundControl "
            ".plan that evaluate reads: 'this route again, with 500 g'."
        ),
    )
    p.add_argument("log", help="flight log file")
    p.add_argument("--out", required=True, help=".plan file to write")
    p.add_argument("--tolerance-m", type=float, default=5.0,
                   help="horizontal RDP tolerance: a corner leaves the straight line by more "
                   "than this (default 5 m)")  # fmt: skip
    p.add_argument("--alt-tolerance-m", type=float, default=2.0,
                   help="altitude tolerance of the descent steps (default 2 m)")  # fmt: skip
    p.add_argument("--speed-mps", type=float, default=None,
                   help="fly every leg at this ground speed (the programmed speed) instead of "
                   "the speeds measured on the track")  # fmt: skip
    p.add_argument("--climb-rate-mps", type=float, default=None,
                   help="climb at this rate at take-off instead of the measured one")  # fmt: skip
    p.set_defaults(func=run, flags=FLAGS)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from app.services.files import resolve_output, write_atomic
    from app.services.plan_from_log import describe, plan_from_log

    label = f"--out {args.out}"
    resolve_output(args.out, label=label)
    path = Path(args.log)
    if not path.is_file():
        raise UserError(f"{path}: no such file" if not path.exists() else f"{path}: not a file")
    result = plan_from_log(
        args.log, path, tolerance_m=args.tolerance_m, alt_tolerance_m=args.alt_tolerance_m,
        speed_mps=args.speed_mps, climb_rate_mps=args.climb_rate_mps,
    )  # fmt: skip
    write_atomic(args.out, result.plan_bytes, label=label)
    lines = describe(result)
    lines.append(f"wrote {len(result.mission.items)} mission items to {args.out}")
    emit("\n".join(lines))
    return 0
