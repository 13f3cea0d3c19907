"""``/api/missions``: mission files (stored as uploaded and parsed) and their evaluations."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Request, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from app.api.deps import ComputeDep, ListDep, PathId, SessionDep, SettingsDep, paged
from app.api.errors import CONFLICT, NOT_FOUND
from app.api.routes.evaluations import ViewDep, evaluation_item, evaluation_out
from app.api.routes.packs import thresholds as pack_thresholds
from app.api.schemas import EvaluationCreate, EvaluationOut, MissionDetail, MissionOut
from app.api.uploads import read_upload
from app.core.vehicle import VehicleProfile
from app.db import packs as packs_db
from app.db import repositories as repo
from app.services.evaluation import evaluate_file
from app.services.missions import parse_for_storage
from app.services.packs import check_pack_fits, evaluate_file_on_pack
from app.services.plan_from_log import plan_from_log

router = APIRouter(prefix="/api/missions", tags=["missions"])


@router.get("", response_model=list[MissionOut])
def list_missions(
    session: SessionDep, q: ListDep, request: Request, response: Response
) -> list[MissionOut]:
    listing = repo.list_missions(session, limit=q.limit, offset=q.offset, before=q.before)
    return [MissionOut.model_validate(r) for r in paged(listing, q, request, response)]


@router.post("", response_model=MissionDetail, status_code=status.HTTP_201_CREATED)
async def upload_mission(
    session: SessionDep,
    settings: SettingsDep,
    compute: ComputeDep,
    file: Annotated[
        UploadFile,
        File(description="QGroundControl .plan, 'QGC WPL 110' .waypoints, or native JSON"),
    ],
    name: Annotated[str | None, Form(min_length=1, max_length=255)] = None,
) -> MissionDetail:
    filename, content = await read_upload(
        file, default_name="mission", limit=settings.upload_limit_bytes
    )
    # parsed in a worker process: the server's interpreter stays free for the live
    # sessions and the other requests (app.api.compute)
    record = await compute.run(parse_for_storage, content, filename=filename)

    def store() -> MissionDetail:  # off the event loop, which also runs the live sessions
        row = repo.create_mission(
            session, filename=filename, content=content, record=record, name=name
        )  # fmt: skip
        session.commit()
        return MissionDetail.model_validate(row)

    return await run_in_threadpool(store)


@router.post(
    "/from-log",
    response_model=MissionDetail,
    status_code=status.HTTP_201_CREATED,
    summary="A mission from a recorded flight: turning points, altitudes, speeds of its track",
)
async def mission_from_log(
    session: SessionDep,
    settings: SettingsDep,
    compute: ComputeDep,
    file: Annotated[
        UploadFile,
        File(description="a flight log: PX4 .ulg, ArduPilot .bin/.log, record CSV, DJI M100 CSV"),
    ],
    name: Annotated[str | None, Form(min_length=1, max_length=255)] = None,
    tolerance_m: Annotated[
        float, Form(gt=0, le=1000, allow_inf_nan=False, description="RDP tolerance, m")
    ] = 5.0,
    speed_mps: Annotated[
        float | None,
        Form(gt=0, le=100, allow_inf_nan=False, description="ground speed of every leg, m/s"),
    ] = None,
) -> MissionDetail:
    filename, content = await read_upload(
        file, default_name="flight-log", limit=settings.upload_limit_bytes
    )

    result = await compute.run(
        plan_from_log, filename, content, tolerance_m=tolerance_m, speed_mps=speed_mps
    )

    def store() -> MissionDetail:  # off the event loop, as upload_mission
        row = repo.create_mission(
            session, filename=result.filename, content=result.plan_bytes,
            record=repo.MissionRecord.of(result.mission), name=name,
        )  # fmt: skip
        session.commit()
        return MissionDetail.model_validate(row)

    return await run_in_threadpool(store)


@router.get("/{mission_id}", response_model=MissionDetail, responses=NOT_FOUND)
def get_mission(mission_id: PathId, session: SessionDep) -> MissionDetail:
    return MissionDetail.model_validate(repo.get_mission(session, mission_id=mission_id))


@router.get(
    "/{mission_id}/file",
    responses={
        **NOT_FOUND,
        200: {"content": {"application/octet-stream": {}}, "description": "as uploaded"},
    },
    response_class=Response,
)
def download_mission(mission_id: PathId, session: SessionDep) -> Response:
    row = repo.get_mission(session, mission_id=mission_id)
    safe = row.filename.replace('"', "")
    return Response(
        row.content,
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="{safe}"'},
    )


@router.delete(
    "/{mission_id}", status_code=status.HTTP_204_NO_CONTENT, responses={**NOT_FOUND, **CONFLICT}
)
def delete_mission(mission_id: PathId, session: SessionDep) -> Response:
    repo.delete_mission(session, mission_id=mission_id)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/{mission_id}/evaluations",
    response_model=EvaluationOut,
    status_code=status.HTTP_201_CREATED,
    responses=NOT_FOUND,
    summary="Go/no-go: is there enough battery for this mission on this vehicle?",
)
async def create_evaluation(
    mission_id: PathId,
    body: EvaluationCreate,
    session: SessionDep,
    settings: SettingsDep,
    compute: ComputeDep,
) -> EvaluationOut:
    pack_ref = body.pack_id if body.pack_id is not None else body.pack

    def read() -> tuple[bytes, str, int, int, dict[str, Any], VehicleProfile, dict[str, Any]]:
        mission_row = repo.get_mission(session, mission_id=mission_id)
        vehicle_row = repo.referenced(
            lambda: repo.get_vehicle(session, vehicle_id=body.vehicle_id), field="vehicle_id"
        )
        pack: dict[str, Any] = {}
        if pack_ref is not None:
            field = "pack_id" if body.pack_id is not None else "pack"
            pack_row = packs_db.find_pack(session, pack_ref, location=("body", field))
            pack_battery = packs_db.pack_battery(pack_row)
            check_pack_fits(pack_battery, vehicle_row.battery.cells_series, field=field)
            pack = {
                "state": packs_db.pack_state(session, pack_row, pack_thresholds(settings)),
                "pack_battery": pack_battery, "pack_id": pack_row.id, "pack_name": pack_row.name,
            }  # fmt: skip
        out = (
            mission_row.content, mission_row.filename, mission_row.id, vehicle_row.id,
            repo.vehicle_document(vehicle_row), repo.vehicle_profile(vehicle_row), pack,
        )  # fmt: skip
        # end the read transaction before the computation: on SQLite it holds the lock
        session.commit()
        return out

    content, filename, mission_key, vehicle_key, document, vehicle, pack = await run_in_threadpool(
        read
    )
    # the stored file is parsed again exactly as the CLI parses a file, and evaluated (on
    # the pack's estimate when one is named), in a worker process (app.api.compute)
    kwargs: dict[str, Any] = {
        "filename": filename, "soc0": body.soc0, "rested_voltage_v": body.rested_voltage_v,
        "extra_hover_s": body.extra_hover_s, "wind_mps": body.wind_mps,
        "payload_kg": body.payload_kg,
    }  # fmt: skip
    if pack:
        report = await compute.run(evaluate_file_on_pack, content, vehicle, **pack, **kwargs)
    else:
        report = await compute.run(evaluate_file, content, vehicle, **kwargs)

    def store() -> EvaluationOut:
        row = repo.create_evaluation(
            session, mission_id=mission_key, vehicle_id=vehicle_key,
            soc0=float(report["soc0"]), rested_voltage_v=body.rested_voltage_v,
            extra_hover_s=body.extra_hover_s, report=report, vehicle_document=document,
        )  # fmt: skip
        row.pack_id = pack["pack_id"] if pack else None
        session.commit()
        return evaluation_out(row)

    return await run_in_threadpool(store)


@router.get("/{mission_id}/evaluations", response_model=list[EvaluationOut], responses=NOT_FOUND)
def list_mission_evaluations(
    mission_id: PathId,
    session: SessionDep,
    q: ListDep,
    request: Request,
    response: Response,
    view: ViewDep = "summary",
) -> list[EvaluationOut]:
    repo.get_mission(session, mission_id=mission_id)
    listing = repo.list_evaluations(
        session, mission_id=mission_id, limit=q.limit, offset=q.offset, before=q.before,
        whole=view == "full",
    )  # fmt: skip
    return [evaluation_item(r, view) for r in paged(listing, q, request, response)]
