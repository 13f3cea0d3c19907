"""The FastAPI application: :func:`create_app` builds it, the lifespan connects it.

Nothing happens at import. ``create_app(settings=None)`` assembles routes and
middleware; when the server starts, the lifespan builds the settings (from the
environment unless given), migrates the database, stores the built-in
``paper-hexarotor`` on first start, marks jobs the last run left unfinished as failed,
and starts the job runner. ``uvicorn --factory app.api.app:create_app`` and
``flightmargin serve`` both use it.
"""

from __future__ import annotations

import gc
import logging
from collections.abc import AsyncIterator
from contextlib import AsyncExitStack, asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import IntegrityError
from starlette.concurrency import run_in_threadpool

from app.api import errors
from app.api.auth import startup_warnings
from app.api.compute import ComputePool
from app.api.deps import require_credential
from app.api.middleware import BodyLimitMiddleware, SettingsCORSMiddleware
from app.api.routers import API_ROUTERS, LIFESPAN_HOOKS, PUBLIC_ROUTERS, WS_ROUTERS
from app.api.settings import Settings
from app.db import migrate
from app.db import repositories as repo
from app.db.engine import (
    make_engine,
    make_read_session_factory,
    make_session_factory,
    session_scope,
)
from app.jobs.runner import make_runner
from app.paths import bundled_dir
from app.services.errors import Conflict

log = logging.getLogger("app.api")

FRONTEND_DIR = bundled_dir("frontend")

DESCRIPTION = """
Is there enough battery for this multirotor mission, and how much is left over?

Upload a mission (`POST /api/missions`, multipart field `file`), then ask
`POST /api/missions/{id}/evaluations` with a vehicle. Batteries are fitted from a
pulse-discharge test and power models trained from flight logs as jobs
(`/api/jobs/{id}`). With `FLIGHTMARGIN_API_TOKEN` set, writes need
`Authorization: Bearer TOKEN`.
"""


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: Settings = app.state.configured_settings or Settings()
    url = settings.resolved_database_url()
    if settings.migrate_on_start:
        await run_in_threadpool(migrate.upgrade, url)
    engine = make_engine(url)
    sessions = make_session_factory(engine)
    if settings.seed_on_start:

        def seed() -> None:
            try:
                with session_scope(sessions) as session:
                    if repo.seed_builtin(session):
                        log.info("stored the built-in vehicle %s", repo.BUILTIN_VEHICLE)
            except (IntegrityError, Conflict):
                # Another server process on the same database stored it at the same moment.
                with session_scope(sessions) as session:
                    if repo.builtin_vehicle(session) is None:
                        raise

        await run_in_threadpool(seed)
    runner = make_runner(
        url,
        redis_url=settings.redis_url,
        workers=settings.job_workers,
        queue=settings.rq_queue,
    )
    failed = await run_in_threadpool(runner.recover, sessions)
    if failed:
        log.warning("marked %d unfinished job(s) of the previous run as failed", failed)
    app.state.settings = settings
    for warning in startup_warnings(settings):
        log.warning("%s", warning)
    app.state.engine = engine
    app.state.sessions = sessions
    app.state.read_sessions = make_read_session_factory(engine)
    app.state.runner = runner
    app.state.compute = compute = ComputePool(settings.compute_workers)
    try:
        async with AsyncExitStack() as stack:
            for hook in LIFESPAN_HOOKS:
                await stack.enter_async_context(hook(app))
            # What start-up made (modules, models, profiles) lives as long as the process:
            # out of the collector's way, a full collection no longer walks it, which
            # stalled the event loop for hundreds of ms under live load (bench_live p99).
            gc.freeze()
            yield
    finally:
        gc.unfreeze()  # collectable again (tests start many apps in one process)
        await run_in_threadpool(runner.shutdown)
        await run_in_threadpool(compute.shutdown)
        engine.dispose()
        app.state.settings = None


VENDOR_URL = "/vendor"


def _documentation_pages(app: FastAPI) -> None:
    """``/docs`` (Swagger UI) and ``/redoc`` from ``frontend/vendor/`` (FastAPI's defaults
    load them from a CDN: a blank page on a network without internet)."""

    @app.get("/docs", include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title="FlightMargin API",
            swagger_js_url=f"{VENDOR_URL}/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url=f"{VENDOR_URL}/swagger-ui/swagger-ui.css",
            swagger_favicon_url=f"{VENDOR_URL}/swagger-ui/favicon-32x32.png",
            swagger_ui_parameters={"validatorUrl": None},  # no badge from an outside server
        )

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url="/openapi.json",
            title="FlightMargin API",
            redoc_js_url=f"{VENDOR_URL}/redoc/redoc.standalone.js",
            redoc_favicon_url=f"{VENDOR_URL}/swagger-ui/favicon-32x32.png",
            with_google_fonts=False,
        )


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app; ``settings`` default to the environment's, read when the server starts."""
    app = FastAPI(
        title="FlightMargin",
        description=DESCRIPTION,
        version="1",
        lifespan=lifespan,
        docs_url=None,  # served below from the vendored assets: no CDN, works offline
        redoc_url=None,
        openapi_url="/openapi.json",
    )
    _documentation_pages(app)
    app.state.configured_settings = settings
    app.state.settings = None
    errors.install(app)
    for router in PUBLIC_ROUTERS:
        app.include_router(router, responses=errors.ERROR_RESPONSES)
    for router in API_ROUTERS:
        app.include_router(
            router,
            dependencies=[Depends(require_credential)],
            responses=errors.ERROR_RESPONSES,
        )
    for router in WS_ROUTERS:
        app.include_router(router)
    app.add_middleware(BodyLimitMiddleware)
    app.add_middleware(SettingsCORSMiddleware)
    if FRONTEND_DIR.is_dir():
        # last, so that every API route and /docs match first
        app.mount("/", StaticFiles(directory=FRONTEND_DIR, html=True), name="frontend")
    return app
