"""MAVSDK's links per process: the one beyond the limit is refused, before anything is stored.

Real MAVSDK links listening on loopback (no vehicle is needed to open one); the limit is
lowered to 2 so that the test does not need 33 of them. Why the limit exists:
:data:`app.vehicles.session.MAX_MAVLINK_LINKS`.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade
from app.db.models import FlightRow
from app.live.hub import Hub
from app.live.manager import LiveManager
from app.live.recorder import FlightStore
from app.profiles import load_vehicle
from app.vehicles import session as session_mod
from app.vehicles.bridge import ThreadBridge
from app.vehicles.session import LinkCapacityError, MavsdkLink
from tests.sim_link import free_port, run_async

VEHICLE = load_vehicle("paper-hexarotor")


def _link(loop: asyncio.AbstractEventLoop) -> MavsdkLink:
    return MavsdkLink(
        f"udpin://127.0.0.1:{free_port()}", loop=loop, bridge=ThreadBridge(loop, 16),
        on_event=lambda *_: None, rate_hz=10.0,
    )  # fmt: skip


def test_a_link_beyond_the_limit_is_refused_and_a_closed_one_frees_its_slot(monkeypatch):
    base = session_mod.mavlink_links_open()  # 0 unless an earlier test leaked one
    monkeypatch.setattr(session_mod, "MAX_MAVLINK_LINKS", base + 2)

    async def run() -> None:
        loop = asyncio.get_running_loop()
        a, b, c = _link(loop), _link(loop), _link(loop)
        a.open()
        b.open()
        try:
            assert session_mod.mavlink_links_open() == base + 2
            with pytest.raises(LinkCapacityError, match=r"MAVLink links.*REDIS_URL"):
                c.open()
            assert session_mod.mavlink_links_open() == base + 2  # the refused one took none
            a.close()
            assert session_mod.mavlink_links_open() == base + 1
            c.open()
            assert session_mod.mavlink_links_open() == base + 2
        finally:
            for link in (a, b, c):
                link.close()
        assert session_mod.mavlink_links_open() == base

    run_async(run())


def test_the_manager_refuses_before_it_records_a_flight(monkeypatch, tmp_path: Path):
    monkeypatch.setattr(session_mod, "MAX_MAVLINK_LINKS", session_mod.mavlink_links_open() + 1)
    url = f"sqlite:///{tmp_path / 'cap.db'}"
    upgrade(url)
    sessions = make_session_factory(make_engine(url))

    async def run() -> None:
        manager = LiveManager(Hub(redis_url=None), FlightStore(sessions))
        try:
            await manager.connect(1, VEHICLE, f"udpin://127.0.0.1:{free_port()}")
            with pytest.raises(LinkCapacityError):
                await manager.connect(2, VEHICLE, f"udpin://127.0.0.1:{free_port()}")
            # connecting the same vehicle again frees its own link first: allowed
            await manager.connect(1, VEHICLE, f"udpin://127.0.0.1:{free_port()}")
            assert sorted(manager.sessions) == ["1"]
        finally:
            await manager.stop_all()

    run_async(run())
    with sessions() as s:
        assert s.scalar(select(func.count()).select_from(FlightRow)) == 2  # none for vehicle 2
        assert s.scalar(select(func.count()).where(FlightRow.state == "failed")) == 0
