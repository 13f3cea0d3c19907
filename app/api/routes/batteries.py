"""``/api/batteries``: battery models (CRUD) and ``POST /api/batteries/fit`` (a job)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Request, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from app.api.deps import ListDep, PathId, RunnerDep, SessionDep, SettingsDep, paged
from app.api.errors import CONFLICT, NOT_FOUND, QUEUE_FULL
from app.api.routes.common import document_body, queue_job
from app.api.schemas import BatteryDetail, BatteryOut, JobOut
from app.api.uploads import read_json_body, read_upload
from app.db import repositories as repo
from app.jobs.tasks import FIT_BATTERY
from app.services.batteries import read_test
from app.services.documents import parse_battery

router = APIRouter(prefix="/api/batteries", tags=["batteries"])

BATTERY_DOCUMENT = document_body(
    "a battery document, as `flightmargin fit-battery --json` writes it "
    "(kind flightmargin.battery/1)"
)


@router.get("", response_model=list[BatteryOut])
def list_batteries(
    session: SessionDep, q: ListDep, request: Request, response: Response
) -> list[BatteryOut]:
    listing = repo.list_batteries(session, limit=q.limit, offset=q.offset, before=q.before)
    return [BatteryOut.model_validate(r) for r in paged(listing, q, request, response)]


@router.post(
    "",
    response_model=BatteryDetail,
    status_code=status.HTTP_201_CREATED,
    openapi_extra=BATTERY_DOCUMENT,
)
async def create_battery(
    request: Request, session: SessionDep, settings: SettingsDep
) -> BatteryDetail:
    data = await read_json_body(request, limit=settings.upload_limit_bytes, source="body")

    def store() -> BatteryDetail:  # off the event loop, which also runs the live sessions
        battery = parse_battery(data, source="body")
        row = repo.create_battery(session, battery=battery, source="uploaded document")
        session.commit()
        return BatteryDetail.model_validate(row)

    return await run_in_threadpool(store)


@router.post(
    "/fit",
    response_model=JobOut,
    status_code=status.HTTP_202_ACCEPTED,
    responses=QUEUE_FULL,
    summary="Fit a battery model to a pulse-discharge (HPPC) test, as a job",
)
async def fit_battery(
    response: Response,
    session: SessionDep,
    settings: SettingsDep,
    runner: RunnerDep,
    file: Annotated[UploadFile, File(description="cycler CSV of the pulse-discharge test")],
    validation: Annotated[
        UploadFile | None, File(description="optional discharge test to validate on")
    ] = None,
    name: Annotated[str | None, Form(max_length=200)] = None,
    rules: Annotated[int, Form(ge=2, le=20, description="rules of each fuzzy OCV model")] = 8,
    cells_series: Annotated[int, Form(ge=1, le=400, description="pack: cells in series")] = 1,
    cells_parallel: Annotated[int, Form(ge=1, le=1000, description="cells in parallel")] = 1,
) -> JobOut:
    limit = settings.upload_limit_bytes
    files = [("hppc", *await read_upload(file, default_name="hppc.csv", limit=limit))]
    if validation is not None:
        files.append(
            (
                "validation",
                *await read_upload(validation, default_name="validation.csv", limit=limit),
            )
        )

    params = {
        "name": name, "n_rules": rules, "cells_series": cells_series,
        "cells_parallel": cells_parallel,
    }  # fmt: skip
    return await queue_job(
        session, runner, settings, response, kind=FIT_BATTERY, params=params, files=files,
        check=lambda fname, data: read_test(data, source=fname),
    )  # fmt: skip


@router.get("/{battery_id}", response_model=BatteryDetail, responses=NOT_FOUND)
def get_battery(battery_id: PathId, session: SessionDep) -> BatteryDetail:
    return BatteryDetail.model_validate(repo.get_battery(session, battery_id=battery_id))


@router.put(
    "/{battery_id}",
    response_model=BatteryDetail,
    responses={**NOT_FOUND, **CONFLICT},
    openapi_extra=BATTERY_DOCUMENT,
)
async def replace_battery(
    battery_id: PathId, request: Request, session: SessionDep, settings: SettingsDep
) -> BatteryDetail:
    data = await read_json_body(request, limit=settings.upload_limit_bytes, source="body")

    def store() -> BatteryDetail:
        battery = parse_battery(data, source="body")
        row = repo.replace_battery(session, battery_id=battery_id, battery=battery)
        session.commit()
        return BatteryDetail.model_validate(row)

    return await run_in_threadpool(store)


@router.delete(
    "/{battery_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={**NOT_FOUND, **CONFLICT},
)
def delete_battery(battery_id: PathId, session: SessionDep) -> Response:
    repo.delete_battery(session, battery_id=battery_id)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
