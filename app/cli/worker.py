"""``flightmargin worker``: run fitting and training jobs from Redis (RQ).

With ``REDIS_URL`` set, the server queues its jobs on Redis instead of running them in
its own process pool; start one or more workers, on any machine that reaches both the
Redis server and the database (``DATABASE_URL``), to run them. Each job runs in a forked
work horse, so a crash in one job never takes the worker down.
"""

from __future__ import annotations

import argparse
from typing import Any

from app.cli import UserError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "worker",
        help="run queued fitting/training jobs from Redis (needs REDIS_URL)",
        description="An RQ worker for the server's jobs; reads REDIS_URL and DATABASE_URL.",
    )
    p.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    p.add_argument("--name", help="worker name (default: RQ's, host and pid)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from redis import Redis
    from redis.exceptions import RedisError
    from rq import Queue, Worker

    from app.api.settings import Settings

    settings = Settings()
    if not settings.redis_url:
        raise UserError("REDIS_URL is not set: the server runs jobs in its own process pool")
    connection = Redis.from_url(settings.redis_url)
    try:
        connection.ping()
    except RedisError as exc:
        raise UserError(f"cannot reach Redis at REDIS_URL: {exc}") from None
    queue = Queue(settings.rq_queue, connection=connection)
    worker = Worker([queue], connection=connection, name=args.name)
    worker.work(burst=args.burst, with_scheduler=False)
    return 0
