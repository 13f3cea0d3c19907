"""Initial schema: batteries, power models, vehicles, missions, evaluations, jobs.

Revision ID: 0001_initial
Revises:
Create Date: 2026-12-15

Later revisions chain on this id (``down_revision = "0001_initial"``), named
``NNNN_what`` so that their order reads from the file names.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0001_initial"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")


def _timestamps() -> list[sa.Column]:
    return [
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
    ]


def upgrade() -> None:
    op.create_table(
        "batteries",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("capacity_ah", sa.Float(), nullable=False),
        sa.Column("nominal_voltage_v", sa.Float(), nullable=False),
        sa.Column("cells_series", sa.Integer(), nullable=False),
        sa.Column("cells_parallel", sa.Integer(), nullable=False),
        sa.Column("document", JSON, nullable=False),
        sa.Column("source", sa.String(500), nullable=False),
        sa.Column("builtin", sa.Boolean(), nullable=False),
        *_timestamps(),
        sa.PrimaryKeyConstraint("id", name="pk_batteries"),
    )
    op.create_table(
        "power_models",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("document", JSON, nullable=False),
        sa.Column("source", sa.String(500), nullable=False),
        sa.Column("builtin", sa.Boolean(), nullable=False),
        *_timestamps(),
        sa.PrimaryKeyConstraint("id", name="pk_power_models"),
    )
    op.create_table(
        "vehicles",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("battery_id", sa.Integer(), nullable=False),
        sa.Column("power_model_id", sa.Integer(), nullable=False),
        sa.Column("mass_kg", sa.Float(), nullable=True),
        sa.Column("rotors", sa.Integer(), nullable=True),
        sa.Column("mavlink_url", sa.String(500), nullable=True),
        sa.Column("margin", JSON, nullable=False),
        sa.Column("navigation", JSON, nullable=False),
        sa.Column("thrust_voltage_alpha", JSON, nullable=True),
        sa.Column("flight_model", JSON, nullable=True),
        sa.Column("builtin", sa.Boolean(), nullable=False),
        *_timestamps(),
        sa.ForeignKeyConstraint(
            ["battery_id"],
            ["batteries.id"],
            name="fk_vehicles_battery_id_batteries",
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["power_model_id"],
            ["power_models.id"],
            name="fk_vehicles_power_model_id_power_models",
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_vehicles"),
        sa.UniqueConstraint("name", name="uq_vehicles_name"),
    )
    op.create_index("ix_vehicles_battery_id", "vehicles", ["battery_id"])
    op.create_index("ix_vehicles_power_model_id", "vehicles", ["power_model_id"])
    op.create_table(
        "missions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(255), nullable=False),
        sa.Column("filename", sa.String(255), nullable=False),
        sa.Column("content", sa.LargeBinary(), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("file_format", sa.String(32), nullable=False),
        sa.Column("firmware", sa.String(32), nullable=False),
        sa.Column("n_items", sa.Integer(), nullable=False),
        sa.Column("parsed", JSON, nullable=False),
        sa.Column("warnings", JSON, nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_missions"),
    )
    op.create_table(
        "evaluations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("mission_id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("soc0", sa.Float(), nullable=False),
        sa.Column("rested_voltage_v", sa.Float(), nullable=True),
        sa.Column("extra_hover_s", sa.Float(), nullable=False),
        sa.Column("feasible", sa.Boolean(), nullable=False),
        sa.Column("flight_time_margin_s", sa.Float(), nullable=True),
        sa.Column("energy_required_j", sa.Float(), nullable=True),
        sa.Column("report", JSON, nullable=False),
        sa.Column("vehicle_document", JSON, nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["mission_id"],
            ["missions.id"],
            name="fk_evaluations_mission_id_missions",
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicles.id"],
            name="fk_evaluations_vehicle_id_vehicles",
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_evaluations"),
    )
    op.create_index("ix_evaluations_mission_id", "evaluations", ["mission_id"])
    op.create_index("ix_evaluations_vehicle_id", "evaluations", ["vehicle_id"])
    op.create_table(
        "jobs",
        sa.Column("id", sa.String(32), nullable=False),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("backend", sa.String(16), nullable=False),
        sa.Column("params", JSON, nullable=False),
        sa.Column("progress", JSON, nullable=False),
        sa.Column("result", JSON, nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("cancel_requested", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_jobs"),
    )
    op.create_index("ix_jobs_state", "jobs", ["state"])
    op.create_table(
        "job_files",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("job_id", sa.String(32), nullable=False),
        sa.Column("role", sa.String(32), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("filename", sa.String(255), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.Column("content", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(
            ["job_id"], ["jobs.id"], name="fk_job_files_job_id_jobs", ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_job_files"),
    )
    op.create_index("ix_job_files_job_id", "job_files", ["job_id"])


def downgrade() -> None:
    op.drop_index("ix_job_files_job_id", table_name="job_files")
    op.drop_table("job_files")
    op.drop_index("ix_jobs_state", table_name="jobs")
    op.drop_table("jobs")
    op.drop_index("ix_evaluations_vehicle_id", table_name="evaluations")
    op.drop_index("ix_evaluations_mission_id", table_name="evaluations")
    op.drop_table("evaluations")
    op.drop_table("missions")
    op.drop_index("ix_vehicles_power_model_id", table_name="vehicles")
    op.drop_index("ix_vehicles_battery_id", table_name="vehicles")
    op.drop_table("vehicles")
    op.drop_table("power_models")
    op.drop_table("batteries")
