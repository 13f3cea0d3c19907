"""Evaluations: the go/no-go of a mission on a vehicle, stored as it was given.

``POST /api/missions/{id}/evaluations`` (in :mod:`app.api.routes.missions`) makes one;
here they are read back, listed per mission or vehicle, and deleted.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response, status

from app.api.deps import MAX_ID, ListDep, PathId, SessionDep, paged
from app.api.errors import NOT_FOUND
from app.api.schemas import EvaluationOut
from app.db import repositories as repo
from app.db.models import EvaluationRow

router = APIRouter(prefix="/api/evaluations", tags=["evaluations"])


def evaluation_out(row: EvaluationRow) -> EvaluationOut:
    """The stored ``evaluate --json`` report with the evaluation's own id beside it."""
    return EvaluationOut(
        **{
            **row.report,
            "id": row.id,
            "mission_id": row.mission_id,
            "vehicle_id": row.vehicle_id,
            "created_at": row.created_at,
        }
    )


View = Literal["summary", "full"]
ViewDep = Annotated[
    View,
    Query(description="summary: the verdict and its figures (default); full: whole reports"),
]


def evaluation_item(row: EvaluationRow, view: View) -> EvaluationOut:
    """A list item: the summary (1000 full reports were 11.6 MB), or the whole report.

    The summary is the row's ``summary`` column (``repo.EVALUATION_SUMMARY_KEYS`` of the
    report): a summary list never loads a report.
    """
    if view == "full":
        return evaluation_out(row)
    summary = row.summary if row.summary is not None else repo.evaluation_summary(row.report)
    return EvaluationOut(
        **{
            **summary,
            "id": row.id,
            "mission_id": row.mission_id,
            "vehicle_id": row.vehicle_id,
            "created_at": row.created_at,
        }
    )


@router.get("", response_model=list[EvaluationOut])
def list_evaluations(
    session: SessionDep,
    q: ListDep,
    request: Request,
    response: Response,
    view: ViewDep = "summary",
    mission_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    vehicle_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
) -> list[EvaluationOut]:
    """Newest first, as summaries unless ``view=full``; ``X-Total-Count`` and a ``Link``
    to the next page in the headers."""
    listing = repo.list_evaluations(
        session, mission_id=mission_id, vehicle_id=vehicle_id, limit=q.limit,
        offset=q.offset, before=q.before, whole=view == "full",
    )  # fmt: skip
    return [evaluation_item(r, view) for r in paged(listing, q, request, response)]


@router.get("/{evaluation_id}", response_model=EvaluationOut, responses=NOT_FOUND)
def get_evaluation(evaluation_id: PathId, session: SessionDep) -> EvaluationOut:
    return evaluation_out(repo.get_evaluation(session, evaluation_id=evaluation_id))


@router.delete("/{evaluation_id}", status_code=status.HTTP_204_NO_CONTENT, responses=NOT_FOUND)
def delete_evaluation(evaluation_id: PathId, session: SessionDep) -> Response:
    repo.delete_evaluation(session, evaluation_id=evaluation_id)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
