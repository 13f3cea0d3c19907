"""Repositories: rows in, the core's dataclasses out (and back), through the services layer.

Every document goes through the services' validating loaders (``parse_battery`` & co.)
on its way out of the database, exactly as a file does on its way in from disk: a row
is never trusted more than an upload. Helpers take the session first and everything
else by keyword; errors are the services' domain errors (:class:`NotFound`,
:class:`Conflict`, :class:`InvalidInput`), which the API maps to 404/409/422.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Generic, TypeVar

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, defer

from app.core.battery.model import BatteryModel
from app.core.margin import MarginSettings
from app.core.mission.model import Mission
from app.core.mission.parse import mission_to_native
from app.core.power import PowerModel
from app.core.vehicle import NavigationLimits, VehicleProfile
from app.db.models import (
    BatteryRow,
    EvaluationRow,
    JobFileRow,
    JobRow,
    MissionRow,
    PowerModelRow,
    VehicleRow,
)
from app.services.documents import (
    dump_battery,
    dump_power_model,
    dump_vehicle,
    json_safe,
    parse_battery,
    parse_power_model,
    parse_vehicle,
)
from app.services.errors import Conflict, InvalidInput, NotFound, TooBusy

BUILTIN_VEHICLE = "paper-hexarotor"

RowT = TypeVar("RowT")

JOB_UNFINISHED = ("queued", "running")
JOB_FINISHED = ("succeeded", "failed", "cancelled")


def _get(session: Session, model: type[RowT], key: Any, what: str) -> RowT:
    row = session.get(model, key)
    if row is None:
        raise NotFound(f"no {what} with id {key}", location=[f"{what} {key}"])
    return row


def referenced(lookup: Callable[[], RowT], *, field: str) -> RowT:
    """A row a request body refers to: missing is bad input (422) at that field, not 404
    (404 is for a missing object in the path)."""
    try:
        return lookup()
    except NotFound as exc:
        raise InvalidInput(
            f"refers to a {exc.message.removeprefix('no ')}", location=["body", field]
        ) from None


def _page(stmt: Any, *, limit: int, offset: int) -> Any:
    return stmt.limit(limit).offset(offset)


@dataclass(frozen=True)
class Listing(Generic[RowT]):
    """A page of a list, newest first, and how many rows match the filters in all."""

    rows: Sequence[RowT]
    total: int


def _listing(
    session: Session, stmt: Any, id_col: Any, *, limit: int, offset: int, before: int | None
) -> Listing[Any]:
    """Newest first (highest id); ``before``: only ids below it (the cursor of the page
    after one ending at that id: stable while rows are added, unlike an offset)."""
    # Count the ids only: the filters' rows, not their columns (a subquery of whole rows
    # made SQLite read every report to count them).
    counted = stmt.with_only_columns(id_col).order_by(None).subquery()
    total = int(session.scalar(select(func.count()).select_from(counted)) or 0)
    if before is not None:
        stmt = stmt.where(id_col < before)
    rows = session.scalars(_page(stmt.order_by(id_col.desc()), limit=limit, offset=offset))
    return Listing(rows=rows.unique().all(), total=total)


def _builtin_guard(row: BatteryRow | PowerModelRow | VehicleRow, what: str) -> None:
    if row.builtin:
        raise Conflict(
            f"{row.name!r} is built in and cannot be changed or deleted; create a new one instead",
            location=[f"{what} {row.id}"],
        )


# --- batteries ----------------------------------------------------------------------------


def battery_from_row(row: BatteryRow) -> BatteryModel:
    return parse_battery(row.document, source=f"battery {row.id}")


def _fill_battery(row: BatteryRow, battery: BatteryModel) -> None:
    row.name = battery.name
    row.capacity_ah = float(battery.capacity_ah)
    row.nominal_voltage_v = float(battery.nominal_voltage_v)
    row.cells_series = int(battery.cells_series)
    row.cells_parallel = int(battery.cells_parallel)
    row.document = dump_battery(battery)


def create_battery(
    session: Session, *, battery: BatteryModel, source: str = "", builtin: bool = False
) -> BatteryRow:
    row = BatteryRow(source=source[:500], builtin=builtin)
    _fill_battery(row, battery)
    session.add(row)
    session.flush()
    return row


def get_battery(session: Session, *, battery_id: int) -> BatteryRow:
    return _get(session, BatteryRow, battery_id, "battery")


def list_batteries(
    session: Session, *, limit: int = 100, offset: int = 0, before: int | None = None
) -> Listing[BatteryRow]:
    return _listing(
        session, select(BatteryRow), BatteryRow.id, limit=limit, offset=offset, before=before
    )


def replace_battery(session: Session, *, battery_id: int, battery: BatteryModel) -> BatteryRow:
    row = get_battery(session, battery_id=battery_id)
    _builtin_guard(row, "battery")
    _fill_battery(row, battery)
    # every vehicle using it must still be a valid profile with the new pack
    for vehicle in session.scalars(select(VehicleRow).where(VehicleRow.battery_id == row.id)):
        vehicle_profile(vehicle)
    session.flush()
    return row


def delete_battery(session: Session, *, battery_id: int) -> None:
    row = get_battery(session, battery_id=battery_id)
    _builtin_guard(row, "battery")
    users = session.scalars(select(VehicleRow.name).where(VehicleRow.battery_id == row.id)).all()
    if users:
        raise Conflict(
            f"is used by vehicle(s) {', '.join(map(repr, users))}; "
            "delete them or give them another battery first",
            location=[f"battery {row.id}"],
        )
    session.delete(row)
    session.flush()


# --- power models -------------------------------------------------------------------------


def power_model_from_row(row: PowerModelRow) -> PowerModel:
    return parse_power_model(row.document, source=f"power model {row.id}")


def create_power_model(
    session: Session, *, name: str, model: PowerModel, source: str = "", builtin: bool = False
) -> PowerModelRow:
    row = PowerModelRow(
        name=name, document=dump_power_model(model), source=source[:500], builtin=builtin
    )
    session.add(row)
    session.flush()
    return row


def get_power_model(session: Session, *, power_model_id: int) -> PowerModelRow:
    return _get(session, PowerModelRow, power_model_id, "power model")


def list_power_models(
    session: Session, *, limit: int = 100, offset: int = 0, before: int | None = None
) -> Listing[PowerModelRow]:
    return _listing(
        session, select(PowerModelRow), PowerModelRow.id, limit=limit, offset=offset, before=before
    )


def replace_power_model(
    session: Session, *, power_model_id: int, name: str | None, model: PowerModel
) -> PowerModelRow:
    row = get_power_model(session, power_model_id=power_model_id)
    _builtin_guard(row, "power model")
    row.document = dump_power_model(model)
    if name is not None:
        row.name = name
    for vehicle in session.scalars(select(VehicleRow).where(VehicleRow.power_model_id == row.id)):
        vehicle_profile(vehicle)
    session.flush()
    return row


def delete_power_model(session: Session, *, power_model_id: int) -> None:
    row = get_power_model(session, power_model_id=power_model_id)
    _builtin_guard(row, "power model")
    users = session.scalars(
        select(VehicleRow.name).where(VehicleRow.power_model_id == row.id)
    ).all()
    if users:
        raise Conflict(
            f"is used by vehicle(s) {', '.join(map(repr, users))}; "
            "delete them or give them another power model first",
            location=[f"power model {row.id}"],
        )
    session.delete(row)
    session.flush()


# --- vehicles -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class VehicleFields:
    """What a vehicle row holds besides its battery and power model."""

    name: str
    margin: dict[str, Any]
    navigation: dict[str, Any]
    mass_kg: float | None = None
    rotors: int | None = None
    mavlink_url: str | None = None
    thrust_voltage_alpha: tuple[float, float] | None = None
    description: str = ""
    flight_model: dict[str, Any] | None = None

    @classmethod
    def from_profile(cls, profile: VehicleProfile, *, mavlink_url: str | None) -> VehicleFields:
        return cls(
            name=profile.name,
            margin=dataclasses.asdict(profile.margin),
            navigation=dataclasses.asdict(profile.navigation),
            mass_kg=profile.mass_kg,
            rotors=profile.rotors,
            mavlink_url=mavlink_url,
            thrust_voltage_alpha=profile.thrust_voltage_alpha,
            description=profile.description,
            flight_model=None if profile.flight_model is None else profile.flight_model.to_dict(),
        )


def _profile_document(
    row_id: int | None,
    fields: VehicleFields,
    battery: BatteryRow,
    power_model: PowerModelRow,
) -> dict[str, Any]:
    """The vehicle as the services' vehicle document, validated by ``parse_vehicle``."""
    where = f"vehicle {row_id}" if row_id is not None else "vehicle"
    try:
        flight_model = None
        if fields.flight_model is not None:
            from app.core.mission.flight_model import FlightModel

            flight_model = FlightModel.from_dict(dict(fields.flight_model))
        profile = VehicleProfile(
            name=fields.name,
            description=fields.description,
            battery=battery_from_row(battery),
            power_model=power_model_from_row(power_model),
            margin=MarginSettings(**fields.margin),
            navigation=NavigationLimits(**fields.navigation),
            mass_kg=fields.mass_kg,
            rotors=fields.rotors,
            thrust_voltage_alpha=fields.thrust_voltage_alpha,
            flight_model=flight_model,
        )
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        raise InvalidInput(str(exc), location=[where]) from None
    document = dump_vehicle(profile)
    parse_vehicle(document, source=where)  # the same bounds as a profile file
    return document


def _version(row: VehicleRow) -> tuple[Any, ...]:
    # every update moves updated_at (onupdate), so this names one content of each row
    return (
        row.id, row.updated_at, row.battery.id, row.battery.updated_at,
        row.power_model.id, row.power_model.updated_at,
    )  # fmt: skip


_PROFILES: dict[tuple[Any, ...], tuple[dict[str, Any], VehicleProfile]] = {}
_PROFILE_CACHE_SIZE = 64


def _cached(row: VehicleRow) -> tuple[dict[str, Any], VehicleProfile]:
    """The validated document and profile of a stored vehicle, reused while its rows are
    unchanged (validating three documents costs more than evaluating a mission)."""
    key = _version(row)
    hit = _PROFILES.get(key)
    if hit is None:
        document = _profile_document(row.id, _fields_of(row), row.battery, row.power_model)
        hit = (document, parse_vehicle(document, source=f"vehicle {row.id}"))
        if len(_PROFILES) >= _PROFILE_CACHE_SIZE:
            _PROFILES.pop(next(iter(_PROFILES)))
        _PROFILES[key] = hit
    return copy.deepcopy(hit[0]), hit[1]


def vehicle_document(row: VehicleRow) -> dict[str, Any]:
    """The full profile document of a stored vehicle (what ``make-vehicle`` writes)."""
    return _cached(row)[0]


def vehicle_profile(row: VehicleRow) -> VehicleProfile:
    """The stored vehicle as the core's frozen :class:`VehicleProfile`."""
    return _cached(row)[1]


def _fields_of(row: VehicleRow) -> VehicleFields:
    alpha = row.thrust_voltage_alpha
    return VehicleFields(
        name=row.name,
        margin=dict(row.margin),
        navigation=dict(row.navigation),
        mass_kg=row.mass_kg,
        rotors=row.rotors,
        mavlink_url=row.mavlink_url,
        thrust_voltage_alpha=None if alpha is None else (float(alpha[0]), float(alpha[1])),
        description=row.description,
        flight_model=None if row.flight_model is None else dict(row.flight_model),
    )


def _check_name_free(session: Session, name: str, *, except_id: int | None = None) -> None:
    stmt = select(VehicleRow.id).where(VehicleRow.name == name)
    other = session.scalars(stmt).first()
    if other is not None and other != except_id:
        raise Conflict(
            f"a vehicle named {name!r} exists already (id {other})", location=["body", "name"]
        )


def create_vehicle(
    session: Session,
    *,
    fields: VehicleFields,
    battery_id: int,
    power_model_id: int,
    builtin: bool = False,
) -> VehicleRow:
    battery = referenced(lambda: get_battery(session, battery_id=battery_id), field="battery_id")
    power_model = referenced(
        lambda: get_power_model(session, power_model_id=power_model_id), field="power_model_id"
    )
    _check_name_free(session, fields.name)
    document = _profile_document(None, fields, battery, power_model)
    profile = parse_vehicle(document, source="vehicle")
    row = VehicleRow(
        name=fields.name,
        description=fields.description,
        battery_id=battery.id,
        power_model_id=power_model.id,
        mass_kg=fields.mass_kg,
        rotors=fields.rotors,
        mavlink_url=fields.mavlink_url,
        margin=dataclasses.asdict(profile.margin),
        navigation=dataclasses.asdict(profile.navigation),
        thrust_voltage_alpha=(
            None if fields.thrust_voltage_alpha is None else list(fields.thrust_voltage_alpha)
        ),
        flight_model=document.get("flight_model"),
        builtin=builtin,
    )
    session.add(row)
    session.flush()
    return row


def get_vehicle(session: Session, *, vehicle_id: int) -> VehicleRow:
    return _get(session, VehicleRow, vehicle_id, "vehicle")


def list_vehicles(
    session: Session, *, limit: int = 100, offset: int = 0, before: int | None = None
) -> Listing[VehicleRow]:
    return _listing(
        session, select(VehicleRow), VehicleRow.id, limit=limit, offset=offset, before=before
    )


def update_vehicle(
    session: Session,
    *,
    vehicle_id: int,
    changes: dict[str, Any],
) -> VehicleRow:
    """Apply ``changes`` (fields of :class:`VehicleFields`, ``battery_id``,
    ``power_model_id``; ``margin``/``navigation`` merge into the stored ones)."""
    row = get_vehicle(session, vehicle_id=vehicle_id)
    _builtin_guard(row, "vehicle")
    fields = _fields_of(row)
    battery = row.battery
    power_model = row.power_model
    if "battery_id" in changes:
        battery = referenced(
            lambda: get_battery(session, battery_id=changes["battery_id"]), field="battery_id"
        )
    if "power_model_id" in changes:
        power_model = referenced(
            lambda: get_power_model(session, power_model_id=changes["power_model_id"]),
            field="power_model_id",
        )
    merged: dict[str, Any] = {}
    for key in ("margin", "navigation"):
        if changes.get(key) is not None:
            merged[key] = {**getattr(fields, key), **changes[key]}
    simple = {
        k: v
        for k, v in changes.items()
        if k in {f.name for f in dataclasses.fields(VehicleFields)} and k not in merged
    }
    fields = dataclasses.replace(fields, **simple, **merged)
    if fields.name != row.name:
        _check_name_free(session, fields.name, except_id=row.id)
    _profile_document(row.id, fields, battery, power_model)
    row.name = fields.name
    row.description = fields.description
    row.mass_kg = fields.mass_kg
    row.rotors = fields.rotors
    row.mavlink_url = fields.mavlink_url
    row.margin = fields.margin
    row.navigation = fields.navigation
    alpha = fields.thrust_voltage_alpha
    row.thrust_voltage_alpha = None if alpha is None else list(alpha)
    row.flight_model = fields.flight_model
    row.battery = battery
    row.power_model = power_model
    session.flush()
    return row


def delete_vehicle(session: Session, *, vehicle_id: int) -> None:
    row = get_vehicle(session, vehicle_id=vehicle_id)
    _builtin_guard(row, "vehicle")
    n = session.scalar(
        select(func.count()).select_from(EvaluationRow).where(EvaluationRow.vehicle_id == row.id)
    )
    if n:
        raise Conflict(
            f"has {n} stored evaluation(s), the record of what was predicted; "
            "delete them first (DELETE /api/evaluations/{id})",
            location=[f"vehicle {row.id}"],
        )
    session.delete(row)
    session.flush()


def builtin_vehicle(session: Session) -> VehicleRow | None:
    stmt = select(VehicleRow).where(
        VehicleRow.builtin.is_(True), VehicleRow.name == BUILTIN_VEHICLE
    )
    return session.scalars(stmt).first()


def seed_builtin(session: Session) -> bool:
    """Store the built-in ``paper-hexarotor`` (vehicle, battery, power model) once.

    Returns True when it was added now.
    """
    if builtin_vehicle(session) is not None:
        return False
    from app.profiles import load_vehicle

    profile = load_vehicle(BUILTIN_VEHICLE)
    source = f"built-in profile {BUILTIN_VEHICLE}"
    battery = create_battery(session, battery=profile.battery, source=source, builtin=True)
    model = create_power_model(
        session, name=BUILTIN_VEHICLE, model=profile.power_model, source=source, builtin=True
    )
    create_vehicle(
        session,
        fields=VehicleFields.from_profile(profile, mavlink_url=None),
        battery_id=battery.id,
        power_model_id=model.id,
        builtin=True,
    )
    return True


# --- missions -----------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionRecord:
    """What is stored of a parsed mission beside its file: its native JSON and a summary.

    Small to send between processes (a 100,000-item :class:`Mission` pickles to 19 MB and
    takes seconds; its native JSON is what is stored anyway).
    """

    native: dict[str, Any]
    file_format: str
    firmware: str
    n_items: int
    warnings: tuple[str, ...]

    @classmethod
    def of(cls, mission: Mission) -> MissionRecord:
        return cls(
            native=json_safe(mission_to_native(mission)), file_format=mission.file_format or "",
            firmware=mission.firmware or "", n_items=len(mission.items),
            warnings=tuple(mission.warnings),
        )  # fmt: skip


def create_mission(
    session: Session,
    *,
    filename: str,
    content: bytes,
    record: MissionRecord,
    name: str | None = None,
) -> MissionRow:
    row = MissionRow(
        name=(name or filename)[:255],
        filename=filename[:255],
        content=content,
        size_bytes=len(content),
        sha256=hashlib.sha256(content).hexdigest(),
        file_format=record.file_format,
        firmware=record.firmware,
        n_items=record.n_items,
        parsed=record.native,
        warnings=list(record.warnings),
    )
    session.add(row)
    session.flush()
    return row


def get_mission(session: Session, *, mission_id: int) -> MissionRow:
    return _get(session, MissionRow, mission_id, "mission")


def list_missions(
    session: Session, *, limit: int = 100, offset: int = 0, before: int | None = None
) -> Listing[MissionRow]:
    # The file and its parse stay on disk: a list shows neither (a 60 MB upload's bytes and
    # its parsed JSON were decoded by every list that included it).
    stmt = select(MissionRow).options(defer(MissionRow.content), defer(MissionRow.parsed))
    return _listing(session, stmt, MissionRow.id, limit=limit, offset=offset, before=before)


def delete_mission(session: Session, *, mission_id: int) -> None:
    row = get_mission(session, mission_id=mission_id)
    n = session.scalar(
        select(func.count()).select_from(EvaluationRow).where(EvaluationRow.mission_id == row.id)
    )
    if n:
        raise Conflict(
            f"has {n} stored evaluation(s); delete them first",
            location=[f"mission {row.id}"],
        )
    session.delete(row)
    session.flush()


# --- evaluations --------------------------------------------------------------------------


EVALUATION_SUMMARY_KEYS = (
    "feasible", "reason", "energy_required_j", "energy_required_band_j", "flight_time_margin_s",
    "flight_time_margin_band_s", "mission_time_s", "point_of_no_return_index", "mission",
    "vehicle", "soc0", "soc0_source", "soc_final", "soc_min", "mean_power_w",
    "flight_time_margin_eq39_s", "extra_hover_time_s", "warnings", "wind_mps", "payload_kg",
    "pack",
)  # fmt: skip
"""Report keys an evaluation's summary keeps: the verdict and its figures, what a history
table shows; the legs, segments and waypoints stay in the report."""


def evaluation_summary(report: dict[str, Any]) -> dict[str, Any]:
    return {k: report[k] for k in EVALUATION_SUMMARY_KEYS if k in report}


def create_evaluation(
    session: Session,
    *,
    mission_id: int,
    vehicle_id: int,
    soc0: float,
    rested_voltage_v: float | None,
    extra_hover_s: float,
    report: dict[str, Any],
    vehicle_document: dict[str, Any],
) -> EvaluationRow:
    def num(key: str) -> float | None:
        value = report.get(key)
        return float(value) if isinstance(value, int | float) else None

    row = EvaluationRow(
        mission_id=mission_id,
        vehicle_id=vehicle_id,
        soc0=soc0,
        rested_voltage_v=rested_voltage_v,
        extra_hover_s=extra_hover_s,
        feasible=bool(report["feasible"]),
        flight_time_margin_s=num("flight_time_margin_s"),
        energy_required_j=num("energy_required_j"),
        report=report,
        summary=evaluation_summary(report),
        vehicle_document=vehicle_document,
    )
    session.add(row)
    session.flush()
    return row


def get_evaluation(session: Session, *, evaluation_id: int) -> EvaluationRow:
    return _get(session, EvaluationRow, evaluation_id, "evaluation")


def list_evaluations(
    session: Session,
    *,
    mission_id: int | None = None,
    vehicle_id: int | None = None,
    limit: int = 100,
    offset: int = 0,
    before: int | None = None,
    whole: bool = False,
) -> Listing[EvaluationRow]:
    """Newest first; the reports and vehicle documents are loaded only with ``whole``
    (a summary list reads ``summary``)."""
    stmt = select(EvaluationRow)
    if not whole:
        stmt = stmt.options(defer(EvaluationRow.report), defer(EvaluationRow.vehicle_document))
    if mission_id is not None:
        stmt = stmt.where(EvaluationRow.mission_id == mission_id)
    if vehicle_id is not None:
        stmt = stmt.where(EvaluationRow.vehicle_id == vehicle_id)
    return _listing(session, stmt, EvaluationRow.id, limit=limit, offset=offset, before=before)


def delete_evaluation(session: Session, *, evaluation_id: int) -> None:
    session.delete(get_evaluation(session, evaluation_id=evaluation_id))
    session.flush()


# --- jobs ---------------------------------------------------------------------------------


def create_job(
    session: Session,
    *,
    kind: str,
    params: dict[str, Any],
    files: Sequence[tuple[str, str, bytes]],
    backend: str,
    max_unfinished: int | None = None,
) -> JobRow:
    """A queued job with its input files ``(role, filename, content)``.

    Raises
    ------
    TooBusy
        ``max_unfinished`` jobs are already queued or running (the queue is bounded: a
        flood of submissions is refused at once rather than left waiting for hours).
    """
    if max_unfinished is not None:
        waiting = session.scalar(
            select(func.count()).select_from(JobRow).where(JobRow.state.in_(JOB_UNFINISHED))
        )
        if int(waiting or 0) >= max_unfinished:
            raise TooBusy(
                f"{waiting} jobs are already queued or running (the limit is {max_unfinished}): "
                "submit it again when one has finished",
                location=["jobs"],
            )
    job = JobRow(
        id=uuid.uuid4().hex,
        kind=kind,
        state="queued",
        backend=backend,
        params=json_safe(params),
        progress={"stage": "queued"},
        cancel_requested=False,
    )
    job.files = [
        JobFileRow(role=role, position=k, filename=name[:255], size_bytes=len(data), content=data)
        for k, (role, name, data) in enumerate(files)
    ]
    session.add(job)
    session.flush()
    return job


def get_job(session: Session, *, job_id: str) -> JobRow:
    return _get(session, JobRow, job_id, "job")


def list_jobs(
    session: Session, *, state: str | None = None, limit: int = 100, offset: int = 0
) -> Listing[JobRow]:
    """Newest first by submission time (job ids are random: no id cursor, an offset)."""
    stmt = select(JobRow)
    if state is not None:
        stmt = stmt.where(JobRow.state == state)
    total = int(session.scalar(select(func.count()).select_from(stmt.subquery())) or 0)
    stmt = _page(stmt.order_by(JobRow.created_at.desc(), JobRow.id), limit=limit, offset=offset)
    return Listing(rows=session.scalars(stmt).all(), total=total)


def request_cancel(session: Session, *, job_id: str) -> JobRow:
    """Ask a job to stop: a queued job is cancelled now, a running one at its next step."""
    job = get_job(session, job_id=job_id)
    if job.state in JOB_FINISHED:
        raise Conflict(f"the job has already {job.state}", location=[f"job {job.id}"])
    job.cancel_requested = True
    if job.state == "queued":
        job.state = "cancelled"
        job.finished_at = datetime.now(UTC)
        job.error = "cancelled before it started"
    session.flush()
    return job


def fail_unfinished_jobs(
    session: Session, *, reason: str, job_ids: Sequence[str] | None = None
) -> int:
    """Mark queued or running jobs failed with ``reason`` (all, or only ``job_ids``)."""
    stmt = (
        update(JobRow)
        .where(JobRow.state.in_(JOB_UNFINISHED))
        .values(state="failed", error=reason, finished_at=datetime.now(UTC))
    )
    if job_ids is not None:
        stmt = stmt.where(JobRow.id.in_(list(job_ids)))
    result = session.execute(stmt)
    return int(getattr(result, "rowcount", 0) or 0)
