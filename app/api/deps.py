"""Dependencies of the routes (``Annotated`` aliases, as in the FastAPI template).

Everything comes from ``app.state``, filled by the lifespan: the tests swap
:func:`get_session` with ``app.dependency_overrides`` to run each case inside a
transaction that is rolled back.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Annotated, TypeVar
from urllib.parse import urlencode

from fastapi import Depends, HTTPException, Path, Query, Request, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.api.auth import Role, may_read, role_of
from app.api.compute import ComputePool
from app.api.settings import Settings
from app.db.repositories import Listing
from app.jobs.runner import JobRunner

RowT = TypeVar("RowT")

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


def get_compute(request: Request) -> ComputePool:
    compute: ComputePool = request.app.state.compute
    return compute


SettingsDep = Annotated[Settings, Depends(get_settings)]
ComputeDep = Annotated[ComputePool, Depends(get_compute)]
SessionDep = Annotated[Session, Depends(get_session)]
WriteSessionDep = Annotated[Session, Depends(get_write_session)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]


def require_credential(
    request: Request,
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Every route: a read needs the viewer's or the operator's token (none with
    ``FLIGHTMARGIN_PUBLIC_READ=1``), a write the operator's (:mod:`app.api.auth`)."""
    if not settings.api_token:
        return
    bearer = credentials is not None and credentials.scheme.lower() == "bearer"
    given = credentials.credentials if bearer and credentials else None
    role = role_of(given, settings)
    reading = request.method in SAFE_METHODS
    if role is Role.OPERATOR or (reading and may_read(given, settings)):
        return
    if role is Role.VIEWER and not reading:
        raise HTTPException(403, "this token is read-only: writes need the operator's token")
    what = "reads" if reading else "writes"
    message = (
        "the bearer token is not this server's"
        if bearer
        else f"this server needs 'Authorization: Bearer TOKEN' for {what}"
    )
    raise HTTPException(401, message, headers={"WWW-Authenticate": "Bearer"})


def page(
    limit: Annotated[int, Query(ge=1, le=1000, description="at most this many")] = 100,
    offset: Annotated[int, Query(ge=0, le=10_000_000, description="skip this many")] = 0,
) -> tuple[int, int]:
    return limit, offset


PageDep = Annotated[tuple[int, int], Depends(page)]


MAX_ID = 2**31 - 1  # ids are 32-bit on every engine; a larger one cannot exist
PathId = Annotated[int, Path(ge=1, le=MAX_ID, description="the object's id")]


@dataclass(frozen=True)
class ListQuery:
    """A list request: a page of ``limit`` items, newest first, after ``offset`` of them
    or below the id ``before`` (the cursor: stable while items are added)."""

    limit: int
    offset: int
    before: int | None


def list_query(
    limit: Annotated[int, Query(ge=1, le=1000, description="at most this many")] = 100,
    offset: Annotated[int, Query(ge=0, le=10_000_000, description="skip this many")] = 0,
    before: Annotated[
        int | None,
        Query(ge=1, le=MAX_ID, description="only items with a lower id (the next page's cursor)"),
    ] = None,
) -> ListQuery:
    return ListQuery(limit=limit, offset=offset, before=before)


ListDep = Annotated[ListQuery, Depends(list_query)]


def paged(
    listing: Listing[RowT], query: ListQuery, request: Request, response: Response
) -> Sequence[RowT]:
    """The page's rows; ``X-Total-Count`` (items matching the filters) and, when a page may
    follow, ``Link: <...>; rel="next"`` (RFC 8288) on the response. Rows with an integer
    ``id`` get a ``before`` cursor, others (jobs) the next offset."""
    response.headers["X-Total-Count"] = str(listing.total)
    rows = listing.rows
    if rows and len(rows) == query.limit and query.offset + len(rows) < listing.total:
        params = dict(request.query_params)
        last_id = getattr(rows[-1], "id", None)
        if isinstance(last_id, int):
            params.pop("offset", None)
            params["before"] = str(last_id)
        else:
            params["offset"] = str(query.offset + len(rows))
        response.headers["Link"] = f'<{request.url.path}?{urlencode(params)}>; rel="next"'
    return rows
