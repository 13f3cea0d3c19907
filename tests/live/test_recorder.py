"""Flight recording: many flights' batches in one transaction, a bad batch alone refused."""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade
from app.db.models import FlightRow, FlightSampleRow
from app.live.recorder import BatchWriter, FlightRecorder, FlightStore
from app.vehicles.telemetry import Sample


def _sample(t: float) -> Sample:
    return Sample(
        time_s=t, v_v_mps=0.0, v_h_mps=5.0, voltage_v=24.0, current_a=20.0, power_w=480.0,
        thrust=0.5, battery_valid=True, mission_seq=2,
    )  # fmt: skip


@pytest.fixture
def store(tmp_path: Path) -> FlightStore:
    url = f"sqlite:///{tmp_path / 'rec.db'}"
    upgrade(url)
    return FlightStore(make_session_factory(make_engine(url)))


def _recorders(store: FlightStore, writer: BatchWriter, n: int) -> list[FlightRecorder]:
    ids = [store.create(vehicle_id=None, vehicle_name=f"v{k}", source="test") for k in range(n)]
    return [FlightRecorder(store, fid, writer=writer) for fid in ids]


def test_batches_of_one_moment_share_one_transaction(store: FlightStore) -> None:
    writer = BatchWriter(store)
    recs = _recorders(store, writer, 3)

    async def run() -> None:
        for j, rec in enumerate(recs):
            for k in range(5 + j):
                rec.add_sample(k, _sample(0.1 * k))
            rec.add_estimate({"seq": 0, "sample_index": 4, "time_s": 0.4, "soc_ekf": 0.9 - j})
        await asyncio.gather(*(r.flush() for r in recs))

    asyncio.run(run())
    assert writer.transactions == 1
    with store.sessions() as s:
        for j, rec in enumerate(recs):
            row = s.get(FlightRow, rec.flight_id)
            assert row is not None and row.n_samples == 5 + j and row.n_estimates == 1
            assert row.last_estimate is not None and row.last_estimate["soc_ekf"] == 0.9 - j
            n = s.scalar(
                select(func.count())
                .select_from(FlightSampleRow)
                .where(FlightSampleRow.flight_id == rec.flight_id)
            )
            assert n == 5 + j


def test_a_bad_batch_fails_alone_and_is_kept(store: FlightStore) -> None:
    writer = BatchWriter(store)
    good, bad = _recorders(store, writer, 2)

    async def run() -> list[BaseException | None]:
        good.add_sample(0, _sample(0.0))
        bad.add_sample(0, _sample(math.nan))  # time_s NOT NULL: the database refuses it
        bad._samples[0]["time_s"] = None
        return await asyncio.gather(good.flush(), bad.flush(), return_exceptions=True)

    outcomes = asyncio.run(run())
    assert outcomes[0] is None and isinstance(outcomes[1], Exception)
    assert len(bad._samples) == 1  # kept, to be retried with the next batch
    with store.sessions() as s:
        assert s.get(FlightRow, good.flight_id).n_samples == 1  # type: ignore[union-attr]
        assert s.get(FlightRow, bad.flight_id).n_samples == 0  # type: ignore[union-attr]
        assert s.scalar(select(func.count()).select_from(FlightSampleRow)) == 1


class _SlowStore(FlightStore):
    def write_batches(self, batches):  # type: ignore[no-untyped-def]
        time.sleep(0.3)  # a write in progress when the recorder is closed
        super().write_batches(batches)


def test_closing_during_a_write_writes_every_row_once(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'slow.db'}"
    upgrade(url)
    store = _SlowStore(make_session_factory(make_engine(url)))
    fid = store.create(vehicle_id=None, vehicle_name="v", source="test")
    rec = FlightRecorder(store, fid, flush_interval_s=0.1)

    async def run() -> None:
        rec.start()
        for k in range(3):
            rec.add_sample(k, _sample(0.1 * k))
        await asyncio.sleep(0.25)  # the loop's first write has begun
        rec.add_sample(3, _sample(0.3))
        await rec.close()  # before the fix: the first batch again, refused as a duplicate

    asyncio.run(run())
    with store.sessions() as s:
        row = s.get(FlightRow, fid)
        assert row is not None and row.state == "ended" and row.n_samples == 4
        ks = s.scalars(select(FlightSampleRow.k).where(FlightSampleRow.flight_id == fid)).all()
        assert sorted(ks) == [0, 1, 2, 3]
