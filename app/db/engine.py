"""Engines and sessions.

SQLite gets WAL, foreign keys, a busy timeout, transactions that take the write lock
up front (``BEGIN IMMEDIATE``: several processes write, the server and its job workers)
except in read sessions (:func:`make_read_session_factory`: a deferred ``BEGIN`` reads a
WAL snapshot and blocks no writer, however long it runs),
and SQLAlchemy's recipe that lets pysqlite run real SAVEPOINTs (the tests wrap every case
in a transaction with savepoints; pysqlite's own transaction handling would commit them).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pydantic_core
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool


def normalise_database_url(url: str) -> str:
    """``postgresql://`` and ``postgres://`` mean psycopg 3 (the driver we install)."""
    for prefix in ("postgres://", "postgresql://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix) :]
    return url


def is_sqlite(url: str) -> bool:
    return make_url(url).get_backend_name() == "sqlite"


def json_serializer(obj: Any) -> str:
    """JSON columns: pydantic-core's encoder (reports are ~150 kB; several times faster
    than ``json.dumps``); NaN and infinity become null, the one rule everywhere."""
    return pydantic_core.to_json(obj, inf_nan_mode="null").decode()


def make_engine(url: str, *, pool: bool = True) -> Engine:
    """An engine for ``url``; ``pool=False`` for short-lived worker processes."""
    url = normalise_database_url(url)
    kwargs: dict[str, Any] = {"json_serializer": json_serializer}
    if not pool:
        kwargs["poolclass"] = NullPool
    if is_sqlite(url):
        database = make_url(url).database
        if database and database != ":memory:":
            Path(database).expanduser().parent.mkdir(parents=True, exist_ok=True)
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": 30}
        engine = create_engine(url, **kwargs)
        _sqlite_pragmas(engine)
        return engine
    return create_engine(url, pool_pre_ping=True, **kwargs)


def _sqlite_pragmas(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        # let SQLAlchemy emit BEGIN itself, so that SAVEPOINT works (SQLAlchemy docs,
        # "Serializable isolation / Savepoints / Transactional DDL")
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        # WAL with NORMAL: no fsync per commit, never corrupt; a power cut may lose the
        # last transactions (SQLite's documented trade-off, the usual choice for WAL)
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=30000")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Any) -> None:
        if conn.get_execution_options().get(READ_ONLY_OPTION):
            # A reader takes no lock at BEGIN: under WAL it reads its snapshot while
            # writers commit (a 1000-row list held the write lock for seconds).
            conn.exec_driver_sql("BEGIN")
            return
        # IMMEDIATE: take the write lock at BEGIN, waiting up to busy_timeout. A deferred
        # transaction that reads and then writes fails at once with "database is locked"
        # when a job worker has written in between (WAL's busy snapshot), so every
        # read-then-write (an API write, a worker's progress) would be a race.
        conn.exec_driver_sql("BEGIN IMMEDIATE")


READ_ONLY_OPTION = "flightmargin_read_only"


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False)


def make_read_session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions for requests that only read: on SQLite a deferred transaction that takes no
    write lock (a read-then-write in one would fail at once when a job worker wrote in
    between, so writes never use these); elsewhere the same as :func:`make_session_factory`."""
    return sessionmaker(
        bind=engine.execution_options(**{READ_ONLY_OPTION: True}), expire_on_commit=False
    )


@contextmanager
def session_scope(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A session that commits on success and rolls back on any error."""
    session = factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
