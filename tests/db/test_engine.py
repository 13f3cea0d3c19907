"""Read sessions take no write lock: a long read never holds up a writer (issue 19: while
``GET /api/evaluations?limit=1000`` ran, a writer waited 5.9-8.3 s)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from sqlalchemy import text

from app.db.engine import make_engine, make_read_session_factory, make_session_factory


def _engine(tmp_path: Path):  # type: ignore[no-untyped-def]
    engine = make_engine(f"sqlite:///{tmp_path / 'locks.db'}")
    with engine.begin() as conn:
        conn.execute(text("CREATE TABLE t (x INTEGER)"))
        conn.execute(text("INSERT INTO t VALUES (1)"))
    return engine


def _impatient_write(tmp_path: Path) -> None:
    """Another writer (a job worker's connection) that fails at once instead of waiting
    for the lock: sqlite3 with timeout 0, BEGIN IMMEDIATE as the project's writers do."""
    conn = sqlite3.connect(tmp_path / "locks.db", timeout=0, isolation_level=None)
    try:
        conn.execute("BEGIN IMMEDIATE")
        conn.execute("INSERT INTO t VALUES (2)")
        conn.execute("COMMIT")
    finally:
        conn.close()


def test_an_open_read_transaction_blocks_no_writer(tmp_path: Path) -> None:
    engine = _engine(tmp_path)
    with make_read_session_factory(engine)() as reader:
        assert reader.execute(text("SELECT count(*) FROM t")).scalar() == 1  # snapshot open
        _impatient_write(tmp_path)  # raises "database is locked" if the reader held the lock
        # the reader still sees its snapshot, as a read transaction should
        assert reader.execute(text("SELECT count(*) FROM t")).scalar() == 1
    with make_read_session_factory(engine)() as later:
        assert later.execute(text("SELECT count(*) FROM t")).scalar() == 2


def test_a_write_transaction_still_takes_the_lock_at_begin(tmp_path: Path) -> None:
    """The check above can fail: a write session's BEGIN IMMEDIATE does hold the lock."""
    engine = _engine(tmp_path)
    with make_session_factory(engine)() as holder:
        holder.execute(text("SELECT count(*) FROM t"))
        with pytest.raises(sqlite3.OperationalError, match="database is locked"):
            _impatient_write(tmp_path)
