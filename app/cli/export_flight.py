"""``flightmargin export-flight ID --out f.csv``: a recorded flight as a record CSV.

Reads the flight from the database at ``DATABASE_URL`` (default the SQLite file in
``FLIGHTMARGIN_DATA_DIR``, as ``serve`` uses) and writes what
``GET /api/flights/{id}/record.csv`` returns (:mod:`app.services.flights`): a file that
``flightmargin replay`` and ``monitor --replay`` read, with the live SoC_0, PX4's mission
numbering and the mission flown in its metadata. ``--mission-out`` also writes that
mission (native JSON) for ``--mission``.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from app.cli import UserError, emit

MAX_ID = 2**31 - 1


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export-flight",
        help="write a recorded flight (from the server's database) as a record CSV",
        description=(
            "Write flight ID of the database at DATABASE_URL as a record CSV that `replay` "
            "and `monitor --replay` read and reproduce (the live SoC_0, PX4 mission numbering "
            "and the mission flown are in its metadata)."
        ),
    )
    p.add_argument("flight_id", type=int, help="the flight's id (GET /api/flights)")
    p.add_argument("--out", required=True, help="the record CSV to write")
    p.add_argument("--mission-out", help="also write the mission flown (native JSON) here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sqlalchemy.exc import SQLAlchemyError

    from app.api.settings import Settings
    from app.db import flights as flight_db
    from app.db.engine import make_engine, make_session_factory
    from app.logs.csv_record import write_record_csv
    from app.services.errors import ServiceError

    if not 1 <= args.flight_id <= MAX_ID:
        raise UserError(f"flight_id must be in [1, {MAX_ID}], got {args.flight_id}")
    try:
        url = Settings().resolved_database_url()
    except ValueError as exc:
        raise UserError(f"bad setting in the environment: {exc}") from None
    shown = url.split("@")[-1] if "@" in url else url  # never print a password
    engine = make_engine(url, pool=False)
    try:
        with make_session_factory(engine)() as session:
            export = flight_db.export_flight(session, flight_id=args.flight_id)
    except ServiceError as exc:
        raise UserError(f"{shown}: {exc}") from None
    except SQLAlchemyError as exc:
        raise UserError(
            f"{shown}: {type(exc).__name__}: {exc.args[0] if exc.args else exc}"
        ) from None
    finally:
        engine.dispose()
    try:
        write_record_csv(export.record, args.out, with_metadata=True, exact=True)
        mission = export.record.metadata.get("mission")
        if args.mission_out:
            if mission is None:
                raise UserError(f"flight {args.flight_id} has no mission downloaded: --mission-out")
            with open(args.mission_out, "w", encoding="utf-8") as fh:
                json.dump(mission, fh, indent=1)
    except OSError as exc:
        raise UserError(f"{exc.filename}: cannot write: {exc.strerror}") from None
    lines = [
        f"wrote {args.out}: flight {args.flight_id}, {len(export.record)} samples "
        f"({export.n_recorded} recorded, {export.n_repeated} repeating the previous time left out)"
    ]
    if args.mission_out:
        lines.append(f"wrote {args.mission_out}: the mission flown")
    emit("\n".join(lines))
    return 0
