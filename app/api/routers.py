"""The one list of routers and background services the app is assembled from.

To add a resource, add its router to :data:`API_ROUTERS` (every router there gets the
write-token check and the common error responses). To run something beside the app for
its whole life (vehicle sessions, a Redis subscriber), add a lifespan hook to
:data:`LIFESPAN_HOOKS`: an async context manager factory taking the app, entered after
the database and the job runner are ready (``app.state.settings``, ``.engine``,
``.sessions``, ``.runner``) and left before they are closed.

WebSocket routes go in :data:`WS_ROUTERS`: they get no write-token dependency (a
WebSocket has no method) and should check what they need themselves.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractAsyncContextManager

from fastapi import APIRouter, FastAPI

from app.api.routes import (
    batteries,
    evaluations,
    flights,
    health,
    jobs,
    missions,
    packs,
    power_models,
    vehicles,
)
from app.live import routes as live
from app.live.manager import live_lifespan

PUBLIC_ROUTERS: list[APIRouter] = [health.router]
"""Answered without a token: health checks (compose, load balancers) carry none."""

API_ROUTERS: list[APIRouter] = [
    batteries.router,
    packs.router,
    power_models.router,
    vehicles.router,
    missions.router,
    evaluations.router,
    jobs.router,
    live.router,
    flights.router,
]

WS_ROUTERS: list[APIRouter] = [live.ws_router]

LifespanHook = Callable[[FastAPI], AbstractAsyncContextManager[None]]
LIFESPAN_HOOKS: list[LifespanHook] = [live_lifespan]
