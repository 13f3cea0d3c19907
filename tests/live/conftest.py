"""A real server process on SQLite for the live tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.live.procs import ServerProcess


@pytest.fixture
def server(tmp_path: Path):
    srv = ServerProcess(
        {"DATABASE_URL": f"sqlite:///{tmp_path / 'live.db'}", "REDIS_URL": "",
         "FLIGHTMARGIN_API_TOKEN": ""},
        tmp_path / "server.log",
    ).wait_ready()  # fmt: skip
    try:
        yield srv
    finally:
        srv.stop()
