"""The vehicle sessions one server process holds, wired to the hub and the recorder."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from app.core.mission.parse import mission_to_native
from app.core.vehicle import VehicleProfile
from app.live.hub import Hub
from app.live.recorder import FlightRecorder, FlightStore
from app.vehicles.estimate import LinkState
from app.vehicles.session import SessionSettings, VehicleSession
from app.vehicles.telemetry import Sample

log = logging.getLogger(__name__)


class LiveManager:
    """Connect, disconnect and list the sessions of this process."""

    def __init__(
        self,
        hub: Hub,
        store: FlightStore | None,
        *,
        settings: SessionSettings | None = None,
        flush_interval_s: float = 1.0,
    ) -> None:
        self.hub = hub
        self.store = store
        self.settings = settings or SessionSettings()
        self.flush_interval_s = flush_interval_s
        self.sessions: dict[str, VehicleSession] = {}
        self.recorders: dict[str, FlightRecorder] = {}
        self._lock = asyncio.Lock()

    async def connect(
        self,
        vehicle_id: int | str,
        vehicle: VehicleProfile,
        url: str,
        *,
        db_vehicle_id: int | None = None,
    ) -> VehicleSession:
        """A new session for the vehicle (an existing one is stopped first)."""
        vid = str(vehicle_id)
        session = VehicleSession(vid, vehicle, url=url, settings=self.settings)
        async with self._lock:
            await self._disconnect(vid)
            recorder = None
            if self.store is not None:
                flight_id = await run_in_threadpool(
                    self.store.create, vehicle_id=db_vehicle_id, vehicle_name=vehicle.name,
                    source=url,
                )  # fmt: skip
                recorder = FlightRecorder(
                    self.store, flight_id, flush_interval_s=self.flush_interval_s
                )
                session.flight_id = flight_id
                self.recorders[vid] = recorder
            session.on_estimate = self._on_estimate(session, recorder)
            session.on_sample = self._on_sample(session, recorder)
            try:
                await session.start()
            except BaseException:
                self.recorders.pop(vid, None)
                if recorder is not None:
                    recorder.set_meta(state="failed")
                    await recorder.close()
                raise
            if recorder is not None:
                recorder.start()
            self.sessions[vid] = session
        return session

    def _on_estimate(self, session: VehicleSession, rec: FlightRecorder | None) -> Any:
        mission_seen: list[Any] = [None]

        def on_estimate(msg: dict[str, Any]) -> None:
            self.hub.publish(msg)
            if rec is None:
                return
            est = session.estimator
            if est.soc0 is not None:
                rec.set_meta(soc0=est.soc0, sample_period_s=est.sample_period_s)
            if est.mission is not mission_seen[0]:
                mission_seen[0] = est.mission
                rec.set_meta(
                    mission=None if est.mission is None else mission_to_native(est.mission)
                )
            rec.add_estimate(msg)

        return on_estimate

    @staticmethod
    def _on_sample(_session: VehicleSession, rec: FlightRecorder | None) -> Any:
        def on_sample(k: int, s: Sample) -> None:
            if rec is not None:
                rec.add_sample(k, s)

        return on_sample

    async def disconnect(self, vehicle_id: int | str) -> VehicleSession | None:
        async with self._lock:
            return await self._disconnect(str(vehicle_id))

    async def _disconnect(self, vid: str) -> VehicleSession | None:
        session = self.sessions.pop(vid, None)
        if session is None:
            return None
        await session.stop()
        # A last word, so that nobody reads the previous estimate as current.
        final = session.estimator.estimate(
            LinkState(link="stale", degraded="disconnected"),
            vehicle_id=vid,
            flight_id=session.flight_id,
        )
        final["reason"] = "disconnected from this server: no live estimate"
        if session.on_estimate is not None:
            session.on_estimate(final)
        recorder = self.recorders.pop(vid, None)
        if recorder is not None:
            try:
                await recorder.close()
            except Exception as exc:
                log.warning("flight %d: final batch not written: %s", recorder.flight_id, exc)
        return session

    async def stop_all(self) -> None:
        for vid in list(self.sessions):
            await self.disconnect(vid)


@asynccontextmanager
async def live_lifespan(app: FastAPI) -> AsyncIterator[None]:
    """Lifespan hook: the hub (with Redis when ``REDIS_URL`` is set) and the sessions."""
    settings = app.state.settings
    hub = Hub(redis_url=settings.redis_url)
    await hub.start()
    store = FlightStore(app.state.sessions)
    interrupted = await run_in_threadpool(store.recover)
    if interrupted:
        log.warning("marked %d flight(s) the last run left recording as interrupted", interrupted)
    manager = LiveManager(
        hub,
        store,
        settings=SessionSettings(
            allow_all_interfaces=bool(getattr(settings, "live_allow_all_interfaces", False))
        ),
    )
    app.state.live = manager
    try:
        yield
    finally:
        await manager.stop_all()
        await hub.stop()
        app.state.live = None
