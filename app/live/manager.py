"""The vehicle sessions one server process holds, wired to the hub and the recorder."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import socket
import uuid
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from app.core.mission.model import Mission
from app.core.record import FlightRecord
from app.core.vehicle import VehicleProfile
from app.db import repositories as repo
from app.db.engine import session_scope
from app.db.packs import reestimate_flight
from app.live.hub import Hub
from app.live.recorder import BatchWriter, FlightRecorder, FlightStore, ResumePoint
from app.vehicles.estimate import LinkState, LivePack
from app.vehicles.session import SessionSettings, VehicleSession, check_link_capacity
from app.vehicles.telemetry import MAX_CLOCK_JUMP_S, Sample

log = logging.getLogger(__name__)


RESUME_WITHIN_S = MAX_CLOCK_JUMP_S
"""A flight whose last batch is older is not resumed: the vehicle clock's gap would read
as a reboot, and the vehicle has landed by then."""


class LiveManager:
    """Connect, disconnect and list the sessions of this process.

    Flights are resumed across server restarts: each batch saves the session's state
    (:meth:`VehicleSession.state_dict`), a clean shutdown leaves the flights
    ``interrupted``, and :meth:`resume_stale` (every ``resume_stale_s`` while running)
    claims the flights whose server has not written for that long, reconnects their
    vehicles and goes on from the saved state. ``profile_of`` gives a stored vehicle's
    profile by its id.
    """

    def __init__(
        self,
        hub: Hub,
        store: FlightStore | None,
        *,
        settings: SessionSettings | None = None,
        flush_interval_s: float = 1.0,
        profile_of: Callable[[int], VehicleProfile] | None = None,
        resume_stale_s: float = 5.0,
        on_flight_ended: Callable[[int], Any] | None = None,
    ) -> None:
        self.hub = hub
        self.store = store
        self.settings = settings or SessionSettings()
        self.flush_interval_s = flush_interval_s
        self.profile_of = profile_of
        self.resume_stale_s = resume_stale_s
        # after a flight is recorded to its end (blocking, run off the loop): the pack's
        # re-estimate from it (app.db.packs.reestimate_flight)
        self.on_flight_ended = on_flight_ended
        self._after_tasks: set[asyncio.Task[None]] = set()
        # every flight's batch of one moment in one transaction
        self.writer = None if store is None else BatchWriter(store)
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.sessions: dict[str, VehicleSession] = {}
        self.recorders: dict[str, FlightRecorder] = {}
        self._lock = asyncio.Lock()
        self._resume_task: asyncio.Task[None] | None = None

    async def connect(
        self,
        vehicle_id: int | str,
        vehicle: VehicleProfile,
        url: str | None,
        *,
        db_vehicle_id: int | None = None,
        resume: ResumePoint | None = None,
        evaluation_id: int | None = None,
        pack: LivePack | None = None,
        record: FlightRecord | None = None,
        mission: Mission | None = None,
    ) -> VehicleSession:
        """A new session for the vehicle (an existing one is stopped first).

        ``pack``: the physical pack fitted; the flight is recorded as its, and re-estimates
        it when it ends. ``record`` (and its ``mission``) instead of ``url``: a recorded
        flight replayed as fast as it is taken, through the same session and recorder.

        ``resume`` continues a claimed flight (:meth:`FlightStore.claim`) from its saved
        state; without it a new flight is recorded and the vehicle's interrupted ones are
        no longer resumed. ``evaluation_id`` is the pre-flight evaluation the flight flies
        (checked by the caller), kept with the new flight for its report.
        """
        vid = str(vehicle_id)
        session = VehicleSession(
            vid, vehicle, url=url, settings=self.settings,
            resume_state=None if resume is None else resume.state, pack=pack, record=record,
            mission=mission, replay_speed=math.inf,
        )  # fmt: skip
        source = url if url is not None else "replay"
        async with self._lock:
            # refused before anything is stopped or stored (MAVSDK's links per process)
            old = self.sessions.get(vid)
            if url is not None:
                check_link_capacity(url, freed=int(old is not None and old.url is not None))
            await self._disconnect(vid)
            recorder = None
            if self.store is not None:
                if resume is not None:
                    flight_id = resume.flight_id
                else:
                    flight_id = await run_in_threadpool(
                        self.store.create, vehicle_id=db_vehicle_id, vehicle_name=vehicle.name,
                        source=source, owner=self.owner, evaluation_id=evaluation_id,
                        pack_id=None if pack is None else pack.pack_id,
                    )  # fmt: skip
                recorder = FlightRecorder(
                    self.store, flight_id, flush_interval_s=self.flush_interval_s,
                    owner=self.owner, state=session.state_dict, writer=self.writer,
                )  # fmt: skip
                if resume is not None:
                    recorder.n_samples, recorder.n_estimates = resume.n_samples, resume.n_estimates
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
                    if resume is None and self.store is not None:
                        # a refused connect stores nothing: no flight row of a link never open
                        await run_in_threadpool(self.store.discard, recorder.flight_id)
                raise
            if resume is None and db_vehicle_id is not None and self.store is not None:
                # a new flight of the vehicle has started: its interrupted ones are not resumed
                await run_in_threadpool(self.store.forget, vehicle_id=db_vehicle_id)
            if recorder is not None:
                recorder.start()
            self.sessions[vid] = session
        return session

    def _on_estimate(self, session: VehicleSession, rec: FlightRecorder | None) -> Any:
        mission_seen: list[Any] = [None]

        def on_estimate(msg: dict[str, Any]) -> None:
            self.hub.publish(msg)
            if rec is None or rec.closed:
                return
            est = session.estimator
            if est.soc0 is not None:
                rec.set_meta(soc0=est.soc0, sample_period_s=est.sample_period_s)
            if est.mission is not mission_seen[0]:
                mission_seen[0] = est.mission
                rec.set_meta(mission=est.mission_native)
            rec.add_estimate(msg)
            if msg.get("flight_ended") and not rec.closed:
                # landed and disarmed: the flight is recorded to here and closed; the
                # vehicle stays connected (its estimates still go to the dashboard)
                if self.recorders.get(session.vehicle_id) is rec:
                    self.recorders.pop(session.vehicle_id)
                task = rec.end("ended")
                task.add_done_callback(lambda t: self._ended(t, rec.flight_id))

        return on_estimate

    def _ended(self, written: asyncio.Task[None], flight_id: int) -> None:
        """The flight's last batch is written: what follows a recorded flight, off the loop."""
        if self.on_flight_ended is None or written.cancelled() or written.exception():
            return
        task = asyncio.get_running_loop().create_task(self._after_flight(flight_id))
        self._after_tasks.add(task)
        task.add_done_callback(self._after_tasks.discard)

    async def _after_flight(self, flight_id: int) -> None:
        assert self.on_flight_ended is not None
        try:
            await run_in_threadpool(self.on_flight_ended, flight_id)
        except Exception:  # the flight stays recorded; its pack is re-estimated on no read
            log.exception("flight %d: the pack's re-estimate failed", flight_id)

    async def wait_after_flights(self) -> None:
        """Until every re-estimate started so far is done (tests, shutdown)."""
        while self._after_tasks:
            await asyncio.gather(*list(self._after_tasks), return_exceptions=True)

    @staticmethod
    def _on_sample(_session: VehicleSession, rec: FlightRecorder | None) -> Any:
        def on_sample(k: int, s: Sample) -> None:
            if rec is not None:
                rec.add_sample(k, s)

        return on_sample

    async def resume_stale(self) -> list[int]:
        """One pass: claim the flights whose server went away and resume them here.

        Returns the ids of the flights resumed. A flight that cannot be resumed (its
        vehicle deleted, its state refused, its URL busy) is left ``interrupted`` and
        never tried again.
        """
        if self.store is None or self.profile_of is None:
            return []
        busy = {int(v) for v in self.sessions if v.isdigit()}
        points = await run_in_threadpool(
            self.store.claim, owner=self.owner, stale_after_s=self.resume_stale_s,
            within_s=RESUME_WITHIN_S, busy=busy,
        )  # fmt: skip
        resumed = []
        for p in points:
            try:
                profile = await run_in_threadpool(self.profile_of, p.vehicle_id)
                await self.connect(
                    p.vehicle_id, profile, p.source, db_vehicle_id=p.vehicle_id, resume=p
                )
            except Exception as exc:
                log.warning("flight %d: not resumed: %s", p.flight_id, exc)
                await run_in_threadpool(self.store.give_up, flight_id=p.flight_id)
                continue
            log.warning("flight %d of vehicle %d resumed from its saved state",
                        p.flight_id, p.vehicle_id)  # fmt: skip
            resumed.append(p.flight_id)
        return resumed

    async def _resume_loop(self) -> None:
        while True:
            try:
                await self.resume_stale()
            except Exception:  # the database may be briefly away: try again next time
                log.exception("resuming flights failed")
            await asyncio.sleep(self.resume_stale_s)

    def start_resuming(self) -> None:
        self._resume_task = asyncio.create_task(self._resume_loop(), name="flight-resume")

    async def disconnect(self, vehicle_id: int | str) -> VehicleSession | None:
        """Stop the vehicle's session: its flight ends (it is not resumed)."""
        async with self._lock:
            return await self._disconnect(str(vehicle_id))

    async def _disconnect(self, vid: str, *, state: str = "ended") -> VehicleSession | None:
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
                await recorder.close(state)
            except Exception as exc:
                log.warning("flight %d: final batch not written: %s", recorder.flight_id, exc)
            else:
                if state == "ended" and self.on_flight_ended is not None:
                    # disconnected after a flight: it counts (one that never flew does not)
                    await self._after_flight(recorder.flight_id)
        return session

    async def stop_all(self) -> None:
        """Server shutdown: the flights are left ``interrupted``, to be resumed."""
        if self._resume_task is not None:
            self._resume_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._resume_task
        async with self._lock:
            for vid in list(self.sessions):
                await self._disconnect(vid, state="interrupted")
        await self.wait_after_flights()


@asynccontextmanager
async def live_lifespan(app: FastAPI) -> AsyncIterator[None]:
    """Lifespan hook: the hub (with Redis when ``REDIS_URL`` is set) and the sessions."""
    settings = app.state.settings
    hub = Hub(redis_url=settings.redis_url)
    await hub.start()
    store = FlightStore(app.state.sessions)
    stale_s = float(getattr(settings, "resume_stale_s", 5.0))
    interrupted = await run_in_threadpool(store.recover, stale_after_s=stale_s)
    if interrupted:
        log.warning("marked %d flight(s) the last run left recording as interrupted", interrupted)

    def profile_of(vehicle_id: int) -> VehicleProfile:
        with app.state.sessions() as session:
            return repo.vehicle_profile(repo.get_vehicle(session, vehicle_id=vehicle_id))

    def flight_ended(flight_id: int) -> None:
        with session_scope(app.state.sessions) as session:
            reestimate_flight(session, flight_id=flight_id)

    manager = LiveManager(
        hub,
        store,
        on_flight_ended=flight_ended,
        settings=SessionSettings(
            allow_all_interfaces=bool(getattr(settings, "live_allow_all_interfaces", False))
        ),
        profile_of=profile_of,
        resume_stale_s=stale_s,
    )
    app.state.live = manager
    if bool(getattr(settings, "resume_flights", True)):
        manager.start_resuming()
    try:
        yield
    finally:
        await manager.stop_all()
        await hub.stop()
        app.state.live = None
