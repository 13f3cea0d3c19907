"""Pieces the resource routers share."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fastapi import Response
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.api.schemas import JobOut
from app.api.settings import Settings
from app.db import repositories as repo
from app.jobs.runner import JobRunner

JSON_DOCUMENT = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": {"type": "object", "additionalProperties": True},
            }
        },
    }
}


def document_body(description: str) -> dict[str, Any]:
    """``openapi_extra`` for a route that reads a profile document from the raw body."""
    body = {**JSON_DOCUMENT["requestBody"], "description": description}
    return {"requestBody": body}


async def queue_job(
    session: Session,
    runner: JobRunner,
    settings: Settings,
    response: Response,
    *,
    kind: str,
    params: dict[str, Any],
    files: Sequence[tuple[str, str, bytes]],
    check: Callable[[str, bytes], object],
) -> JobOut:
    """Store a job and hand it to the runner, off the event loop (which also runs the live
    sessions). ``check(filename, data)`` reads every file first, so that a bad one is a 422
    and no job is stored; the queue's bound is :data:`Settings.max_pending_jobs` (429)."""

    def store() -> Any:
        for _role, fname, data in files:
            check(fname, data)
        job = repo.create_job(
            session, kind=kind, params=params, files=files, backend=runner.backend,
            max_unfinished=settings.max_pending_jobs,
        )  # fmt: skip
        session.commit()
        return job

    job = await run_in_threadpool(store)
    runner.submit(job.id)
    response.headers["Location"] = f"/api/jobs/{job.id}"
    return JobOut.model_validate(job)
