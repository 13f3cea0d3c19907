"""What a job does, in whatever process runs it (embedded pool worker or RQ work horse).

:func:`run_job` is the one entry point of both backends: it takes only the job's id and
the database URL, reads the job's inputs from the database, runs the services' fitting or
training, writes its progress as it goes, and stores the result (the new battery or power
model and the job's report) in the same transaction that marks the job succeeded. So the
two backends run the very same code and give the same results; the database is the only
thing a worker and the API share.

Cancelling is cooperative: the progress callback (every PSO iteration, every stage of a
fit) looks at ``cancel_requested`` and stops the work there.
"""

from __future__ import annotations

import logging
import time
import traceback
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from app.db import repositories as repo
from app.db.engine import make_engine
from app.db.models import JobFileRow, JobRow
from app.services.errors import ServiceError

log = logging.getLogger(__name__)

FIT_BATTERY = "fit-battery"
TRAIN_POWER = "train-power"
KINDS = (FIT_BATTERY, TRAIN_POWER)

_ENGINES: dict[str, Engine] = {}
PROGRESS_INTERVAL_S = 0.25
# A training job's progress: logs read and paired, then the two subsystems' PSO iterations.
READING_LOGS, TRAINING_START, TRAINING_END = 0.02, 0.05, 0.95


class JobCancelled(Exception):
    """Raised inside the work when the job was asked to stop."""


def _engine(database_url: str) -> Engine:
    # one engine per worker process and URL (the pool workers are reused)
    if database_url not in _ENGINES:
        _ENGINES[database_url] = make_engine(database_url, pool=False)
    return _ENGINES[database_url]


class ProgressWriter:
    """Writes a job's progress to its row (at most every ``PROGRESS_INTERVAL_S``) and
    raises :class:`JobCancelled` once the job has been asked to stop."""

    def __init__(self, engine: Engine, job_id: str) -> None:
        self.engine = engine
        self.job_id = job_id
        self._last = 0.0

    def __call__(self, progress: dict[str, Any], *, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < PROGRESS_INTERVAL_S:
            return
        self._last = now
        with Session(self.engine) as session, session.begin():
            job = session.get(JobRow, self.job_id)
            if job is None or job.cancel_requested:
                raise JobCancelled
            job.progress = progress
        # the transaction commits on leaving the block

    def training_callback(self) -> Callable[..., None]:
        """The ``TrainingProgress`` callback of :func:`app.core.power_training`."""

        def callback(
            subsystem: int,
            iteration: int,
            n_iterations: int,
            best_cost: float,
            best_m_clusters: int,
            best_m: float,
        ) -> None:
            n = max(int(n_iterations), 1)
            self(
                {
                    "stage": "training",
                    "subsystem": int(subsystem),
                    "iteration": int(iteration),
                    "n_iterations": int(n_iterations),
                    "best_cost": float(best_cost),
                    "best_clusters": int(best_m_clusters),
                    "best_m": float(best_m),
                    # reading and pairing the logs is the first few per cent of the work
                    "fraction": min(
                        TRAINING_END,
                        TRAINING_START
                        + (TRAINING_END - TRAINING_START)
                        * ((int(subsystem) - 1) + iteration / n)
                        / 2,
                    ),
                },
                force=iteration >= n,
            )

        return callback


def run_job(job_id: str, database_url: str) -> str:
    """Run one job to its end; returns its final state. Never raises for a job's failure."""
    engine = _engine(database_url)
    with Session(engine) as session, session.begin():
        job = session.get(JobRow, job_id)
        if job is None:
            log.warning("job %s: not in the database %s", job_id, database_url)
            return "missing"
        if job.state != "queued" or job.cancel_requested:
            return job.state
        job.state = "running"
        job.started_at = datetime.now(UTC)
        job.progress = {"stage": "starting", "fraction": 0.0}
        kind = job.kind
        params = dict(job.params)
        files = [
            (f.role, f.filename, f.content)
            for f in session.scalars(
                select(JobFileRow).where(JobFileRow.job_id == job_id).order_by(JobFileRow.position)
            )
        ]
    progress = ProgressWriter(engine, job_id)
    try:
        if kind == FIT_BATTERY:
            store = _fit_battery(params, files, progress)
        elif kind == TRAIN_POWER:
            store = _train_power(params, files, progress)
        else:
            raise ServiceError(f"unknown job kind {kind!r}")
        progress({"stage": "storing", "fraction": 1.0}, force=True)
        with Session(engine) as session, session.begin():
            job = session.get(JobRow, job_id)
            if job is None:
                return "missing"
            if job.cancel_requested:
                raise JobCancelled
            if job.state != "running":
                # a restarted server failed it ("submit it again"): a job's state never lies,
                # so a job said to be failed stays failed and stores nothing
                log.warning("job %s: %s while it ran; its result is dropped", job_id, job.state)
                return str(job.state)
            job.result = store(session, job_id)
            job.state = "succeeded"
            job.progress = {**(job.progress or {}), "stage": "done", "fraction": 1.0}
            job.finished_at = datetime.now(UTC)
        return "succeeded"
    except JobCancelled:
        _finish(engine, job_id, "cancelled", "cancelled while running")
        return "cancelled"
    except ServiceError as exc:
        _finish(engine, job_id, "failed", str(exc))
        return "failed"
    except Exception as exc:
        # a bug: the client sees a generic message with the job id, the log the traceback
        log.error("job %s (%s) crashed:\n%s", job_id, kind, traceback.format_exc())
        _finish(
            engine,
            job_id,
            "failed",
            f"internal error ({type(exc).__name__}); see the server log for job {job_id}",
        )
        return "failed"


def _finish(engine: Engine, job_id: str, state: str, error: str) -> None:
    with Session(engine) as session, session.begin():
        job = session.get(JobRow, job_id)
        if job is not None and job.state not in repo.JOB_FINISHED:
            job.state = state
            job.error = error
            job.finished_at = datetime.now(UTC)


Store = Callable[[Session, str], dict[str, Any]]


def _fit_battery(
    params: dict[str, Any], files: list[tuple[str, str, bytes]], progress: ProgressWriter
) -> Store:
    from app.services.batteries import fit_battery

    hppc = next((f for f in files if f[0] == "hppc"), None)
    if hppc is None:
        raise ServiceError("the job has no pulse-test file")
    validation = next((f for f in files if f[0] == "validation"), None)
    progress({"stage": "identifying", "fraction": 0.1}, force=True)
    kwargs: dict[str, Any] = {k: v for k, v in params.items() if v is not None}
    fit = fit_battery(
        hppc[2],
        source=hppc[1],
        validation=None if validation is None else validation[2],
        validation_source=None if validation is None else validation[1],
        **kwargs,
    )
    progress({"stage": "identified", "fraction": 0.9}, force=True)

    def store(session: Session, job_id: str) -> dict[str, Any]:
        row = repo.create_battery(session, battery=fit.battery, source=f"fit job {job_id}")
        return {"battery_id": row.id, "fit": fit.to_json()}

    return store


def training_settings(values: dict[str, Any]) -> Any:
    """The core's ``TrainingSettings`` from a job's stored settings (checked by the
    services' bounds, so a bad value fails the request before a job exists)."""
    from app.core.power_training import TrainingSettings
    from app.services.power_models import check_settings

    settings = TrainingSettings(**{k: v for k, v in values.items() if v is not None})
    check_settings(settings)
    return settings


def _train_power(
    params: dict[str, Any], files: list[tuple[str, str, bytes]], progress: ProgressWriter
) -> Store:
    from app.services.power_models import LogInput, train_power

    name = str(params.get("name") or "trained")
    settings = training_settings(params.get("settings") or {})
    payload = params.get("payload_kg")
    logs = [LogInput(fname, data, payload_kg=payload) for role, fname, data in files
            if role == "log"]  # fmt: skip
    validation = [LogInput(fname, data, payload_kg=payload) for role, fname, data in files
                  if role == "validation"]  # fmt: skip
    progress({"stage": "reading logs", "fraction": READING_LOGS}, force=True)
    report = train_power(
        logs,
        settings=settings,
        seed=int(params.get("seed", 0)),
        validation_logs=validation,
        progress=progress.training_callback(),
        vehicle_mass_kg=params.get("mass_kg"),
    )

    def store(session: Session, job_id: str) -> dict[str, Any]:
        row = repo.create_power_model(
            session, name=name, model=report.model, source=f"training job {job_id}"
        )
        return {"power_model_id": row.id, "report": report.to_json()}

    return store
