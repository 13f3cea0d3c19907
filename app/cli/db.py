"""``flightmargin db upgrade|downgrade|current``: the database migrations (Alembic).

The database is ``DATABASE_URL`` (default the SQLite file in ``FLIGHTMARGIN_DATA_DIR``).
"""

from __future__ import annotations

import argparse
from typing import Any

from app.cli import UserError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "db",
        help="apply or inspect the database migrations",
        description="Migrate the database at DATABASE_URL (the server also does it on start).",
    )
    sub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = sub.add_parser("upgrade", help="apply the migrations up to REVISION (default head)")
    up.add_argument("revision", nargs="?", default="head")
    down = sub.add_parser("downgrade", help="undo the migrations down to REVISION")
    down.add_argument("revision", help="a revision id, or 'base' for an empty database")
    sub.add_parser("current", help="print the database's revision and the newest one")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sqlalchemy.exc import SQLAlchemyError

    from app.api.settings import Settings
    from app.db import migrate

    try:
        url = Settings().resolved_database_url()
    except ValueError as exc:
        raise UserError(f"bad setting in the environment: {exc}") from None
    shown = url.split("@")[-1] if "@" in url else url  # never print a password
    try:
        if args.db_command == "upgrade":
            migrate.upgrade(url, args.revision)
            print(f"{shown}: at revision {migrate.current_revision(url)}")
        elif args.db_command == "downgrade":
            migrate.downgrade(url, args.revision)
            print(f"{shown}: at revision {migrate.current_revision(url) or 'base (empty)'}")
        else:
            print(f"{shown}: at revision {migrate.current_revision(url) or 'base (empty)'}, "
                  f"newest {migrate.head_revision()}")  # fmt: skip
    except SQLAlchemyError as exc:
        raise UserError(
            f"{shown}: {type(exc).__name__}: {exc.args[0] if exc.args else exc}"
        ) from None
    return 0
