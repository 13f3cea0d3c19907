"""Evaluations: the go/no-go of a mission on a vehicle, stored as it was given.

``POST /api/missions/{id}/evaluations`` (in :mod:`app.api.routes.missions`) makes one;
here they are read back, listed per mission or vehicle, and deleted.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.api.deps import MAX_ID, PageDep, PathId, SessionDep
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


@router.get("", response_model=list[EvaluationOut])
def list_evaluations(
    session: SessionDep,
    page: PageDep,
    mission_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    vehicle_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
) -> list[EvaluationOut]:
    limit, offset = page
    rows = repo.list_evaluations(
        session, mission_id=mission_id, vehicle_id=vehicle_id, limit=limit, offset=offset
    )
    return [evaluation_out(r) for r in rows]


@router.get("/{evaluation_id}", response_model=EvaluationOut, responses=NOT_FOUND)
def get_evaluation(evaluation_id: PathId, session: SessionDep) -> EvaluationOut:
    return evaluation_out(repo.get_evaluation(session, evaluation_id=evaluation_id))


@router.delete("/{evaluation_id}", status_code=status.HTTP_204_NO_CONTENT, responses=NOT_FOUND)
def delete_evaluation(evaluation_id: PathId, session: SessionDep) -> Response:
    repo.delete_evaluation(session, evaluation_id=evaluation_id)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
