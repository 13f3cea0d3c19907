"""The API suite runs on SQLite and on a real PostgreSQL server, one rolled-back
transaction per test (polar style).

Per engine, one database is migrated and seeded once for the session, and one app is
started (its lifespan runs: settings, migrations, seeding, job runner). Each test then
gets a connection with an outer transaction and a session bound to it with
``join_transaction_mode="create_savepoint"``, swapped in for the app's session with
``dependency_overrides``: the routes' commits only release savepoints, and the test's
rollback leaves the database as it was.

Jobs need committed rows (workers run in other processes): the job tests use
:func:`committed_app` instead, on a database of their own.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import Connection, Engine
from sqlalchemy.orm import Session, sessionmaker

from app.api.app import create_app
from app.api.deps import get_session, get_write_session
from app.api.settings import Settings
from app.db import migrate
from app.db import repositories as repo
from app.db.engine import make_engine, make_session_factory, session_scope
from tests.servers import PostgresServer

_names = itertools.count()


def new_database(kind: str, request: pytest.FixtureRequest, tmp: Path) -> str:
    """An empty database on ``kind`` ("sqlite" or "postgresql"); its URL."""
    if kind == "sqlite":
        return f"sqlite:///{tmp / f'api-{next(_names)}.db'}"
    server: PostgresServer = request.getfixturevalue("postgres_server")
    return server.create_database(f"api_{next(_names)}")


@pytest.fixture(scope="session", params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> str:
    url = new_database(request.param, request, tmp_path_factory.mktemp("db"))
    migrate.upgrade(url)
    engine = make_engine(url, pool=False)
    with session_scope(make_session_factory(engine)) as session:
        repo.seed_builtin(session)
    engine.dispose()
    return url


@pytest.fixture(scope="session")
def engine(database_url: str) -> Iterator[Engine]:
    engine = make_engine(database_url)
    yield engine
    engine.dispose()


@pytest.fixture(scope="session")
def settings(database_url: str, tmp_path_factory: pytest.TempPathFactory) -> Settings:
    return Settings(
        database_url=database_url,
        data_dir=tmp_path_factory.mktemp("data"),
        api_token=None,
        upload_limit_bytes=4_000_000,
        redis_url=None,
        job_workers=1,
        compute_workers=1,  # uploads and evaluations go through a worker process, as served
    )


@pytest.fixture(scope="session")
def app(settings: Settings) -> Iterator[FastAPI]:
    app = create_app(settings)
    with TestClient(app):  # runs the lifespan once for the session
        yield app


@pytest.fixture
def db_connection(engine: Engine) -> Iterator[Connection]:
    connection = engine.connect()
    outer = connection.begin()
    try:
        yield connection
    finally:
        outer.rollback()
        connection.close()


@pytest.fixture
def db_sessions(db_connection: Connection) -> sessionmaker[Session]:
    """Sessions inside the test's transaction: their commits release savepoints only."""
    return sessionmaker(
        bind=db_connection, join_transaction_mode="create_savepoint", expire_on_commit=False
    )


@pytest.fixture
def db_session(db_sessions: sessionmaker[Session]) -> Iterator[Session]:
    session = db_sessions()
    try:
        yield session
    finally:
        session.close()


@pytest.fixture
def client(
    app: FastAPI, db_session: Session, db_sessions: sessionmaker[Session], settings: Settings
) -> Iterator[TestClient]:
    # the route dependency, and app.state.sessions for code that opens its own sessions
    app.dependency_overrides[get_session] = lambda: db_session
    app.dependency_overrides[get_write_session] = lambda: db_session
    real_sessions, real_read_sessions = app.state.sessions, app.state.read_sessions
    app.state.sessions = app.state.read_sessions = db_sessions
    app.state.settings = settings
    try:
        yield TestClient(app, raise_server_exceptions=False)
    finally:
        app.dependency_overrides.clear()
        app.state.sessions, app.state.read_sessions = real_sessions, real_read_sessions
        app.state.settings = settings


@pytest.fixture
def builtin_vehicle_id(db_session: Session) -> int:
    row = repo.builtin_vehicle(db_session)
    assert row is not None
    return row.id
