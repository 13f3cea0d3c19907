"""Recorded flights as evidence: the record CSV export, the flight report (predicted against
flown), a vehicle's calibration across its flights, and logs uploaded as history flights.

* ``GET /api/flights/{id}/record.csv``: the flight as a record CSV that
  ``flightmargin replay`` and ``monitor --replay`` read (:mod:`app.services.flights`).
* ``GET /api/flights/{id}/report``: the pre-flight prediction, the live estimates, what
  was flown, and the one against the other.
* ``GET /api/vehicles/{id}/calibration``: per flight the error of the pre-flight
  prediction; the share inside the band; which side it errs on.
* ``POST /api/vehicles/{id}/history``: a flight log (PX4 .ulg, ArduPilot, record CSV, DJI
  M100 CSV) stored as a flight of the vehicle, with the route it flew as a mission and
  the pre-flight evaluation of that route.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from app.api.deps import PathId, SessionDep, SettingsDep
from app.api.errors import NOT_FOUND
from app.api.uploads import read_upload
from app.db import flights as flight_db
from app.db import repositories as repo
from app.logs.csv_record import record_csv_text
from app.services.flights import calibration, history_from_log

router = APIRouter(tags=["flights"])


@router.get(
    "/api/flights/{flight_id}/record.csv",
    responses={
        **NOT_FOUND,
        200: {"content": {"text/csv": {}}, "description": "the flight as a record CSV"},
    },
    response_class=Response,
)
def flight_record_csv(flight_id: PathId, session: SessionDep) -> Response:
    """The recorded flight as a record CSV (metadata comments: PX4 numbering, SoC_0, the
    mission flown), for ``flightmargin replay`` and ``monitor --replay``."""
    export = flight_db.export_flight(session, flight_id=flight_id)
    text = record_csv_text(export.record, with_metadata=True, exact=True)
    return Response(
        content=text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="flight-{flight_id}.csv"'},
    )


@router.get("/api/flights/{flight_id}/report", responses=NOT_FOUND)
def flight_report(flight_id: PathId, session: SessionDep) -> dict[str, Any]:
    """Predicted against flown: E_R, time and t_m with their bands before take-off, the
    live estimates over time, and the energy, time and margin left at landing."""
    return flight_db.report(session, flight_id=flight_id)


@router.get("/api/vehicles/{vehicle_id}/calibration", responses=NOT_FOUND)
def vehicle_calibration(vehicle_id: PathId, session: SessionDep) -> dict[str, Any]:
    """The pre-flight prediction against what was flown, over the vehicle's flights."""
    row = repo.get_vehicle(session, vehicle_id=vehicle_id)
    ids = flight_db.vehicle_flight_ids(session, vehicle_id=vehicle_id)
    return calibration(row.name, flight_db.history_rows(session, ids))


@router.post(
    "/api/vehicles/{vehicle_id}/history",
    status_code=status.HTTP_201_CREATED,
    responses=NOT_FOUND,
    summary="A flight log stored as a history flight of the vehicle, with its pre-flight check",
)
async def upload_history_flight(
    vehicle_id: PathId,
    session: SessionDep,
    settings: SettingsDep,
    file: Annotated[
        UploadFile,
        File(description="a flight log: PX4 .ulg, ArduPilot .bin/.log, record CSV, DJI M100 CSV"),
    ],
    payload_kg: Annotated[
        float | None,
        Form(
            ge=0,
            le=1000,
            allow_inf_nan=False,
            description="payload carried, kg (default: "
            "what the log says, e.g. the M100's parameters.csv)",
        ),
    ] = None,
    speed_mps: Annotated[
        float | None,
        Form(gt=0, le=100, allow_inf_nan=False, description="programmed ground speed, m/s"),
    ] = None,
    flown_at: Annotated[
        datetime | None,
        Form(description="when it was flown (ISO 8601; default what the log says, else now)"),
    ] = None,
) -> dict[str, Any]:
    filename, content = await read_upload(
        file, default_name="flight-log", limit=settings.upload_limit_bytes
    )

    def store() -> dict[str, Any]:  # off the event loop, which also runs the live sessions
        row = repo.get_vehicle(session, vehicle_id=vehicle_id)
        vehicle = repo.vehicle_profile(row)
        document = repo.vehicle_document(row)
        name = row.name
        session.commit()  # no read transaction held through the computation (SQLite)
        hist = history_from_log(
            vehicle, filename, content, payload_kg=payload_kg, speed_mps=speed_mps
        )
        when = hist.started_at if flown_at is None else flown_at
        if when is not None and when.tzinfo is None:
            when = when.replace(tzinfo=UTC)
        mission_row = repo.create_mission(
            session, filename=hist.plan.filename, content=hist.plan.plan_bytes,
            record=repo.MissionRecord.of(hist.plan.mission), name=f"route of {filename}",
        )  # fmt: skip
        ev = repo.create_evaluation(
            session, mission_id=mission_row.id, vehicle_id=vehicle_id,
            soc0=hist.report.soc0, rested_voltage_v=hist.rested_voltage_v, extra_hover_s=0.0,
            report=hist.report.to_json(), vehicle_document=document,
        )  # fmt: skip
        flight = flight_db.create_history_flight(
            session, vehicle_id=vehicle_id, vehicle_name=name, source=f"log {filename}",
            record=hist.record, soc0=hist.report.soc0, mission=hist.plan.mission,
            evaluation_id=ev.id, started_at=when,
        )  # fmt: skip
        session.commit()
        out = flight_db.report(session, flight_id=flight.id, with_live=False)
        out["mission_id"] = mission_row.id
        out["payload_kg"] = hist.payload_kg
        return out

    return await run_in_threadpool(store)
