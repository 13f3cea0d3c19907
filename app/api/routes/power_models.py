"""``/api/power-models``: power models (CRUD) and ``POST /api/power-models/train`` (a job)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Query, Request, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from app.api.deps import ListDep, PathId, RunnerDep, SessionDep, SettingsDep, paged
from app.api.errors import CONFLICT, NOT_FOUND, QUEUE_FULL
from app.api.routes.common import document_body, queue_job
from app.api.schemas import JobOut, PowerModelDetail, PowerModelOut
from app.api.uploads import read_json_body, read_upload
from app.db import repositories as repo
from app.jobs.tasks import TRAIN_POWER, training_settings
from app.services.documents import parse_power_model
from app.services.errors import InvalidInput
from app.services.power_models import LogInput, load_log

router = APIRouter(prefix="/api/power-models", tags=["power models"])

MODEL_DOCUMENT = document_body(
    "a power model document, as `flightmargin train-power --out` writes it "
    "(kind flightmargin.power_model/1)"
)
MAX_LOGS = 50
Name = Annotated[str, Query(min_length=1, max_length=200, description="a name for the model")]


@router.get("", response_model=list[PowerModelOut])
def list_power_models(
    session: SessionDep, q: ListDep, request: Request, response: Response
) -> list[PowerModelOut]:
    listing = repo.list_power_models(session, limit=q.limit, offset=q.offset, before=q.before)
    return [PowerModelOut.model_validate(r) for r in paged(listing, q, request, response)]


@router.post(
    "",
    response_model=PowerModelDetail,
    status_code=status.HTTP_201_CREATED,
    openapi_extra=MODEL_DOCUMENT,
)
async def create_power_model(
    request: Request, session: SessionDep, settings: SettingsDep, name: Name = "uploaded"
) -> PowerModelDetail:
    data = await read_json_body(request, limit=settings.upload_limit_bytes, source="body")

    def store() -> PowerModelDetail:  # off the event loop, which also runs the live sessions
        model = parse_power_model(data, source="body")
        row = repo.create_power_model(session, name=name, model=model, source="uploaded document")
        session.commit()
        return PowerModelDetail.model_validate(row)

    return await run_in_threadpool(store)


@router.post(
    "/train",
    response_model=JobOut,
    status_code=status.HTTP_202_ACCEPTED,
    responses=QUEUE_FULL,
    summary="Train the fuzzy power model (Section 3.2.2) on flight logs, as a job",
)
async def train_power_model(
    response: Response,
    session: SessionDep,
    settings: SettingsDep,
    runner: RunnerDep,
    file: Annotated[
        list[UploadFile],
        File(description="one or more flight logs: PX4 .ulg, ArduPilot .bin/.log, record CSV"),
    ],
    validation: Annotated[
        list[UploadFile] | None, File(description="held-out validation logs (optional)")
    ] = None,
    name: Annotated[str, Form(min_length=1, max_length=200)] = "trained",
    particles: Annotated[int, Form(ge=2, le=200, description="PSO particles")] = 30,
    iterations: Annotated[int, Form(ge=1, le=1000, description="PSO iterations")] = 100,
    seed: Annotated[int, Form(ge=0, le=2**32 - 1)] = 0,
    maf_window: Annotated[
        int | None, Form(ge=1, le=100_000, description="moving-average window j, samples")
    ] = None,
    e_p_lead_s: Annotated[
        float | None, Form(ge=0, le=3600, allow_inf_nan=False, description="e_p lead, s")
    ] = None,
    workers: Annotated[int, Form(ge=1, le=8, description="processes inside the job")] = 1,
    mass_kg: Annotated[
        float | None,
        Form(
            gt=0,
            le=100_000,
            allow_inf_nan=False,
            description="take-off mass without payload, kg: the model takes the payload",
        ),
    ] = None,
    payload_kg: Annotated[
        float | None,
        Form(
            ge=0,
            le=1000,
            allow_inf_nan=False,
            description="payload of every uploaded log, kg (default: what each log says)",
        ),
    ] = None,
) -> JobOut:
    limit = settings.upload_limit_bytes
    uploads = [("log", f) for f in file] + [("validation", f) for f in validation or []]
    if len(uploads) > MAX_LOGS:
        raise InvalidInput(f"at most {MAX_LOGS} logs per training", location=["file"])
    files = []
    for k, (role, upload) in enumerate(uploads):
        files.append((role, *await read_upload(upload, default_name=f"log-{k}", limit=limit)))
    values = {
        "n_particles": particles,
        "n_iterations": iterations,
        "maf_window": maf_window,
        "e_p_lead_s": e_p_lead_s,
        "workers": workers,
    }
    training_settings(values)  # bounds checked now, not minutes later in the job

    def check(fname: str, data: bytes) -> None:
        record = load_log(LogInput(fname, data, payload_kg=payload_kg))
        if mass_kg is not None and record.metadata.get("payload_kg") is None:
            raise InvalidInput(
                "mass_kg is given but this log does not say its payload: give payload_kg",
                location=[fname],
            )

    params = {"name": name, "seed": seed, "settings": values, "mass_kg": mass_kg,
              "payload_kg": payload_kg}  # fmt: skip
    return await queue_job(
        session, runner, settings, response, kind=TRAIN_POWER, params=params, files=files,
        check=check,
    )  # fmt: skip


@router.get("/{power_model_id}", response_model=PowerModelDetail, responses=NOT_FOUND)
def get_power_model(power_model_id: PathId, session: SessionDep) -> PowerModelDetail:
    row = repo.get_power_model(session, power_model_id=power_model_id)
    return PowerModelDetail.model_validate(row)


@router.put(
    "/{power_model_id}",
    response_model=PowerModelDetail,
    responses={**NOT_FOUND, **CONFLICT},
    openapi_extra=MODEL_DOCUMENT,
)
async def replace_power_model(
    power_model_id: PathId,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    name: Annotated[str | None, Query(min_length=1, max_length=200)] = None,
) -> PowerModelDetail:
    data = await read_json_body(request, limit=settings.upload_limit_bytes, source="body")

    def store() -> PowerModelDetail:
        model = parse_power_model(data, source="body")
        row = repo.replace_power_model(
            session, power_model_id=power_model_id, name=name, model=model
        )
        session.commit()
        return PowerModelDetail.model_validate(row)

    return await run_in_threadpool(store)


@router.delete(
    "/{power_model_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={**NOT_FOUND, **CONFLICT},
)
def delete_power_model(power_model_id: PathId, session: SessionDep) -> Response:
    repo.delete_power_model(session, power_model_id=power_model_id)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
