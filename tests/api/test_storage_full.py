"""A full disk is a clear 507 with nothing stored, not a 500 "internal error". The database
is really full: SQLite's ``max_page_count`` caps the file at its present size, so the next
write fails inside SQLite exactly as on a full disk (SQLITE_FULL)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import event, text

from app.api.app import create_app
from app.api.errors import is_storage_full
from app.api.settings import Settings

MISSIONS = Path(__file__).resolve().parents[1] / "data" / "missions"


def test_a_full_database_is_507_and_nothing_is_stored(tmp_path: Path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'full.db'}", data_dir=tmp_path,
                        api_token=None, redis_url=None, job_workers=1)  # fmt: skip
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        engine = client.app.state.engine  # type: ignore[attr-defined]
        with engine.connect() as conn:
            pages = int(conn.execute(text("PRAGMA page_count")).scalar())

        @event.listens_for(engine, "connect")
        def _cap(dbapi_connection: Any, _record: Any) -> None:
            dbapi_connection.execute(f"PRAGMA max_page_count={pages}")

        engine.dispose()  # new connections, capped
        before = client.get("/api/missions").json()
        big = (MISSIONS / "qgroundcontrol__100Waypoints.waypoints.txt").read_bytes()
        response = client.post("/api/missions", files={"file": ("big.waypoints", big)})
        assert response.status_code == 507, response.text
        body = response.json()
        assert body["error"] == "InsufficientStorage" and "nothing" in body["message"]
        assert "Traceback" not in response.text
        assert client.get("/api/missions").json() == before
        assert client.get("/api/health").status_code == 200  # reads still work


def test_storage_full_is_recognised_through_its_wrappers() -> None:
    import errno
    import sqlite3

    from sqlalchemy.exc import OperationalError

    assert is_storage_full(OSError(errno.ENOSPC, "No space left on device"))
    wrapped = OperationalError("INSERT", {}, sqlite3.OperationalError("database or disk is full"))
    assert is_storage_full(wrapped)
    assert not is_storage_full(OperationalError("INSERT", {}, sqlite3.OperationalError("locked")))
    assert not is_storage_full(ValueError("x"))
