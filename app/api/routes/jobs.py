"""``/api/jobs``: fitting and training jobs: state, progress, result or error; cancel."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query, Request, Response

from app.api.deps import ListDep, RunnerDep, SessionDep, WriteSessionDep, paged
from app.api.errors import CONFLICT, NOT_FOUND
from app.api.schemas import JobOut
from app.db import repositories as repo

router = APIRouter(prefix="/api/jobs", tags=["jobs"])

JobId = Annotated[str, Path(min_length=1, max_length=64)]
State = Literal["queued", "running", "succeeded", "failed", "cancelled"]


@router.get("", response_model=list[JobOut])
def list_jobs(
    session: SessionDep,
    q: ListDep,
    request: Request,
    response: Response,
    state: Annotated[State | None, Query()] = None,
) -> list[JobOut]:
    """Newest first; ``before`` does not apply (job ids are random): page with ``offset``."""
    listing = repo.list_jobs(session, state=state, limit=q.limit, offset=q.offset)
    return [JobOut.model_validate(j) for j in paged(listing, q, request, response)]


@router.get("/{job_id}", response_model=JobOut, responses=NOT_FOUND)
def get_job(job_id: JobId, session: WriteSessionDep, runner: RunnerDep) -> JobOut:
    job = repo.get_job(session, job_id=job_id)
    runner.reconcile(session, job)
    session.commit()
    return JobOut.model_validate(job)


@router.post("/{job_id}/cancel", response_model=JobOut, responses={**NOT_FOUND, **CONFLICT})
def cancel_job(job_id: JobId, session: SessionDep, runner: RunnerDep) -> JobOut:
    """A queued job is cancelled at once; a running one stops at its next progress step."""
    job = repo.request_cancel(session, job_id=job_id)
    session.commit()
    runner.cancel(job.id)
    return JobOut.model_validate(job)
