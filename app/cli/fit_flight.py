"""``flightmargin fit-flight LOG [LOG...] --out FLIGHT.json``: how this vehicle flies its legs.

Fits :class:`app.core.mission.flight_model.FlightModel` (speed reached against commanded,
climb/descent/takeoff/land rates, effective accelerations, slowing at corners by turn
angle, waypoint overhead) from flight logs with mission progress (PX4 ``mission_result``,
ArduPilot ``MISE``/``CMD``), and writes it as JSON for ``make-vehicle --flight-model``.
``--mission`` gives the missions flown (one for all logs, or one per log in order): it
supplies the commanded speeds (without it the speed ratio is not fitted) and the holds.

Without ``--mission``, an ArduPilot DataFlash log's own mission (its CMD messages) is used.
A log without mission progress (the DJI Matrice 100's CSVs, a ULog without
``mission_result``) and without ``--mission`` is read as ``plan-from-log`` reads it: the route
from its own track, its items marked where the track passes their targets
(:mod:`app.core.mission.track_fit`), at the programmed speed (``--speed-mps``, else the
log's ``parameters.csv``, else the speeds measured on the track).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING, Any

from app.cli import UserError, add_json_flags, emit, emit_json

MAX_SPEED_MPS = 100.0

if TYPE_CHECKING:
    from app.core.mission.flight_model import FlightModel


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "fit-flight",
        help="fit how a vehicle flies its legs (speeds, accelerations, corners) from its logs",
        description=(
            "Fit a vehicle's flight-time model from logs with mission progress and write it "
            "as JSON (use it with make-vehicle --flight-model). Logs: PX4 .ulg, ArduPilot "
            ".bin/.log, FlightMargin CSV, DJI M100 CSV; LOG@START:END for a window. A log "
            "without mission progress is read along the route of its own track."
        ),
    )
    p.add_argument(
        "logs", nargs="+", metavar="LOG",
        help="flight logs (with mission progress, or a track along a route)",
    )  # fmt: skip
    p.add_argument("--out", metavar="FLIGHT.json", help="write the flight model here")
    p.add_argument(
        "--mission",
        action="append",
        default=[],
        metavar="FILE",
        help="mission flown: once for all logs, or once per log in order (repeatable)",
    )
    p.add_argument(
        "--speed-mps",
        type=float,
        default=None,
        metavar="V",
        help="programmed horizontal speed of the logs read along their track (m/s; default: "
        "the log's parameters.csv, else the speeds measured on the track)",
    )
    p.add_argument(
        "--vehicle",
        default="paper-hexarotor",
        help="profile whose navigation limits plan the missions (default paper-hexarotor)",
    )
    add_json_flags(p, "print the model as JSON")
    p.set_defaults(func=run)


def _missions(args: argparse.Namespace, nav: Any) -> list[Any]:
    from app.cli._common import load_mission_arg
    from app.core.mission.legs import plan_legs

    if not args.mission:
        return [None] * len(args.logs)
    if len(args.mission) not in (1, len(args.logs)):
        raise UserError(
            f"--mission given {len(args.mission)} times for {len(args.logs)} logs: give one "
            "mission for all logs or one per log"
        )
    legs = [plan_legs(load_mission_arg(path), nav) for path in args.mission]
    return legs * len(args.logs) if len(legs) == 1 else legs


def run(args: argparse.Namespace) -> int:
    from app.cli._common import load_vehicle_arg
    from app.core.mission.flight_model import FlightLog, fit_flight_model
    from app.core.mission.legs import plan_legs
    from app.core.mission.parse import MissionError, mission_from_dataflash_cmd
    from app.core.mission.track_fit import flight_log_from_track, has_mission_progress
    from app.core.replay import mission_seq_offset
    from app.logs import LogError
    from app.logs.selection import load_log_argument
    from app.services.files import resolve_output, write_atomic

    if args.out:
        resolve_output(args.out, label=f"--out {args.out}")  # before any work
    if args.speed_mps is not None and not (
        math.isfinite(args.speed_mps) and 0 < args.speed_mps <= MAX_SPEED_MPS
    ):
        raise UserError(f"--speed-mps must be in (0, {MAX_SPEED_MPS:g}] m/s, got {args.speed_mps}")
    nav = load_vehicle_arg(args.vehicle).navigation
    legs = _missions(args, nav)
    flights: list[FlightLog] = []
    notes: list[str] = []
    for path, lg in zip(args.logs, legs, strict=True):
        try:
            record = load_log_argument(path, require_current=False)  # time needs no battery
        except LogError as exc:
            raise UserError(str(exc)) from None
        if lg is None and record.metadata.get("mission_cmd"):
            try:
                mission = mission_from_dataflash_cmd(record.metadata["mission_cmd"], path)
            except MissionError as exc:
                raise UserError(f"{path}: the mission in its CMD messages: {exc}") from None
            lg = plan_legs(mission, nav)
            notes.append(f"{path}: mission read from its CMD messages ({len(mission.items)} items)")
        if lg is not None and not has_mission_progress(record):
            try:  # the mission known, its progress read where the track passes its targets
                flights.append(flight_log_from_track(record, nav, legs=lg))
            except ValueError as exc:
                raise UserError(f"{path}: no mission progress, and {exc}") from None
            notes.append(f"{path}: no mission progress; read where the track passes the items")
            continue
        if lg is None and not has_mission_progress(record):
            try:
                track = flight_log_from_track(record, nav, speed_mps=args.speed_mps)
            except ValueError as exc:
                raise UserError(f"{path}: no mission progress, and {exc}") from None
            speed = (
                args.speed_mps
                if args.speed_mps is not None
                else record.metadata.get("programmed_speed_mps")
            )
            n_items = len({leg.item_index for leg in track.legs or ()})
            notes.append(
                f"{path}: no mission progress; {n_items} items read along the route of its "
                "track, legs at "
                + (f"{float(speed):g} m/s (programmed)" if speed else "the measured speeds")
            )
            flights.append(track)
            continue
        offset, note = mission_seq_offset(record)
        if note:
            notes.append(f"{path}: {note}")
        flights.append(FlightLog(record=record, legs=lg, seq_offset=offset))
    try:
        model = fit_flight_model(flights, nav)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.out:
        write_atomic(
            args.out, json.dumps(model.to_dict(), indent=1) + "\n", label=f"--out {args.out}"
        )
    if args.json:
        emit_json(model.to_dict(), indent=args.indent)
        return 0
    emit("\n".join([format_model(model, args.out), *(f"note: {n}" for n in notes)]))
    return 0


def format_model(m: FlightModel, out: str | None) -> str:
    def rate(v: float | None, unit: str) -> str:
        return "not seen (profile's)" if v is None else f"{v:.2f} {unit}"

    src, res = m.source, m.residuals
    lines = [
        f"flight model from {src.get('n_flights')} flight(s)"
        + (f" ({src.get('with_mission')} with their mission" if src.get("with_mission") else "")
        + (
            f", {src['from_track']} of them read along the route of their own track"
            if src.get("from_track")
            else ""
        )
        + (")" if src.get("with_mission") else "")
        + (
            f"; skipped (no mission progress): {', '.join(src['skipped'])}"
            if src.get("skipped")
            else ""
        ),
        f"  speed reached / commanded  {m.speed_ratio:.3f}"
        + ("" if src.get("n_level_legs_for_speed") else "  (no commanded speeds: not fitted)"),
        f"  takeoff climb              {rate(m.takeoff_speed_mps, 'm/s')}",
        f"  climb                      {rate(m.climb_speed_mps, 'm/s')}",
        f"  descent                    {rate(m.descent_speed_mps, 'm/s')}",
        f"  landing (below 4.5 m)      {rate(m.land_speed_mps, 'm/s')}",
        f"  horizontal acceleration    {rate(m.horizontal_accel_mps2, 'm/s^2')} (effective)",
        f"  vertical acceleration      {rate(m.vertical_accel_mps2, 'm/s^2')} (effective)",
        f"  waypoint overhead          {m.waypoint_overhead_s:.2f} s per stop",
        "  jerk limit                 "
        + ("none (constant accelerations)" if m.jerk_mps3 is None else f"{m.jerk_mps3:.2f} m/s^3"),
        "  vertical speed commands    "
        + ("followed" if m.vertical_speed_commands else "ignored (climbs at its own rates)")
        + ("" if src.get("vertical_speed_commands_seen") else " (not seen: assumed followed)"),
    ]
    ref = src.get("refined") or {}
    if ref.get("refined"):
        lines.append(
            f"  tuned on {ref.get('items')} items' times (best start: {ref.get('start')}): "
            f"RMS item-time error {ref.get('rms_s_before', 0):.2f} s -> "
            f"{ref.get('rms_s_after', 0):.2f} s"
        )
    if m.corner_speed_ratio is None:
        lines.append(f"  corners                    not fitted ({src.get('n_corners', 0)} seen)")
    else:
        cap = m.corner_speed_cap_mps or tuple(100.0 for _ in m.corner_angle_deg)
        lines.append(f"  corners ({src.get('n_corners')} seen): turn angle -> speed")
        for a, r, c in zip(m.corner_angle_deg, m.corner_speed_ratio, cap, strict=True):
            lines.append(
                f"    {a:5.0f} deg  {r:.2f} x leg speed"
                + (f", at most {c:.2f} m/s" if c < 100 else "")
            )
    errs = res.get("flight_time_rel_errors") or []
    lines += [
        f"  residuals: {res.get('n_legs')} legs, leg time error mean "
        f"{100 * (res.get('leg_time_rel_mean') or 0):+.1f} %, std "
        f"{100 * (res.get('leg_time_rel_std') or 0):.1f} %",
        "  flight time errors (flown - predicted) / flown: "
        + (", ".join(f"{100 * e:+.1f} %" for e in errs) or "none"),
        f"  time error claimed for evaluate: {100 * m.time_error_rel:.1f} % RMS",
    ]
    if out:
        lines.append(f"wrote {out}")
    return "\n".join(lines)
