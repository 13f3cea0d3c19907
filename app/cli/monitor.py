"""``flightmargin monitor``: the margin live, from a vehicle on a MAVLink link (MAVSDK).

Connects (loopback only), downloads the mission, then prints one line per prediction:
time, current item, EKF SoC, e~_p, E^_R, t_m and GO / NO-GO, or JSON lines.
Ctrl-C stops cleanly (exit 0).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from app.cli import UserError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "monitor",
        help="live energy and flight-time margin from a vehicle over MAVLink (MAVSDK)",
        description=(
            "Connect to a vehicle with MAVSDK, download its mission and predict, while it "
            "flies, the energy still needed (E^_R) and the flight-time margin t_m. "
            "Only loopback links are accepted."
        ),
    )
    p.add_argument(
        "--url",
        default="udpin://0.0.0.0:14540",
        help="MAVSDK connection URL, udpin:// on 0.0.0.0 or a loopback address "
        "(default udpin://0.0.0.0:14540)",
    )
    p.add_argument(
        "--vehicle",
        default="paper-hexarotor",
        help="vehicle profile JSON or built-in name (default paper-hexarotor)",
    )
    p.add_argument("--rate-hz", type=float, default=10.0, help="telemetry polling rate (10)")
    p.add_argument("--duration-s", type=float, default=None, help="stop after S wall seconds")
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="vehicle seconds per wall second (a simulator's speedup; default 1)",
    )
    p.add_argument(
        "--connect-timeout-s", type=float, default=10.0, help="wait for a heartbeat (10 s)"
    )
    p.add_argument("--json-lines", action="store_true", help="one JSON object per update")
    p.set_defaults(func=run)


def format_update(u: Any) -> str:
    """One readable line with units."""
    tm = f"{u.flight_time_margin_s:7.0f}" if math.isfinite(u.flight_time_margin_s) else "    n/a"
    return (
        f"t {u.time_s:7.1f} s  item {u.mission_seq:3d}  SoC {100 * u.soc:5.1f} %  "
        f"e~_p {u.e_p_smoothed_w:6.1f} W  E_R {u.energy_required_j / 1000:6.1f} kJ  "
        f"t_m {tm} s  {'GO' if u.feasible else 'NO-GO'}"
    )


def run(args: argparse.Namespace) -> int:
    from app.core.mission.commands import POSITIONAL
    from app.core.serial import json_safe
    from app.profiles import ProfileError, load_vehicle
    from app.vehicles.mavsdk_monitor import MavsdkMonitor, VehicleLinkError, check_monitor_url

    try:
        check_monitor_url(args.url)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    for name in ("rate_hz", "time_scale", "connect_timeout_s"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"--{name.replace('_', '-')} must be positive, got {value:g}")
    if args.duration_s is not None and not args.duration_s > 0:
        raise UserError(f"--duration-s must be positive, got {args.duration_s:g}")
    try:
        vehicle = load_vehicle(args.vehicle)
    except ProfileError as exc:
        raise UserError(str(exc)) from None
    monitor = MavsdkMonitor(
        vehicle,
        url=args.url,
        rate_hz=args.rate_hz,
        time_scale=args.time_scale,
        connect_timeout_s=args.connect_timeout_s,
    )
    try:
        try:
            monitor.connect()
        except VehicleLinkError as exc:
            raise UserError(str(exc)) from None
        mission = monitor.mission
        assert mission is not None
        n_pos = sum(1 for it in mission.items if it.command in POSITIONAL)
        if not args.json_lines:
            print(
                f"connected on {args.url}: mission of {monitor.n_raw_items} items "
                f"({n_pos} positional), vehicle {vehicle.name!r}",
                flush=True,
            )
        try:
            for u in monitor.updates(duration_s=args.duration_s):
                line = (
                    json.dumps(json_safe(u.to_dict()), allow_nan=False)
                    if args.json_lines
                    else format_update(u)
                )
                print(line, flush=True)
        except VehicleLinkError as exc:
            raise UserError(str(exc)) from None
    except KeyboardInterrupt:
        print("monitor: stopped", file=sys.stderr)
    finally:
        monitor.close()
    return 0
