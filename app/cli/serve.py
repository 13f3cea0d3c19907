"""``flightmargin serve [--host 127.0.0.1] [--port 8000]``: run the REST API with uvicorn.

Reads ``DATABASE_URL`` and ``FLIGHTMARGIN_API_TOKEN`` (and the other settings of
:mod:`app.api.settings`) from the environment; the database is migrated on start.
"""

from __future__ import annotations

import argparse
from typing import Any

from app.cli import UserError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve",
        help="run the web service (REST API, OpenAPI at /docs)",
        description=(
            "Run the FlightMargin web service with uvicorn. Settings come from the "
            "environment: DATABASE_URL (default a SQLite file in FLIGHTMARGIN_DATA_DIR, "
            "./data), FLIGHTMARGIN_API_TOKEN (writes need 'Authorization: Bearer TOKEN'), "
            "FLIGHTMARGIN_UPLOAD_LIMIT_BYTES, FLIGHTMARGIN_CORS_ORIGINS, REDIS_URL (jobs "
            "through RQ to 'flightmargin worker')."
        ),
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument(
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug"],
        help="uvicorn log level (default info)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    if not 0 <= args.port <= 65535:
        raise UserError(f"--port must be 0-65535, got {args.port}")
    from app.api.settings import Settings

    try:
        Settings()
    except ValueError as exc:
        raise UserError(f"bad setting in the environment: {exc}") from None
    uvicorn.run(
        "app.api.app:create_app",
        factory=True,
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        proxy_headers=False,
        # Live estimates are small JSON frames sent to every dashboard: deflating each one
        # for each client cost more CPU than the estimators (bench/bench_live.py).
        ws_per_message_deflate=False,
    )
    return 0
