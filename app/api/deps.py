"""Dependencies of the routes (``Annotated`` aliases, as in the FastAPI template).

Everything comes from ``app.state``, filled by the lifespan: the tests swap
:func:`get_session` with ``app.dependency_overrides`` to run each case inside a
transaction that is rolled back.
"""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.api.settings import Settings
from app.jobs.runner import JobRunner

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

_bearer = HTTPBearer(auto_error=False, description="FLIGHTMARGIN_API_TOKEN, when one is set")


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_session(request: Request) -> Iterator[Session]:
    """A read session (no write lock) for GET and HEAD, a write session otherwise; a GET
    that writes (a job's reconciliation) asks for :func:`get_write_session`."""
    factory = (
        request.app.state.read_sessions
        if request.method in SAFE_METHODS
        else request.app.state.sessions
    )
    session: Session = factory()
    try:
        yield session
    finally:
        session.close()


def get_write_session(request: Request) -> Iterator[Session]:
    session: Session = request.app.state.sessions()
    try:
        yield session
    finally:
        session.close()


def get_runner(request: Request) -> JobRunner:
    runner: JobRunner = request.app.state.runner
    return runner


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
WriteSessionDep = Annotated[Session, Depends(get_write_session)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]


def require_write_token(
    request: Request,
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """With ``FLIGHTMARGIN_API_TOKEN`` set, every write needs ``Authorization: Bearer``."""
    token = settings.api_token
    if not token or request.method in SAFE_METHODS:
        return
    given = credentials.credentials if credentials is not None else ""
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise HTTPException(
            401,
            "this server needs 'Authorization: Bearer TOKEN' for writes",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not hmac.compare_digest(given.encode(), token.encode()):
        raise HTTPException(
            401, "the bearer token is not this server's", headers={"WWW-Authenticate": "Bearer"}
        )


def page(
    limit: Annotated[int, Query(ge=1, le=1000, description="at most this many")] = 100,
    offset: Annotated[int, Query(ge=0, le=10_000_000, description="skip this many")] = 0,
) -> tuple[int, int]:
    return limit, offset


PageDep = Annotated[tuple[int, int], Depends(page)]


MAX_ID = 2**31 - 1  # ids are 32-bit on every engine; a larger one cannot exist
PathId = Annotated[int, Path(ge=1, le=MAX_ID, description="the object's id")]
