"""``flightmargin monitor``: the margin live, from a vehicle on a MAVLink link (MAVSDK).

A :class:`app.vehicles.session.VehicleSession` listens on the URL (loopback only),
downloads the mission (again when it changes) and prints one line per estimate (2 per
second by default): time, current item, EKF SoC, e~_p, E^_R, t_m and the verdict, with
the link state. On a dead link the line says ``STALE`` within 3 s and the verdict turns
``UNKNOWN``; when the vehicle comes back the estimate resumes. ``--json-lines`` prints
the estimate objects of :mod:`app.vehicles.estimate`. Ctrl-C stops cleanly (exit 0).

``--replay LOG [--mission FILE] [--speed X]`` feeds a recorded flight through the same
session instead, at X times real time (demos, and checking a log against the live path).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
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
        default="udpin://127.0.0.1:14540",
        help="MAVSDK connection URL, udpin:// on a loopback address "
        "(default udpin://127.0.0.1:14540)",
    )
    p.add_argument(
        "--allow-all-interfaces",
        action="store_true",
        help="accept udpin://0.0.0.0:PORT, which listens on every network interface",
    )
    p.add_argument(
        "--vehicle",
        default="paper-hexarotor",
        help="vehicle profile JSON or built-in name (default paper-hexarotor)",
    )
    p.add_argument("--rate-hz", type=float, default=10.0, help="telemetry rate asked (10)")
    p.add_argument("--estimate-rate-hz", type=float, default=2.0, help="estimates per second (2)")
    p.add_argument("--duration-s", type=float, default=None, help="stop after S wall seconds")
    p.add_argument(
        "--connect-timeout-s",
        type=float,
        default=10.0,
        help="give up when no vehicle telemetry arrives within this (10 s)",
    )
    p.add_argument("--json-lines", action="store_true", help="one JSON object per estimate")
    p.add_argument(
        "--replay",
        metavar="LOG",
        help="instead of a link, replay a recorded flight log (LOG@START:END for a window)",
    )
    p.add_argument("--mission", help="with --replay: the mission file that was flown")
    p.add_argument(
        "--speed", type=float, default=1.0, help="with --replay: times real time (default 1)"
    )
    p.set_defaults(func=run)


def _fmt(x: float | None, spec: str, scale: float = 1.0) -> str:
    if x is None or not math.isfinite(x):
        return "n/a".rjust(len(format(0.0, spec)))
    return format(x * scale, spec)


def format_estimate(m: dict[str, Any]) -> str:
    """One readable line with units."""
    link = "live " if m["link"] == "live" else "STALE"
    e_r = m.get("energy_required_j")
    deg = f"  [{m['degraded']}]" if m.get("degraded") else ""
    return (
        f"t {_fmt(m.get('time_s'), '7.1f')} s  item {m['mission_seq']:3d}  "
        f"SoC {_fmt(m.get('soc_ekf'), '5.1f', 100)} %  "
        f"e~_p {_fmt(m.get('e_p_smoothed_w'), '6.1f')} W  "
        f"E_R {_fmt(e_r, '6.1f', 1e-3)} kJ  t_m {_fmt(m.get('flight_time_margin_s'), '6.0f')} s  "
        f"{link}  {m['verdict']}{deg}"
    )


async def _monitor(args: argparse.Namespace, vehicle: Any, settings: Any) -> int:
    from app.core.serial import json_safe
    from app.vehicles.session import VehicleSession

    queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue(maxsize=100)

    def on_estimate(msg: dict[str, Any]) -> None:
        if queue.full():
            queue.get_nowait()
        queue.put_nowait(msg)

    if args.replay is not None:
        session = VehicleSession(
            "replay", vehicle, record=args.record, mission=args.mission_obj,
            replay_speed=args.speed, settings=settings, on_estimate=on_estimate,
        )  # fmt: skip
    else:
        session = VehicleSession(
            "cli", vehicle, url=args.url, settings=settings, on_estimate=on_estimate
        )
    loop = asyncio.get_running_loop()
    end = None if args.duration_s is None else loop.time() + args.duration_s
    await session.start()
    announced = args.replay is not None
    try:
        while end is None or loop.time() < end:
            if session.replay_finished and queue.empty():
                break
            timeout = 0.5 if end is None else max(0.0, min(0.5, end - loop.time()))
            try:
                msg = await asyncio.wait_for(queue.get(), timeout)
            except TimeoutError:
                msg = None
            if session.estimator.n_samples == 0:
                if time.monotonic() - session.started_at > args.connect_timeout_s:
                    raise UserError(
                        f"no vehicle telemetry on {args.url} within {args.connect_timeout_s:g} s"
                    )
                continue
            if msg is None:
                continue
            if not announced and not args.json_lines and session.estimator.mission_items:
                print(
                    f"connected on {args.url}: mission of {session.estimator.mission_items} "
                    f"items, vehicle {vehicle.name!r}",
                    flush=True,
                )
                announced = True
            line = (
                json.dumps(json_safe(msg), allow_nan=False)
                if args.json_lines
                else format_estimate(msg)
            )
            print(line, flush=True)
    finally:
        await session.stop()
    return 0


def run(args: argparse.Namespace) -> int:
    from app.profiles import ProfileError, load_vehicle
    from app.vehicles.session import SessionSettings, check_vehicle_url

    args.record = args.mission_obj = None
    if args.replay is not None:
        from app.core.mission.parse import MissionError, read_mission_file
        from app.logs import LogError
        from app.logs.selection import load_log_argument

        try:
            args.record = load_log_argument(args.replay)
            if args.mission:
                args.mission_obj = read_mission_file(args.mission)
        except (LogError, MissionError) as exc:
            raise UserError(str(exc)) from None
        if args.mission_obj is None:
            # an exported flight (export-flight, GET /api/flights/{id}/record.csv) carries
            # the mission the vehicle flew
            from app.services.errors import ServiceError
            from app.services.replay import recorded_mission

            try:
                args.mission_obj, _ = recorded_mission(args.record)
            except ServiceError as exc:
                raise UserError(str(exc)) from None
        if not (math.isfinite(args.speed) and args.speed > 0):
            raise UserError(f"--speed must be positive, got {args.speed:g}")
    else:
        try:
            check_vehicle_url(args.url, allow_all_interfaces=args.allow_all_interfaces)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    for name in ("rate_hz", "estimate_rate_hz", "connect_timeout_s"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"--{name.replace('_', '-')} must be positive, got {value:g}")
    if args.duration_s is not None and not args.duration_s > 0:
        raise UserError(f"--duration-s must be positive, got {args.duration_s:g}")
    try:
        vehicle = load_vehicle(args.vehicle)
    except ProfileError as exc:
        raise UserError(str(exc)) from None
    settings = SessionSettings(
        telemetry_rate_hz=args.rate_hz,
        estimate_rate_hz=args.estimate_rate_hz,
        allow_all_interfaces=args.allow_all_interfaces,
    )
    try:
        return asyncio.run(_monitor(args, vehicle, settings))
    except KeyboardInterrupt:
        print("monitor: stopped", file=sys.stderr)
        return 0
