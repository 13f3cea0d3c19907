"""``flightmargin import-log LOG --out record.csv``: a flight log into the normalised record."""

from __future__ import annotations

import argparse
from typing import Any

from app.cli import UserError, emit


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "import-log",
        help="import a PX4 ULog / ArduPilot DataFlash log into a flight record CSV",
        description=(
            "Read a PX4 .ulg, an ArduPilot .bin/.log or a record CSV, resample it onto one "
            "10 Hz clock with masks of measured samples, write the record CSV and print a "
            "summary (duration, airborne time, ranges, raw sample rates, warnings)."
        ),
    )
    p.add_argument("log", help="flight log file")
    p.add_argument("--out", help="record CSV to write (omit to only print the summary)")
    p.add_argument(
        "--allow-no-current",
        action="store_true",
        help="import a log without battery current (with a warning) instead of refusing it",
    )
    p.add_argument(
        "--payload-kg",
        type=float,
        default=None,
        help="payload carried in this flight, kg (default: what the log or, for a DJI M100 "
        "CSV, the parameters.csv beside it says)",
    )
    p.add_argument(
        "--with-metadata",
        action="store_true",
        help="write source, warnings and metadata as '#' comment lines before the header",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.logs import LogError, load_flight_log, write_record_csv
    from app.logs.summary import format_summary, summarize
    from app.services.files import atomic_output, resolve_output

    label = f"--out {args.out}"
    if args.out:
        resolve_output(args.out, label=label)
    try:
        record = load_flight_log(
            args.log, require_current=not args.allow_no_current, payload_kg=args.payload_kg
        )
    except LogError as exc:
        raise UserError(str(exc)) from None
    if args.out:
        # Atomic: a failed write (disk full) leaves no partial record and keeps an old one.
        with atomic_output(args.out, label=label) as tmp:
            write_record_csv(record, tmp, with_metadata=args.with_metadata)
    text = format_summary(summarize(record))
    flight = _flight_lines(record.metadata)
    if flight:
        text += "\n" + flight
    if args.out:
        text += f"\nwrote {len(record)} samples to {args.out}"
    emit(text)
    return 0


def _flight_lines(meta: dict[str, Any]) -> str:
    """The flight's payload and programmed speed/altitude, when the log or the user says."""
    parts = []
    if meta.get("payload_kg") is not None:
        parts.append(f"payload:       {float(meta['payload_kg']):.3f} kg")
    if meta.get("programmed_speed_mps") is not None:
        parts.append(f"programmed:    {float(meta['programmed_speed_mps']):.1f} m/s cruise")
    if meta.get("programmed_altitude_m") is not None:
        parts.append(f"               {float(meta['programmed_altitude_m']):.0f} m altitude")
    return "\n".join(parts)
