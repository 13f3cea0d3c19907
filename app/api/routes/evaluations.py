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


SUMMARY_KEYS = (
    "mission", "vehicle", "soc0", "soc0_source", "soc_final", "soc_min", "mean_power_w",
    "flight_time_margin_eq39_s", "extra_hover_time_s", "warnings", "wind_mps", "payload_kg",
)  # fmt: skip
"""Report keys a list item keeps beside :class:`EvaluationOut`'s own (``view=summary``):
what a history table shows; the legs, segments and waypoints stay with the evaluation."""

View = Literal["summary", "full"]
ViewDep = Annotated[
    View,
    Query(description="summary: the verdict and its figures (default); full: whole reports"),
]


def evaluation_item(row: EvaluationRow, view: View) -> EvaluationOut:
    """A list item: the summary (1000 full reports were 11.6 MB), or the whole report."""
    if view == "full":
        return evaluation_out(row)
    report = row.report
    declared = {k: report.get(k) for k in EvaluationOut.model_fields if k in report}
    extra = {k: report[k] for k in SUMMARY_KEYS if k in report}
    return EvaluationOut(
        **{
            **declared,
            **extra,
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
        offset=q.offset, before=q.before,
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
