"""Where jobs run: an embedded process pool (default) or RQ workers on Redis.

Both run :func:`app.jobs.tasks.run_job` and keep all state in the database's ``jobs``
table, so the API does not care which one it has.

* :class:`EmbeddedRunner` (no ``REDIS_URL``): a ``ProcessPoolExecutor`` of
  ``FLIGHTMARGIN_JOB_WORKERS`` (default 2) spawned processes. Fitting and training are
  CPU-bound, synchronous numpy/scipy code that holds the GIL for seconds: in the event
  loop or a thread it would stall every request, in a process it does not.
* :class:`RqRunner` (``REDIS_URL`` set): RQ queues on Redis, run by
  ``flightmargin worker`` processes on any machine that reaches the database. RQ was
  chosen because the work is exactly what it is built for: plain synchronous functions
  (no asyncio needed, unlike arq), a fork per job so that a crash or a leak in one
  training cannot take down the worker or another job, few moving parts (no result
  backend or broker configuration, unlike Celery), and it is mature and already
  maintained in Debian and PyPI.

On start-up the server marks jobs that can no longer finish as failed, with the reason
(:meth:`JobRunner.recover`): with the embedded pool every job that was queued or running
died with the previous server process; with RQ only those that RQ no longer knows of or
reports as failed.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Protocol

from sqlalchemy.orm import Session, sessionmaker

from app.db import repositories as repo
from app.db.models import JobRow
from app.jobs.tasks import run_job

log = logging.getLogger(__name__)

RESTART_REASON = (
    "the server stopped before this job finished (it was {state}); nothing was stored; "
    "submit it again"
)
JOB_TIMEOUT_S = 6 * 3600


class JobRunner(Protocol):
    backend: str

    def submit(self, job_id: str) -> None: ...

    def cancel(self, job_id: str) -> None: ...

    def recover(self, sessions: sessionmaker[Session]) -> int: ...

    def reconcile(self, session: Session, job: JobRow) -> None: ...

    def shutdown(self) -> None: ...


PARENT_POLL_S = 0.5


def exit_with_parent(parent_pid: int) -> None:
    """Pool initializer: a worker ends as soon as the server that spawned it is gone.

    A SIGKILLed server left its workers running; the restarted server marked their jobs
    failed ("submit it again") while the orphans finished them and flipped them to
    succeeded. A daemon thread watches the parent pid (``PR_SET_PDEATHSIG`` would follow
    the spawning *thread*, a short-lived one of the server's thread pool)."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)  # nothing of the job is committed after this: it stays as recovery says

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def spawn_pool(workers: int, *, warm: Callable[[], None] | None = None) -> ProcessPoolExecutor:
    """A pool of ``spawn``ed worker processes that end with this process (:func:`exit_with_parent`).

    Spawn, not fork: the server process has threads (uvicorn's, the pools' own). ``warm``
    runs once in each worker after it starts (imports a request needs, say).
    """
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_start_worker,
        initargs=(os.getpid(), warm),
    )


def _start_worker(parent_pid: int, warm: Callable[[], None] | None) -> None:
    exit_with_parent(parent_pid)
    if warm is not None:
        warm()


class EmbeddedRunner:
    """A local pool of worker processes; no broker."""

    backend = "embedded"

    def __init__(self, database_url: str, *, workers: int = 2) -> None:
        self.database_url = database_url
        self.workers = workers
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None
        self._sessions: sessionmaker[Session] | None = None

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = spawn_pool(self.workers)
            return self._pool

    def submit(self, job_id: str) -> None:
        future = self._executor().submit(run_job, job_id, self.database_url)
        future.add_done_callback(lambda f: self._done(job_id, f))

    def _done(self, job_id: str, future: Future[str]) -> None:
        exc = future.exception() if not future.cancelled() else None
        if exc is None:
            return
        # the worker process died (killed, out of memory): the job cannot say so itself
        log.error("job %s: worker process failed: %r", job_id, exc)
        with self._lock:
            broken, self._pool = self._pool, None
        if broken is not None:
            broken.shutdown(wait=False, cancel_futures=False)
        if self._sessions is not None:
            with self._sessions() as session, session.begin():
                repo.fail_unfinished_jobs(
                    session,
                    reason=f"the worker process running it died ({type(exc).__name__})",
                    job_ids=[job_id],
                )

    def cancel(self, job_id: str) -> None:
        """Nothing to do here: the job sees ``cancel_requested`` at its next step."""

    def recover(self, sessions: sessionmaker[Session]) -> int:
        self._sessions = sessions
        with sessions() as session, session.begin():
            n = 0
            for state in repo.JOB_UNFINISHED:
                ids = [j.id for j in repo.list_jobs(session, state=state, limit=10_000).rows]
                if ids:
                    n += repo.fail_unfinished_jobs(
                        session, reason=RESTART_REASON.format(state=state), job_ids=ids
                    )
            return n

    def reconcile(self, session: Session, job: JobRow) -> None:
        """Nothing to do: a dead pool process is reported by :meth:`_done`."""

    def shutdown(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


class RqRunner:
    """Jobs on an RQ queue in Redis, for ``flightmargin worker`` processes."""

    backend = "rq"

    def __init__(self, database_url: str, *, redis_url: str, queue: str = "flightmargin") -> None:
        from redis import Redis
        from rq import Queue

        self.database_url = database_url
        self.redis = Redis.from_url(redis_url)
        self.queue = Queue(queue, connection=self.redis)

    def submit(self, job_id: str) -> None:
        self.queue.enqueue(
            run_job,
            job_id,
            self.database_url,
            job_id=job_id,
            job_timeout=JOB_TIMEOUT_S,
            result_ttl=3600,
            failure_ttl=7 * 86400,
        )

    def _rq_status(self, job_id: str) -> str | None:
        from rq.exceptions import NoSuchJobError
        from rq.job import Job

        try:
            status = Job.fetch(job_id, connection=self.redis).get_status(refresh=True)
        except NoSuchJobError:
            return None
        return None if status is None else str(getattr(status, "value", status))

    def cancel(self, job_id: str) -> None:
        from rq.exceptions import InvalidJobOperation, NoSuchJobError
        from rq.job import Job

        try:
            Job.fetch(job_id, connection=self.redis).cancel()
        except (NoSuchJobError, InvalidJobOperation):
            pass  # already running or gone: run_job sees cancel_requested

    def _lost(self, job: JobRow) -> str | None:
        """Why an unfinished job will never finish, or None if RQ still has it going."""
        if job.backend != self.backend:
            return RESTART_REASON.format(state=job.state)
        status = self._rq_status(job.id)
        if status is None:
            return f"the job queue no longer knows this job (it was {job.state}); submit it again"
        if status in ("failed", "stopped", "canceled"):
            return f"the worker running it stopped ({status}); see the worker's log"
        return None

    def recover(self, sessions: sessionmaker[Session]) -> int:
        n = 0
        with sessions() as session, session.begin():
            for state in repo.JOB_UNFINISHED:
                for job in repo.list_jobs(session, state=state, limit=10_000).rows:
                    reason = self._lost(job)
                    if reason is not None:
                        n += repo.fail_unfinished_jobs(session, reason=reason, job_ids=[job.id])
        return n

    def reconcile(self, session: Session, job: JobRow) -> None:
        """A work horse killed hard (OOM) cannot report; RQ can, so ask it on read."""
        if job.state in repo.JOB_UNFINISHED and job.backend == self.backend:
            reason = self._lost(job)
            if reason is not None:
                repo.fail_unfinished_jobs(session, reason=reason, job_ids=[job.id])
                session.refresh(job)

    def shutdown(self) -> None:
        self.redis.close()


def make_runner(database_url: str, *, redis_url: str | None, workers: int, queue: str) -> JobRunner:
    if redis_url:
        return RqRunner(database_url, redis_url=redis_url, queue=queue)
    return EmbeddedRunner(database_url, workers=workers)
