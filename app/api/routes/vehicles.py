"""``/api/vehicles``: vehicles (CRUD), composing and rescaling as ``make-vehicle`` does,
importing a profile file, and the evaluations made with a vehicle."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response, status
from starlette.concurrency import run_in_threadpool

from app.api.deps import ListDep, PathId, SessionDep, SettingsDep, paged
from app.api.errors import CONFLICT, NOT_FOUND
from app.api.routes.common import document_body
from app.api.routes.evaluations import ViewDep, evaluation_item
from app.api.schemas import (
    ComposedOut,
    EvaluationOut,
    VehicleCompose,
    VehicleCreate,
    VehicleDetail,
    VehicleOut,
    VehicleUpdate,
)
from app.api.uploads import read_json_body
from app.db import repositories as repo
from app.db.models import VehicleRow
from app.services.documents import dump_battery, parse_vehicle
from app.services.errors import InvalidInput
from app.services.vehicles import compose_vehicle

router = APIRouter(prefix="/api/vehicles", tags=["vehicles"])


def detail(row: VehicleRow) -> VehicleDetail:
    out = VehicleOut.model_validate(row).model_dump()
    return VehicleDetail(**out, profile=repo.vehicle_document(row))


@router.get("", response_model=list[VehicleOut])
def list_vehicles(
    session: SessionDep, q: ListDep, request: Request, response: Response
) -> list[VehicleOut]:
    listing = repo.list_vehicles(session, limit=q.limit, offset=q.offset, before=q.before)
    return [VehicleOut.model_validate(r) for r in paged(listing, q, request, response)]


@router.post(
    "",
    response_model=VehicleDetail,
    status_code=status.HTTP_201_CREATED,
    responses=CONFLICT,
)
def create_vehicle(body: VehicleCreate, session: SessionDep) -> VehicleDetail:
    fields = repo.VehicleFields(
        name=body.name,
        margin=body.margin.model_dump(),
        navigation=body.navigation.values(),
        mass_kg=body.mass_kg,
        rotors=body.rotors,
        mavlink_url=body.mavlink_url,
        thrust_voltage_alpha=body.thrust_voltage_alpha,
        description=body.description,
        flight_model=body.flight_model,
    )
    row = repo.create_vehicle(
        session, fields=fields, battery_id=body.battery_id, power_model_id=body.power_model_id
    )
    session.commit()
    return detail(row)


@router.post(
    "/import",
    response_model=VehicleDetail,
    status_code=status.HTTP_201_CREATED,
    responses=CONFLICT,
    openapi_extra=document_body(
        "a whole vehicle profile, as `flightmargin make-vehicle --out` writes it: its "
        "battery and power model are stored too"
    ),
)
async def import_vehicle(
    request: Request, session: SessionDep, settings: SettingsDep
) -> VehicleDetail:
    data = await read_json_body(request, limit=settings.upload_limit_bytes, source="body")

    def store() -> VehicleDetail:  # off the event loop, which also runs the live sessions
        profile = parse_vehicle(data, source="body")
        source = f"imported with vehicle {profile.name!r}"
        battery = repo.create_battery(session, battery=profile.battery, source=source)
        model = repo.create_power_model(
            session, name=profile.name, model=profile.power_model, source=source
        )
        row = repo.create_vehicle(
            session,
            fields=repo.VehicleFields.from_profile(profile, mavlink_url=None),
            battery_id=battery.id,
            power_model_id=model.id,
        )
        session.commit()
        return detail(row)

    return await run_in_threadpool(store)


@router.post(
    "/compose",
    response_model=ComposedOut,
    status_code=status.HTTP_201_CREATED,
    responses=CONFLICT,
    summary="Compose or rescale a vehicle, as flightmargin make-vehicle does",
)
def compose(body: VehicleCompose, session: SessionDep) -> ComposedOut:
    base_row = repo.referenced(
        lambda: repo.get_vehicle(session, vehicle_id=body.base_vehicle_id),
        field="base_vehicle_id",
    )
    battery_row = None
    if body.battery_id is not None:
        battery_id = body.battery_id
        battery_row = repo.referenced(
            lambda: repo.get_battery(session, battery_id=battery_id), field="battery_id"
        )
    model_row = None
    if body.power_model_id is not None:
        model_id = body.power_model_id
        model_row = repo.referenced(
            lambda: repo.get_power_model(session, power_model_id=model_id),
            field="power_model_id",
        )
    try:
        composed = compose_vehicle(
            base=repo.vehicle_profile(base_row),
            battery=None if battery_row is None else repo.battery_from_row(battery_row),
            power_model=None if model_row is None else repo.power_model_from_row(model_row),
            cells_series=body.cells_series,
            cells_parallel=body.cells_parallel,
            capacity_ah=body.capacity_ah,
            delta_t_max=body.delta_t_max,
            v_b_s_v=body.v_b_s_v,
            soc_s=body.soc_s,
            cruise_speed_mps=body.cruise_speed_mps,
            mass_kg=body.mass_kg,
            name=body.name,
            battery_label=f"battery {body.battery_id}",
            power_model_label=f"power model {body.power_model_id}",
        )
    except ValueError as exc:
        # the core's own checks of the rescaled pack (e.g. a capacity so small that C_T
        # underflows): bad input, not a server error
        raise InvalidInput(str(exc), location=["body"]) from None
    profile = composed.vehicle
    source_battery = battery_row or base_row.battery
    created = dump_battery(profile.battery) != source_battery.document
    if created:
        # a rescaled pack (cells or capacity) is a battery of its own
        battery_id = repo.create_battery(
            session,
            battery=profile.battery,
            source=f"rescaled from battery {source_battery.id} for vehicle {body.name!r}",
        ).id
    else:
        battery_id = source_battery.id
    row = repo.create_vehicle(
        session,
        fields=repo.VehicleFields.from_profile(
            profile, mavlink_url=body.mavlink_url or base_row.mavlink_url
        ),
        battery_id=battery_id,
        power_model_id=model_row.id if model_row is not None else base_row.power_model_id,
    )
    session.commit()
    report: dict[str, Any] = composed.to_json()
    report.pop("vehicle", None)  # the stored vehicle is returned beside it
    return ComposedOut(
        vehicle=VehicleOut.model_validate(row), battery_created=created, composition=report
    )


@router.get("/{vehicle_id}", response_model=VehicleDetail, responses=NOT_FOUND)
def get_vehicle(vehicle_id: PathId, session: SessionDep) -> VehicleDetail:
    return detail(repo.get_vehicle(session, vehicle_id=vehicle_id))


@router.patch("/{vehicle_id}", response_model=VehicleDetail, responses={**NOT_FOUND, **CONFLICT})
def update_vehicle(vehicle_id: PathId, body: VehicleUpdate, session: SessionDep) -> VehicleDetail:
    row = repo.update_vehicle(session, vehicle_id=vehicle_id, changes=body.changes())
    session.commit()
    return detail(row)


@router.delete(
    "/{vehicle_id}", status_code=status.HTTP_204_NO_CONTENT, responses={**NOT_FOUND, **CONFLICT}
)
def delete_vehicle(vehicle_id: PathId, session: SessionDep) -> Response:
    repo.delete_vehicle(session, vehicle_id=vehicle_id)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{vehicle_id}/evaluations", response_model=list[EvaluationOut], responses=NOT_FOUND)
def list_vehicle_evaluations(
    vehicle_id: PathId,
    session: SessionDep,
    q: ListDep,
    request: Request,
    response: Response,
    view: ViewDep = "summary",
) -> list[EvaluationOut]:
    repo.get_vehicle(session, vehicle_id=vehicle_id)
    listing = repo.list_evaluations(
        session, vehicle_id=vehicle_id, limit=q.limit, offset=q.offset, before=q.before,
        whole=view == "full",
    )  # fmt: skip
    return [evaluation_item(r, view) for r in paged(listing, q, request, response)]
