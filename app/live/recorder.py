"""Flights into the database: samples and estimates in batches, never on the event loop.

A :class:`FlightRecorder` buffers what a session fed and said and writes it every
``flush_interval_s`` in one short transaction on a worker thread (``asyncio.to_thread``):
no database session is ever held while streaming, and a server restart loses at most
the last batch. The flight row also keeps what the estimator started from (SoC_0, the
sample period, the mission in its native form) so that ``GET /api/flights/{id}`` gives
everything a replay needs.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, cast

from sqlalchemy import Table, bindparam, func, insert, or_, select, update
from sqlalchemy.orm import Session, defer, sessionmaker

from app.db.engine import session_scope
from app.db.flights import flight_summary
from app.db.models import FlightEstimateRow, FlightRow, FlightSampleRow
from app.vehicles.telemetry import Sample

log = logging.getLogger(__name__)
# Core inserts (executemany on the tables), not the ORM's bulk path: rows only go in.
_SAMPLES = cast(Table, FlightSampleRow.__table__)
_ESTIMATES = cast(Table, FlightEstimateRow.__table__)
_FLIGHTS = cast(Table, FlightRow.__table__)


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def sample_row(flight_id: int, k: int, s: Sample) -> dict[str, Any]:
    return {
        "flight_id": flight_id, "k": k, "time_s": s.time_s, "v_v_mps": s.v_v_mps,
        "v_h_mps": s.v_h_mps, "voltage_v": _num(s.voltage_v), "current_a": _num(s.current_a),
        "power_w": s.power_w, "thrust": _num(s.thrust), "battery_valid": s.battery_valid,
        "mission_seq": s.mission_seq, "lat_deg": _num(s.lat_deg), "lon_deg": _num(s.lon_deg),
        "alt_m": _num(s.alt_m), "in_air": s.in_air, "armed": s.armed,
        "degraded": s.degraded[:500],
    }  # fmt: skip


SAMPLE_FIELDS = (
    "k", "time_s", "v_v_mps", "v_h_mps", "voltage_v", "current_a", "power_w", "thrust",
    "battery_valid", "mission_seq", "lat_deg", "lon_deg", "alt_m", "in_air", "armed", "degraded",
)  # fmt: skip


class FlightStore:
    """Short transactions on the flight tables (blocking; call from a worker thread)."""

    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def create(
        self,
        *,
        vehicle_id: int | None,
        vehicle_name: str,
        source: str,
        owner: str | None = None,
        evaluation_id: int | None = None,
        pack_id: int | None = None,
    ) -> int:
        with session_scope(self.sessions) as s:
            row = FlightRow(
                vehicle_id=vehicle_id, vehicle_name=vehicle_name, source=source[:500],
                evaluation_id=evaluation_id,
                state="recording", n_samples=0, n_estimates=0, owner=owner,
                updated_at=datetime.now(UTC), pack_id=pack_id,
            )  # fmt: skip
            s.add(row)
            s.flush()
            return int(row.id)

    def write_batches(self, batches: list[Batch]) -> None:
        """Several flights' batches in one transaction.

        One insert of all their samples, one of all their estimates, and one UPDATE per
        set of flight columns written.
        """
        samples = [r for b in batches for r in b.samples]
        estimates = [r for b in batches for r in b.estimates]
        now = datetime.now(UTC)
        updates: dict[tuple[str, ...], list[dict[str, Any]]] = {}
        for b in batches:
            # the flight row without loading it: its JSON columns (the mission, the last
            # estimate, the estimator's state) are written, never read back, every second
            values = {**b.meta, "updated_at": now}
            row = {f"v_{k}": v for k, v in values.items()}  # a bind may not bear a column's name
            updates.setdefault(tuple(sorted(values)), []).append({"_flight_id": b.flight_id, **row})
        with session_scope(self.sessions) as s:
            if samples:
                s.execute(insert(_SAMPLES), samples)
            if estimates:
                s.execute(insert(_ESTIMATES), estimates)
            for keys, rows in updates.items():
                stmt = (
                    update(_FLIGHTS)
                    .where(_FLIGHTS.c.id == bindparam("_flight_id"))
                    .values({k: bindparam(f"v_{k}") for k in keys})
                )
                s.connection().execute(stmt, rows)

    def recover(self, *, stale_after_s: float) -> int:
        """Flights left ``recording`` and not written for ``stale_after_s``: ``interrupted``.

        Another server process may be recording its own flights now (scale-out over
        Redis): those it writes every batch are left alone.
        """
        cutoff = datetime.now(UTC) - timedelta(seconds=stale_after_s)
        with session_scope(self.sessions) as s:
            rows = s.scalars(
                select(FlightRow).where(
                    FlightRow.state == "recording",
                    or_(FlightRow.updated_at.is_(None), FlightRow.updated_at < cutoff),
                )
            ).all()
            for row in rows:
                row.state = "interrupted"
                row.ended_at = row.ended_at or row.updated_at or datetime.now(UTC)
            return len(rows)

    def claim(
        self, *, owner: str, stale_after_s: float, within_s: float, busy: set[int]
    ) -> list[ResumePoint]:
        """Take over the flights whose server went away, to resume them in this process.

        A flight qualifies when it was left ``recording`` or ``interrupted`` with a saved
        estimator state, its last batch is older than ``stale_after_s`` (its server is
        gone) but younger than ``within_s`` (beyond, the vehicle has landed or rebooted),
        and its vehicle is not in ``busy`` (held here). Only a vehicle's latest flight is
        taken. Each is claimed by a conditional update, so that of two processes only one
        resumes it.
        """
        now = datetime.now(UTC)
        out: list[ResumePoint] = []
        with session_scope(self.sessions) as s:
            rows = s.scalars(
                select(FlightRow)
                .where(
                    FlightRow.state.in_(("recording", "interrupted")),
                    FlightRow.estimator_state.is_not(None),
                    FlightRow.vehicle_id.is_not(None),
                    FlightRow.updated_at < now - timedelta(seconds=stale_after_s),
                    FlightRow.updated_at > now - timedelta(seconds=within_s),
                )
                .order_by(FlightRow.updated_at.desc())
            ).all()
            seen = set(busy)
            for row in rows:
                vid = int(row.vehicle_id) if row.vehicle_id is not None else -1
                if vid in seen:
                    continue
                seen.add(vid)
                taken = s.execute(
                    update(FlightRow)
                    .where(
                        FlightRow.id == row.id,
                        FlightRow.state == row.state,
                        FlightRow.updated_at == row.updated_at,
                    )
                    .values(state="recording", owner=owner, updated_at=now, ended_at=None)
                    .execution_options(synchronize_session=False)
                )
                if getattr(taken, "rowcount", 0) == 1 and row.estimator_state is not None:
                    out.append(
                        ResumePoint(
                            flight_id=int(row.id),
                            vehicle_id=vid,
                            source=row.source,
                            state=dict(row.estimator_state),
                            n_samples=int(row.n_samples),
                            n_estimates=int(row.n_estimates),
                        )
                    )
        return out

    def give_up(self, *, flight_id: int) -> None:
        """A claimed flight that could not be resumed: interrupted, never tried again."""
        with session_scope(self.sessions) as s:
            row = s.get(FlightRow, flight_id)
            if row is not None:
                row.state, row.estimator_state = "interrupted", None
                row.ended_at = row.ended_at or datetime.now(UTC)

    def discard(self, flight_id: int) -> None:
        """A flight whose link never opened (a refused connect): nothing of it is kept."""
        with session_scope(self.sessions) as s:
            row = s.get(FlightRow, flight_id)
            if row is not None:
                s.delete(row)

    def forget(self, *, vehicle_id: int) -> None:
        """A new flight of the vehicle starts: its interrupted ones are not resumed."""
        with session_scope(self.sessions) as s:
            s.execute(
                update(FlightRow)
                .where(
                    FlightRow.vehicle_id == vehicle_id,
                    FlightRow.state.in_(("recording", "interrupted")),
                    FlightRow.estimator_state.is_not(None),
                )
                .values(estimator_state=None)
                .execution_options(synchronize_session=False)
            )


@dataclass(frozen=True)
class ResumePoint:
    """A flight claimed to be resumed: where its server left it."""

    flight_id: int
    vehicle_id: int
    source: str
    state: dict[str, Any]
    n_samples: int
    n_estimates: int


@dataclass(frozen=True)
class Batch:
    """What one flight's recorder writes in one go: rows and flight-row columns."""

    flight_id: int
    samples: list[dict[str, Any]]
    estimates: list[dict[str, Any]]
    meta: dict[str, Any]


class BatchWriter:
    """Every flight's batches of one moment in one transaction, on a worker thread.

    The recorders flush on the same clock ticks (:meth:`FlightRecorder._loop`), so with
    many vehicles one transaction per tick goes to the database instead of one per
    flight. If the combined write fails, each batch is tried alone, so that one flight's
    bad batch does not hold back the others.
    """

    def __init__(self, store: FlightStore) -> None:
        self.store = store
        self._queue: list[tuple[Batch, asyncio.Future[None]]] = []
        self._scheduled = False
        self._tasks: set[asyncio.Task[None]] = set()
        self.transactions = 0

    async def write(self, batch: Batch) -> None:
        loop = asyncio.get_running_loop()
        done: asyncio.Future[None] = loop.create_future()
        self._queue.append((batch, done))
        if not self._scheduled:
            self._scheduled = True
            # after the callbacks of this tick have queued theirs
            loop.call_soon(self._start_drain)
        await done

    def _start_drain(self) -> None:
        task = asyncio.ensure_future(self._drain())
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _drain(self) -> None:
        items, self._queue, self._scheduled = self._queue, [], False
        if not items:
            return
        try:
            await asyncio.to_thread(self.store.write_batches, [b for b, _ in items])
            self.transactions += 1
            outcomes: list[BaseException | None] = [None] * len(items)
        except Exception:
            outcomes = []
            for b, _ in items:
                try:
                    await asyncio.to_thread(self.store.write_batches, [b])
                    self.transactions += 1
                    outcomes.append(None)
                except Exception as exc:
                    outcomes.append(exc)
        for (_, fut), outcome in zip(items, outcomes, strict=True):
            if fut.done():  # its recorder was cancelled meanwhile
                continue
            if outcome is None:
                fut.set_result(None)
            else:
                fut.set_exception(outcome)


class FlightRecorder:
    """Buffers one session's samples and estimates and flushes them in batches."""

    def __init__(
        self,
        store: FlightStore,
        flight_id: int,
        *,
        flush_interval_s: float = 1.0,
        owner: str | None = None,
        state: Callable[[], dict[str, Any]] | None = None,
        writer: BatchWriter | None = None,
    ):
        self.store = store
        self.writer = writer or BatchWriter(store)  # alone, a writer of its own
        self.flight_id = flight_id
        self.flush_interval_s = flush_interval_s
        self.owner = owner
        # The estimator's state, saved with each batch: taken in the same step of the loop
        # as the batch, it is the state after exactly the samples written.
        self.state = state
        self._samples: list[dict[str, Any]] = []
        self._estimates: list[dict[str, Any]] = []
        self._meta: dict[str, Any] = {}
        self._task: asyncio.Task[None] | None = None
        self._lock = asyncio.Lock()
        self.batches = 0
        self.n_samples = 0
        self.n_estimates = 0
        self.closed = False  # ended: nothing more is taken
        self._end_task: asyncio.Task[None] | None = None

    def add_sample(self, k: int, s: Sample) -> None:
        if self.closed:
            return
        self._samples.append(sample_row(self.flight_id, k, s))
        self.n_samples += 1

    def add_estimate(self, msg: dict[str, Any]) -> None:
        if self.closed:
            return
        self._estimates.append(
            {
                "flight_id": self.flight_id, "seq": int(msg["seq"]),
                "sample_index": int(msg["sample_index"]), "time_s": msg["time_s"], "data": msg,
            }
        )  # fmt: skip
        self.n_estimates += 1
        self._meta["last_estimate"] = msg

    def set_meta(self, **meta: Any) -> None:
        self._meta.update(meta)

    def start(self) -> None:
        self._task = asyncio.create_task(self._loop(), name=f"flight-recorder-{self.flight_id}")

    async def _loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            # on the ticks of the loop clock, so that every recorder's batch of this moment
            # goes into one transaction (BatchWriter)
            period = self.flush_interval_s
            await asyncio.sleep(period - loop.time() % period)
            try:
                await self.flush()
            except Exception as exc:  # the database may be briefly away: keep the batch
                log.warning("flight %d: writing a batch failed: %s", self.flight_id, exc)

    async def flush(self) -> None:
        async with self._lock:
            samples, estimates, meta = self._samples, self._estimates, self._meta
            if not (samples or estimates or meta):
                return
            self._samples, self._estimates, self._meta = [], [], {}
            meta = {**meta, "n_samples": self.n_samples, "n_estimates": self.n_estimates}
            if self.owner is not None:
                meta["owner"] = self.owner
            if self.state is not None:
                try:
                    meta["estimator_state"] = self.state()
                except Exception:  # never lose a batch for it; the last saved state stands
                    log.exception("flight %d: estimator state not saved", self.flight_id)
            try:
                await self.writer.write(Batch(self.flight_id, samples, estimates, meta))
            except BaseException:
                # put the batch back in front, to be retried with the next one
                self._samples = samples + self._samples
                self._estimates = estimates + self._estimates
                self._meta = {**meta, **self._meta}
                raise
            self.batches += 1

    def end(self, state: str = "ended") -> asyncio.Task[None]:
        """The flight is over (landed and disarmed): take nothing more, write the last
        batch with ``state`` on the running loop; the task is kept until it is done."""
        self.closed = True
        if self._end_task is None:
            self._end_task = asyncio.get_running_loop().create_task(self.close(state))
        return self._end_task

    async def close(self, state: str = "ended") -> None:
        """Write the last batch; ``state`` ``interrupted`` leaves the flight to resume."""
        self.closed = True
        if self._task is not None:
            # Not in the middle of a write: a cancelled write may still land in its thread,
            # and its batch, put back, would then be written twice (UNIQUE (flight_id, k)).
            async with self._lock:
                self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._meta.setdefault("state", state)
        self.set_meta(ended_at=datetime.now(UTC))
        await self.flush()


def list_flights(
    session: Session, *, vehicle_id: int | None, limit: int, offset: int
) -> list[dict[str, Any]]:
    # A summary: the mission and the estimator's state (tens of KB a flight) stay unread.
    heavy = (FlightRow.mission, FlightRow.last_estimate, FlightRow.estimator_state)
    stmt = (
        select(FlightRow)
        .options(*(defer(c) for c in heavy))
        .order_by(FlightRow.id.desc())
        .limit(limit)
        .offset(offset)
    )
    if vehicle_id is not None:
        stmt = stmt.where(FlightRow.vehicle_id == vehicle_id)
    return [flight_summary(r) for r in session.scalars(stmt)]


def flight_detail(
    session: Session, row: FlightRow, *, offset: int, limit: int, max_points: int | None
) -> dict[str, Any]:
    """The flight with a page of its samples and estimates (``k`` from ``offset``).

    ``max_points`` downsamples the page to at most that many samples (every n-th).
    """
    out = flight_summary(row)
    out["mission"] = row.mission
    out["last_estimate"] = row.last_estimate
    stride = 1
    n_page = max(0, min(limit, row.n_samples - offset))
    if max_points is not None and n_page > max_points:
        stride = math.ceil(n_page / max_points)
    cols = [getattr(FlightSampleRow, f) for f in SAMPLE_FIELDS]
    where = [
        FlightSampleRow.flight_id == row.id,
        FlightSampleRow.k >= offset,
        FlightSampleRow.k < offset + limit,
    ]
    if stride > 1:
        where.append((FlightSampleRow.k - offset) % stride == 0)
    rows = session.execute(select(*cols).where(*where).order_by(FlightSampleRow.k)).all()
    out["samples"] = [dict(zip(SAMPLE_FIELDS, r, strict=True)) for r in rows]
    est_where = [
        FlightEstimateRow.flight_id == row.id,
        # estimates made before the first sample (index -1) belong to the first page
        FlightEstimateRow.sample_index >= (offset if offset > 0 else -1),
        FlightEstimateRow.sample_index < offset + limit,
    ]
    n_est = session.scalar(select(func.count()).select_from(FlightEstimateRow).where(*est_where))
    est_stride = 1
    if max_points is not None and n_est and n_est > max_points:
        est_stride = math.ceil(n_est / max_points)
    ests = session.scalars(
        select(FlightEstimateRow.data).where(*est_where).order_by(FlightEstimateRow.seq)
    ).all()
    out["estimates"] = list(ests)[::est_stride]
    out["page"] = {
        "offset": offset,
        "limit": limit,
        "stride": stride,
        "estimate_stride": est_stride,
    }
    return out
