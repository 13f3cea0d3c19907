"""The database tables, as SQLAlchemy 2 typed ORM models.

A profile (battery, power model, vehicle) is stored as the JSON document the services
layer writes (``dump_battery`` & co., with ``kind`` and a version), beside a few columns
copied out of it for listing. Rows never hold objects that only this process could read:
:mod:`app.db.repositories` turns them back into the core's dataclasses through the same
validating loaders that read files.

Every schema change is an Alembic revision in ``migrations/versions`` (``0001_initial``
is this module as first released); ``tests/db/test_migrations.py`` checks that the head
revision and these models agree.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

JsonType = JSON().with_variant(JSONB(), "postgresql")

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(UTC)


class UtcDateTime(TypeDecorator[datetime]):
    """Timestamps in UTC on every engine (SQLite stores no zone: it is put back)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is not None and value.tzinfo is not None:
            value = value.astimezone(UTC)
        return value

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return value


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JsonType, list[Any]: JsonType}


class TimestampMixin:
    created_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow, onupdate=utcnow)


class BatteryRow(TimestampMixin, Base):
    """A battery model (cell or pack): ``document`` is ``dump_battery(BatteryModel)``."""

    __tablename__ = "batteries"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    capacity_ah: Mapped[float] = mapped_column(Float)
    nominal_voltage_v: Mapped[float] = mapped_column(Float)
    cells_series: Mapped[int] = mapped_column(Integer)
    cells_parallel: Mapped[int] = mapped_column(Integer)
    document: Mapped[dict[str, Any]]
    source: Mapped[str] = mapped_column(String(500), default="")
    builtin: Mapped[bool] = mapped_column(Boolean, default=False)


class PowerModelRow(TimestampMixin, Base):
    """A trained (or published) power model: ``document`` is ``dump_power_model(...)``."""

    __tablename__ = "power_models"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    document: Mapped[dict[str, Any]]
    source: Mapped[str] = mapped_column(String(500), default="")
    builtin: Mapped[bool] = mapped_column(Boolean, default=False)


class VehicleRow(TimestampMixin, Base):
    """A vehicle: references its battery and power model, holds its own limits.

    ``margin`` and ``navigation`` are the JSON forms of ``MarginSettings`` and
    ``NavigationLimits``, ``flight_model`` that of the optional fitted ``FlightModel``;
    the full profile is assembled by the repository.
    """

    __tablename__ = "vehicles"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    battery_id: Mapped[int] = mapped_column(
        ForeignKey("batteries.id", ondelete="RESTRICT"), index=True
    )
    power_model_id: Mapped[int] = mapped_column(
        ForeignKey("power_models.id", ondelete="RESTRICT"), index=True
    )
    mass_kg: Mapped[float | None] = mapped_column(Float)
    rotors: Mapped[int | None] = mapped_column(Integer)
    mavlink_url: Mapped[str | None] = mapped_column(String(500))
    margin: Mapped[dict[str, Any]]
    navigation: Mapped[dict[str, Any]]
    thrust_voltage_alpha: Mapped[list[Any] | None]
    flight_model: Mapped[dict[str, Any] | None]
    builtin: Mapped[bool] = mapped_column(Boolean, default=False)

    battery: Mapped[BatteryRow] = relationship(lazy="joined")
    power_model: Mapped[PowerModelRow] = relationship(lazy="joined")


class MissionRow(Base):
    """A mission file as uploaded (``content``) and as parsed (``parsed``, native JSON)."""

    __tablename__ = "missions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(255))
    filename: Mapped[str] = mapped_column(String(255))
    content: Mapped[bytes] = mapped_column(LargeBinary)
    size_bytes: Mapped[int] = mapped_column(Integer)
    sha256: Mapped[str] = mapped_column(String(64))
    file_format: Mapped[str] = mapped_column(String(32))
    firmware: Mapped[str] = mapped_column(String(32), default="")
    n_items: Mapped[int] = mapped_column(Integer)
    parsed: Mapped[dict[str, Any]]
    warnings: Mapped[list[Any]]
    created_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow)


class EvaluationRow(Base):
    """One go/no-go as it was given: the report, and the vehicle profile it used."""

    __tablename__ = "evaluations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    mission_id: Mapped[int] = mapped_column(
        ForeignKey("missions.id", ondelete="RESTRICT"), index=True
    )
    vehicle_id: Mapped[int] = mapped_column(
        ForeignKey("vehicles.id", ondelete="RESTRICT"), index=True
    )
    soc0: Mapped[float] = mapped_column(Float)
    rested_voltage_v: Mapped[float | None] = mapped_column(Float)
    extra_hover_s: Mapped[float] = mapped_column(Float, default=0.0)
    feasible: Mapped[bool] = mapped_column(Boolean)
    flight_time_margin_s: Mapped[float | None] = mapped_column(Float)
    energy_required_j: Mapped[float | None] = mapped_column(Float)
    report: Mapped[dict[str, Any]]
    # What a list shows (repositories.EVALUATION_SUMMARY_KEYS of the report): a list reads
    # this, not the whole report. None only for a row a failed migration left behind.
    summary: Mapped[dict[str, Any] | None]
    vehicle_document: Mapped[dict[str, Any]]
    # the physical pack named for the check (its estimate is in report["pack"])
    pack_id: Mapped[int | None] = mapped_column(
        ForeignKey("packs.id", ondelete="SET NULL"), index=True
    )
    created_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow)


class JobRow(Base):
    """A fitting or training job; the row is the job's single source of truth.

    ``state``: ``queued`` -> ``running`` -> ``succeeded`` | ``failed`` | ``cancelled``.
    Workers (embedded pool or ``flightmargin worker``) write ``progress`` as they go and
    ``result`` / ``error`` at the end; the API only reads it, and sets
    ``cancel_requested``.
    """

    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    state: Mapped[str] = mapped_column(String(16), index=True)
    backend: Mapped[str] = mapped_column(String(16), default="embedded")
    params: Mapped[dict[str, Any]]
    progress: Mapped[dict[str, Any]]
    result: Mapped[dict[str, Any] | None]
    error: Mapped[str | None] = mapped_column(Text)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime())
    finished_at: Mapped[datetime | None] = mapped_column(UtcDateTime())
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow, onupdate=utcnow)

    files: Mapped[list[JobFileRow]] = relationship(
        back_populates="job", cascade="all, delete-orphan", order_by="JobFileRow.position"
    )


class JobFileRow(Base):
    """An uploaded input of a job, kept as uploaded (workers may run on other machines)."""

    __tablename__ = "job_files"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    role: Mapped[str] = mapped_column(String(32))
    position: Mapped[int] = mapped_column(Integer)
    filename: Mapped[str] = mapped_column(String(255))
    size_bytes: Mapped[int] = mapped_column(Integer)
    content: Mapped[bytes] = mapped_column(LargeBinary)

    job: Mapped[JobRow] = relationship(back_populates="files")


class FlightRow(Base):
    """A live (or replayed) flight of a vehicle session: what the estimator saw, and said.

    Samples and estimates are written in batches (:mod:`app.live.recorder`), so a server
    restart loses at most the last batch. ``soc0``, ``sample_period_s`` and the mission
    are what the estimator started from: with them the flight replays exactly.
    ``estimator_state`` is the estimator after the last batch: a server that restarts
    while the vehicle flies resumes the flight from it (``state`` back to ``recording``).
    """

    __tablename__ = "flights"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    vehicle_id: Mapped[int | None] = mapped_column(
        ForeignKey("vehicles.id", ondelete="SET NULL"), index=True
    )
    vehicle_name: Mapped[str] = mapped_column(String(200))
    # The pre-flight evaluation this flight flew (named at connect, or the vehicle's
    # latest of the downloaded mission): what the flight report compares with.
    evaluation_id: Mapped[int | None] = mapped_column(
        ForeignKey("evaluations.id", ondelete="SET NULL"), index=True
    )
    source: Mapped[str] = mapped_column(String(500))
    state: Mapped[str] = mapped_column(String(16), default="recording")
    started_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime())
    soc0: Mapped[float | None] = mapped_column(Float)
    sample_period_s: Mapped[float | None] = mapped_column(Float)
    mission: Mapped[dict[str, Any] | None]
    n_samples: Mapped[int] = mapped_column(Integer, default=0)
    n_estimates: Mapped[int] = mapped_column(Integer, default=0)
    last_estimate: Mapped[dict[str, Any] | None]
    # What a restarted server resumes from (app.live.recorder): the estimator after the
    # last batch, the server process that writes the flight, and when it last wrote.
    estimator_state: Mapped[dict[str, Any] | None]
    owner: Mapped[str | None] = mapped_column(String(100))
    updated_at: Mapped[datetime | None] = mapped_column(UtcDateTime())
    # the physical pack fitted for the flight (POST /api/vehicles/{id}/connect "pack")
    pack_id: Mapped[int | None] = mapped_column(
        ForeignKey("packs.id", ondelete="SET NULL"), index=True
    )


class FlightSampleRow(Base):
    """One telemetry sample fed to the estimator (``k`` counts from 0 within the flight)."""

    __tablename__ = "flight_samples"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    flight_id: Mapped[int] = mapped_column(ForeignKey("flights.id", ondelete="CASCADE"))
    k: Mapped[int] = mapped_column(Integer)
    time_s: Mapped[float] = mapped_column(Float)
    v_v_mps: Mapped[float] = mapped_column(Float)
    v_h_mps: Mapped[float] = mapped_column(Float)
    voltage_v: Mapped[float | None] = mapped_column(Float)
    current_a: Mapped[float | None] = mapped_column(Float)
    power_w: Mapped[float] = mapped_column(Float)
    thrust: Mapped[float | None] = mapped_column(Float)
    battery_valid: Mapped[bool] = mapped_column(Boolean)
    mission_seq: Mapped[int] = mapped_column(Integer)
    lat_deg: Mapped[float | None] = mapped_column(Float)
    lon_deg: Mapped[float | None] = mapped_column(Float)
    alt_m: Mapped[float | None] = mapped_column(Float)
    in_air: Mapped[bool] = mapped_column(Boolean)
    armed: Mapped[bool | None] = mapped_column(Boolean)  # None: recorded before it was kept
    degraded: Mapped[str] = mapped_column(String(500), default="")

    __table_args__ = (UniqueConstraint("flight_id", "k"),)


class FlightEstimateRow(Base):
    """One estimate as it was streamed (the JSON message of :mod:`app.vehicles.estimate`)."""

    __tablename__ = "flight_estimates"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    flight_id: Mapped[int] = mapped_column(ForeignKey("flights.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer)
    sample_index: Mapped[int] = mapped_column(Integer)
    time_s: Mapped[float | None] = mapped_column(Float)
    data: Mapped[dict[str, Any]]

    __table_args__ = (UniqueConstraint("flight_id", "seq"),)


class PackRow(TimestampMixin, Base):
    """A physical pack (issue 20): a thing with a name or serial, of a battery model.

    ``capacity_ah`` is its nominal (rated) capacity; its estimated capacity and resistance
    are its flights' (:class:`PackFlightRow`), combined on read
    (:func:`app.core.battery.pack_history.combine_flights`).
    """

    __tablename__ = "packs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    serial: Mapped[str] = mapped_column(String(200), default="")
    chemistry: Mapped[str] = mapped_column(String(32))
    cells_series: Mapped[int] = mapped_column(Integer)
    capacity_ah: Mapped[float] = mapped_column(Float)
    battery_id: Mapped[int] = mapped_column(
        ForeignKey("batteries.id", ondelete="RESTRICT"), index=True
    )
    notes: Mapped[str] = mapped_column(Text, default="")

    battery: Mapped[BatteryRow] = relationship(lazy="joined")


class PackFlightRow(Base):
    """The pack re-estimated from one recorded flight (``cycle``: its flight count, from 1).

    Capacity in Ah and resistance (the pack's R_i) in ohm, each with its one-sigma doubt;
    ``None`` where the flight did not determine it.
    """

    __tablename__ = "pack_flights"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    pack_id: Mapped[int] = mapped_column(ForeignKey("packs.id", ondelete="CASCADE"), index=True)
    flight_id: Mapped[int | None] = mapped_column(
        ForeignKey("flights.id", ondelete="SET NULL"), unique=True
    )
    cycle: Mapped[int] = mapped_column(Integer)
    capacity_ah: Mapped[float | None] = mapped_column(Float)
    capacity_std_ah: Mapped[float | None] = mapped_column(Float)
    capacity_determined: Mapped[bool] = mapped_column(Boolean, default=False)
    resistance_ohm: Mapped[float | None] = mapped_column(Float)
    resistance_std_ohm: Mapped[float | None] = mapped_column(Float)
    resistance_determined: Mapped[bool] = mapped_column(Boolean, default=False)
    n_samples: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime(), default=utcnow)
