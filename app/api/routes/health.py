"""``GET /api/health``: 200 once the app is ready (database migrated and reachable)."""

from __future__ import annotations

from functools import cache
from importlib.metadata import PackageNotFoundError, version

from fastapi import APIRouter
from sqlalchemy import text

from app.api.deps import RunnerDep, SessionDep
from app.api.schemas import Health

router = APIRouter(prefix="/api", tags=["health"])


@cache  # the installed version does not change while the process runs (1 ms a lookup)
def _version() -> str:
    try:
        return version("flightmargin")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


@router.get("/health", response_model=Health)
def health(session: SessionDep, runner: RunnerDep) -> Health:
    session.execute(text("SELECT 1"))
    return Health(
        status="ok",
        database=session.get_bind().dialect.name,
        jobs=runner.backend,
        version=_version(),
    )
