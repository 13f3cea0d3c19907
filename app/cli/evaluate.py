"""``flightmargin evaluate MISSION_FILE``: is there enough battery for this mission?

Exit status 0 feasible, 1 infeasible, 2 bad input (error on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from app.cli import UserError
from app.core.mission.evaluate import MissionEvaluation, evaluate_mission
from app.core.mission.parse import MissionError, read_mission_file


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="go/no-go, energy and flight-time margin for a mission file",
        description=(
            "Read a QGroundControl .plan or a 'QGC WPL 110' waypoint file, predict the "
            "velocity profile, and answer whether the battery suffices (paper Eqs. 17, 34-39)."
        ),
    )
    p.add_argument("mission_file", metavar="MISSION_FILE", help=".plan or .waypoints file")
    p.add_argument(
        "--vehicle",
        default="paper-hexarotor",
        help="built-in profile name or profile JSON path (default: paper-hexarotor)",
    )
    p.add_argument("--soc0", type=float, default=1.0, help="state of charge at take-off, 0-1")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.profiles import ProfileError, load_vehicle

    if not (math.isfinite(args.soc0) and 0.0 < args.soc0 <= 1.0):
        raise UserError(f"--soc0 must be in (0, 1], got {args.soc0}")
    try:
        vehicle = load_vehicle(args.vehicle)
    except ProfileError as exc:
        raise UserError(str(exc)) from exc
    try:
        mission = read_mission_file(args.mission_file)
        result = evaluate_mission(mission, vehicle, args.soc0)
    except MissionError as exc:
        raise UserError(str(exc)) from exc
    if args.json:
        json.dump(_jsonable(result.to_dict()), sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_report(result, vehicle_name=vehicle.name))
    return 0 if result.feasible else 1


def _jsonable(obj: Any) -> Any:
    """NaN/inf are not JSON: write them as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj


def format_report(r: MissionEvaluation, *, vehicle_name: str = "", max_rows: int = 60) -> str:
    """Readable report: summary, per-waypoint table; every number carries its unit."""
    lo, hi = r.energy_required_band_j
    tlo, thi = r.flight_time_margin_band_s
    pnr = (
        "none (no waypoint allows a return)"
        if r.point_of_no_return_index is None
        else (f"item {r.point_of_no_return_index} (leg {r.point_of_no_return_leg})")
    )
    # A negative SoC is a way of saying "the battery runs out"; print it as such.
    soc_end = f"{r.soc_final * 100:.1f} %" if r.soc_final >= 0 else "empty before the end (< 0 %)"
    extra_hover = (
        f"{r.extra_hover_time_s:10.1f} s  (on the battery circuit: "
        f"{r.extra_hover_time_direct_s:.1f} s)"
        if r.feasible
        else "      none (the mission does not fit)"
    )
    lines = [
        f"Mission   {r.mission.source}  ({len(r.mission.items)} items, {len(r.legs)} legs, "
        f"{r.profile.duration_s.size} segments)",
        f"Vehicle   {vehicle_name}",
        f"Verdict   {'GO' if r.feasible else 'NO-GO'}: {r.reason}",
        "",
        f"  Mission time             {r.mission_time_s:10.1f} s  ({r.mission_time_s / 60:.1f} min)",
        f"  Path length              {r.distance_m / 1000:10.3f} km (horizontal "
        f"{r.horizontal_distance_m / 1000:.3f} km)",
        f"  Energy required E_R      {r.energy_required_j / 1000:10.2f} kJ  "
        f"[{lo / 1000:.2f} kJ, {hi / 1000:.2f} kJ]",
        f"  Battery energy E_T       {r.energy_total_j / 1000:10.2f} kJ",
        f"  Mean power P_m           {r.mean_power_w:10.1f} W  (hover {r.hover_power_w:.1f} W)",
        f"  SoC start / end / min    {r.soc0 * 100:6.1f} % / {soc_end} / {r.soc_min * 100:.1f} %",
        f"  Flight-time margin t_m   {r.flight_time_margin_s:10.1f} s  [{tlo:.1f} s, {thi:.1f} s]"
        + ("" if r.feasible else "  (negative: flight time missing)"),
        f"  Extra hover time         {extra_hover}",
        f"  Point of no return       {pnr}",
        f"  Band                     {r.band_method}",
        "",
    ]
    wp = r.waypoints
    header = (
        f"{'leg':>5} {'item':>5} {'kind':<10} {'time':>11} {'distance':>11} {'energy':>11} "
        f"{'SoC':>8} {'return':>11} {'home?':>5}"
    )
    lines.append(header)
    n = wp.leg_index.size
    rows = (
        list(range(n))
        if n <= max_rows
        else [*range(max_rows // 2), -1, *range(n - max_rows // 2, n)]
    )
    for k in rows:
        if k < 0:
            lines.append(f"{'...':>5} ({n - max_rows} legs not shown; --json has them all)")
            continue
        lines.append(
            f"{k:5d} {wp.item_index[k]:5d} {wp.kind[k]:<10} {wp.arrival_time_s[k]:9.1f} s "
            f"{wp.distance_m[k]:9.1f} m {wp.energy_j[k] / 1000:8.2f} kJ {wp.soc[k] * 100:6.1f} % "
            f"{wp.return_energy_j[k] / 1000:8.2f} kJ {'yes' if wp.can_return[k] else 'NO':>5}"
        )
    if r.warnings:
        lines.append("")
        lines.extend(f"warning: {w}" for w in r.warnings)
    return "\n".join(lines) + "\n"
