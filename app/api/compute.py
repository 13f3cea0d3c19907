"""CPU-bound request work in worker processes, off the server's own interpreter.

The server process runs the event loop, the live vehicle sessions and every read. Parsing a
large mission or evaluating one holds the interpreter lock for as long as it computes (a
threadpool does not help): under a mixed load, ``/api/health`` took seconds while a 60 MB
upload was parsed beside five clients evaluating. :class:`ComputePool` sends that work to
``FLIGHTMARGIN_COMPUTE_WORKERS`` processes (spawned on first use, ended with the server,
see :func:`app.jobs.runner.spawn_pool`); with 0 workers it computes in the calling
thread, as before.

The functions sent are the services' own (picklable, top-level): what a worker computes is
exactly what the CLI computes. A :class:`~app.services.errors.ServiceError` raised in a
worker reaches the route as itself, with its location.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from functools import partial
from typing import Any, TypeVar

from starlette.concurrency import run_in_threadpool

from app.jobs.runner import spawn_pool

T = TypeVar("T")


class ComputePool:
    """``await pool.run(fn, *args, **kwargs)``: ``fn(*args, **kwargs)`` in a worker process."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = spawn_pool(self.workers, warm=_warm)
            return self._pool

    async def run(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        call = partial(fn, *args, **kwargs)
        if self.workers <= 0:
            return await run_in_threadpool(call)
        pool = self._executor()
        try:
            return await asyncio.get_running_loop().run_in_executor(pool, call)
        except BrokenProcessPool:
            # A worker died (killed, out of memory): the next request gets a new pool; this
            # one is answered as the server's failure it is (500), never as the input's.
            with self._lock:
                if self._pool is pool:
                    self._pool = None
            pool.shutdown(wait=False, cancel_futures=True)
            raise

    def shutdown(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _warm() -> None:
    # What every request needs, imported once per worker rather than at its first request.
    import app.services.evaluation
    import app.services.missions  # noqa: F401
