"""Empty databases on both engines: a SQLite file and a fresh PostgreSQL database."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from tests.servers import PostgresServer

_counter = itertools.count()


@pytest.fixture(params=["sqlite", "postgresql"])
def empty_database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'empty.db'}"
    server: PostgresServer = request.getfixturevalue("postgres_server")
    return server.create_database(f"empty_{next(_counter)}")
