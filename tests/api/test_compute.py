"""The request compute pool (app.api.compute): real worker processes, errors as raised."""

from __future__ import annotations

import asyncio
import os
import pickle
from concurrent.futures.process import BrokenProcessPool

import pytest

from app.api.compute import ComputePool
from app.services.errors import InvalidInput, PayloadTooLarge
from app.services.missions import parse_for_storage


def test_a_service_error_crosses_a_process_boundary_as_itself() -> None:
    err = PayloadTooLarge("too many items", location=("m.plan", "mission.items"),
                          details=[{"message": "x", "location": ["m.plan"]}])  # fmt: skip
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is PayloadTooLarge and back.status_code == 413
    assert back.to_dict() == err.to_dict()


def _die() -> None:
    os._exit(1)


def test_a_worker_parses_and_a_dead_worker_is_replaced() -> None:
    pool = ComputePool(1)

    async def main() -> None:
        raw = b'{"fileType": "Plan", "mission": {"items": []}}'
        with pytest.raises(InvalidInput) as refused:
            await pool.run(parse_for_storage, raw, filename="empty.plan")
        assert refused.value.location[0] == "empty.plan"  # located, from the worker
        worker = await pool.run(os.getpid)
        assert worker != os.getpid()
        with pytest.raises(BrokenProcessPool):
            await pool.run(_die)
        assert await pool.run(os.getpid) not in (worker, os.getpid())  # a new worker

    try:
        asyncio.run(main())
    finally:
        pool.shutdown()


def test_no_workers_computes_in_a_thread_of_this_process() -> None:
    pool = ComputePool(0)
    assert asyncio.run(pool.run(os.getpid)) == os.getpid()
