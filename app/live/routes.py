"""REST and WebSocket routes of live monitoring (message format: :mod:`app.vehicles.estimate`).

* ``POST /api/vehicles/{id}/connect`` with an optional JSON ``{"url": "udpin://127.0.0.1:14550"}``
  (default: the vehicle's stored ``mavlink_url``) starts a session in this process and a
  recorded flight; ``POST /api/vehicles/{id}/disconnect`` ends both.
* ``GET /api/vehicles/{id}/live``: the last estimate (from any server process when
  ``REDIS_URL`` is set); ``GET /api/live``: every vehicle's.
* ``GET /api/vehicles/{id}/mission``: the mission downloaded from the vehicle as a
  pre-flight report (legs, point of no return) for the map.
* ``GET /api/flights[?vehicle_id=]`` and ``GET /api/flights/{id}?offset=&limit=&max_points=``:
  recorded flights, with a page of samples and estimates (``max_points`` downsamples).
* ``/ws/vehicles/{id}`` and ``/ws/fleet``: the last estimate on connect, then every update,
  as JSON text frames. The routes hold no database session while streaming.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, WebSocket, WebSocketDisconnect, status
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from app.api.auth import may_read, origin_allowed
from app.api.deps import MAX_ID, PageDep, PathId, SessionDep
from app.api.errors import NOT_FOUND
from app.api.routes.packs import thresholds as pack_thresholds
from app.core.serial import json_safe
from app.db import repositories as repo
from app.db.models import FlightRow
from app.live.hub import Hub
from app.live.manager import LiveManager
from app.live.packs import pack_for_flight
from app.live.recorder import flight_detail, list_flights
from app.services.errors import InvalidInput, NotFound, Unavailable
from app.vehicles.estimate import LivePack
from app.vehicles.session import (
    LinkCapacityError,
    VehicleLinkError,
    check_vehicle_url,
    split_system_id,
)

router = APIRouter(tags=["live"])
ws_router = APIRouter()


class ConnectBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    url: str | None = Field(
        default=None,
        description="MAVLink URL overriding the vehicle's stored one, e.g. udpin://127.0.0.1:14550",
        max_length=200,
    )
    evaluation_id: int | None = Field(
        default=None,
        ge=1,
        le=MAX_ID,
        description="the pre-flight evaluation (of this vehicle) the flight flies; without it "
        "the flight report matches the vehicle's latest evaluation of the downloaded mission",
    )
    pack: Annotated[int, Field(ge=1, le=MAX_ID)] | Annotated[str, Field(max_length=200)] | None = (
        Field(
            default=None,
            description="the physical pack fitted for the flight, by id or name (GET /api/packs): "
            "the live estimate uses its estimated capacity and resistance, and the flight, once "
            "ended, re-estimates them",
        )
    )


def _manager(request: Request) -> LiveManager:
    manager: LiveManager | None = getattr(request.app.state, "live", None)
    if manager is None:
        raise RuntimeError("live monitoring is not running")
    return manager


def _status(manager: LiveManager, vid: str) -> dict[str, Any]:
    s = manager.sessions.get(vid)
    if s is None:
        return {"vehicle_id": vid, "connected": False}
    return {
        "vehicle_id": vid,
        "connected": True,
        "url": s.url,
        "flight_id": s.flight_id,
        "link": s.link,
        "samples": s.estimator.n_samples,
        "mission_items": s.estimator.mission_items,
        "pack": None if s.pack is None else s.pack.summary,
    }


@router.post("/api/vehicles/{vehicle_id}/connect", responses=NOT_FOUND)
async def connect_vehicle(
    vehicle_id: PathId,
    request: Request,
    body: ConnectBody | None = None,
    sysid: Annotated[
        int | None,
        Query(ge=1, le=255, description="the vehicle's MAVLink system id, behind a router"),
    ] = None,
) -> dict[str, Any]:
    """Start monitoring the vehicle over MAVLink (loopback only) and record the flight.

    ``?sysid=N`` (or ``?sysid=N`` in the URL) picks one vehicle of several that share a
    port (a MAVLink router): their sessions share one link. A connect that is refused
    stores no flight."""
    manager = _manager(request)

    evaluation_id = None if body is None else body.evaluation_id
    pack_ref = None if body is None else body.pack

    def load() -> tuple[Any, str | None, LivePack | None]:
        with request.app.state.sessions() as session:
            row = repo.get_vehicle(session, vehicle_id=vehicle_id)
            if evaluation_id is not None:
                ev = repo.referenced(
                    lambda: repo.get_evaluation(session, evaluation_id=evaluation_id),
                    field="evaluation_id",
                )
                if ev.vehicle_id != vehicle_id:
                    raise InvalidInput(
                        f"evaluation {evaluation_id} was made for vehicle {ev.vehicle_id}, "
                        f"not vehicle {vehicle_id}",
                        location=["body", "evaluation_id"],
                    )
            profile = repo.vehicle_profile(row)
            if pack_ref is None or pack_ref == "":
                return profile, row.mavlink_url, None
            th = pack_thresholds(request.app.state.settings)
            profile, pack = pack_for_flight(session, pack_ref, profile, th)
            return profile, row.mavlink_url, pack

    profile, stored_url, pack = await run_in_threadpool(load)
    url = body.url if body is not None and body.url else stored_url
    if not url:
        raise InvalidInput(
            f'vehicle {vehicle_id} has no MAVLink URL: give one as {{"url": ...}}',
            location=["body", "url"],
        )
    try:
        check_vehicle_url(url, allow_all_interfaces=manager.settings.allow_all_interfaces)
    except ValueError as exc:
        raise InvalidInput(str(exc), location=["body", "url"]) from None
    if sysid is not None:
        base, in_url = split_system_id(url)
        if in_url is not None and in_url != sysid:
            raise InvalidInput(
                f"?sysid={sysid} and the URL's sysid={in_url} disagree: give one",
                location=["query", "sysid"],
            )
        url = f"{base}?sysid={sysid}"
    try:
        await manager.connect(
            vehicle_id, profile, url, db_vehicle_id=vehicle_id, evaluation_id=evaluation_id,
            pack=pack,
        )  # fmt: skip
    except LinkCapacityError as exc:
        raise Unavailable(str(exc)) from None
    except VehicleLinkError as exc:
        raise InvalidInput(str(exc), location=["body", "url"]) from None
    return _status(manager, str(vehicle_id))


@router.post("/api/vehicles/{vehicle_id}/disconnect", responses=NOT_FOUND)
async def disconnect_vehicle(vehicle_id: PathId, request: Request) -> dict[str, Any]:
    """Stop monitoring the vehicle in this process and close its recorded flight."""
    manager = _manager(request)
    session = await manager.disconnect(vehicle_id)
    if session is None:
        raise NotFound(f"vehicle {vehicle_id} is not connected to this server process")
    return {"vehicle_id": str(vehicle_id), "connected": False, "flight_id": session.flight_id}


@router.get("/api/vehicles/{vehicle_id}/live", responses=NOT_FOUND)
async def live_estimate(vehicle_id: PathId, request: Request) -> dict[str, Any]:
    """The vehicle's last estimate (keys of the live message format)."""
    hub: Hub = _manager(request).hub
    msg = await hub.get_latest(str(vehicle_id))
    if msg is None:
        raise NotFound(f"no live estimate for vehicle {vehicle_id}: connect it first")
    return msg


@router.get("/api/vehicles/{vehicle_id}/mission", responses=NOT_FOUND)
async def live_mission(vehicle_id: PathId, request: Request) -> dict[str, Any]:
    """The mission this process downloaded from the vehicle, as a pre-flight report with
    legs and point of no return (from the session's initial SoC), for the map."""
    from app.services.evaluation import evaluate

    session = _manager(request).sessions.get(str(vehicle_id))
    mission = None if session is None else session.estimator.mission
    if session is None or mission is None:
        raise NotFound(f"no mission downloaded from vehicle {vehicle_id} in this server process")
    soc0 = session.estimator.soc0
    # the estimator's start SoC may sit just outside (0, 1] (a full pack read under load)
    soc0 = None if soc0 is None else min(max(soc0, 1e-3), 1.0)
    report = await run_in_threadpool(evaluate, mission, session.vehicle, soc0=soc0)
    out: dict[str, Any] = report.to_json()
    out["source"] = "downloaded from the vehicle"
    out["flight_id"] = session.flight_id
    return out


@router.get("/api/live")
async def live_fleet(request: Request) -> dict[str, Any]:
    """Every vehicle's last estimate, and which sessions this process holds."""
    manager = _manager(request)
    return {
        "vehicles": await manager.hub.all_latest(),
        "sessions": [_status(manager, vid) for vid in manager.sessions],
    }


@router.get("/api/flights")
def get_flights(
    session: SessionDep,
    page: PageDep,
    vehicle_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
) -> list[dict[str, Any]]:
    """Recorded flights, newest first."""
    limit, offset = page
    return list_flights(session, vehicle_id=vehicle_id, limit=limit, offset=offset)


@router.get("/api/flights/{flight_id}", responses=NOT_FOUND)
def get_flight(
    flight_id: PathId,
    session: SessionDep,
    offset: Annotated[int, Query(ge=0, le=100_000_000, description="first sample k")] = 0,
    limit: Annotated[int, Query(ge=1, le=1_000_000, description="samples in the page")] = 100_000,
    max_points: Annotated[
        int | None, Query(ge=2, le=100_000, description="downsample the page to this many")
    ] = None,
) -> dict[str, Any]:
    """A flight with its samples and estimates (a page, optionally downsampled)."""
    row = session.get(FlightRow, flight_id)
    if row is None:
        raise NotFound(f"no flight with id {flight_id}", location=[f"flight {flight_id}"])
    return flight_detail(session, row, offset=offset, limit=limit, max_points=max_points)


def _ws_refusal(websocket: WebSocket) -> str | None:
    """Why this WebSocket may not stream (:mod:`app.api.auth`), or None."""
    settings = websocket.app.state.settings
    headers = websocket.headers
    if not origin_allowed(headers.get("origin"), headers.get("host"), settings):
        return "a page of another origin may not read this server's vehicles"
    token = websocket.query_params.get("token")
    scheme, _, value = (headers.get("authorization") or "").partition(" ")
    if token is None and scheme.lower() == "bearer":
        token = value
    if not may_read(token, settings):
        return "this server needs its token (?token=TOKEN or Authorization: Bearer TOKEN)"
    return None


async def _stream(websocket: WebSocket, vehicle_id: str | None) -> None:
    refusal = _ws_refusal(websocket)
    if refusal is not None:
        # closed before the handshake completes: the client sees HTTP 403
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=refusal)
        return
    await websocket.accept()
    manager: LiveManager | None = getattr(websocket.app.state, "live", None)
    if manager is None:
        await websocket.close(code=1011, reason="live monitoring is not running")
        return
    hub = manager.hub
    sub = hub.subscribe(vehicle_id)
    try:
        if vehicle_id is None:
            for msg in (await hub.all_latest()).values():
                sub.push(_dumps(msg))
        else:
            text = hub.latest_text(vehicle_id)
            if text is not None:
                sub.push(text)
        # A reader notices the client closing while the writer waits for updates.
        reader = asyncio.create_task(_drain(websocket))
        try:
            while not reader.done():
                getter = asyncio.ensure_future(sub.get())
                done, _ = await asyncio.wait({getter, reader}, return_when=asyncio.FIRST_COMPLETED)
                if getter not in done:
                    getter.cancel()
                    break
                await websocket.send_text(getter.result())
                # what queued meanwhile goes out without another wait
                while not reader.done() and (text := sub.pop_nowait()) is not None:
                    await websocket.send_text(text)
        finally:
            reader.cancel()
            with contextlib.suppress(BaseException):
                await reader
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass
    finally:
        hub.unsubscribe(sub)


def _dumps(msg: dict[str, Any]) -> str:
    return json.dumps(json_safe(msg), allow_nan=False)


async def _drain(websocket: WebSocket) -> None:
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            await websocket.receive_text()


@ws_router.websocket("/ws/vehicles/{vehicle_id}")
async def ws_vehicle(websocket: WebSocket, vehicle_id: int) -> None:
    await _stream(websocket, str(vehicle_id))


@ws_router.websocket("/ws/fleet")
async def ws_fleet(websocket: WebSocket) -> None:
    await _stream(websocket, None)
