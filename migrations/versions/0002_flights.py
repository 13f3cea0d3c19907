"""Flights of the live vehicle sessions: flights, flight_samples, flight_estimates.

Revision ID: 0002_flights
Revises: 0001_initial
Create Date: 2026-12-15
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0002_flights"
down_revision: str | None = "0001_initial"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")


def upgrade() -> None:
    op.create_table(
        "flights",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=True),
        sa.Column("vehicle_name", sa.String(200), nullable=False),
        sa.Column("source", sa.String(500), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("soc0", sa.Float(), nullable=True),
        sa.Column("sample_period_s", sa.Float(), nullable=True),
        sa.Column("mission", JSON, nullable=True),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("n_estimates", sa.Integer(), nullable=False),
        sa.Column("last_estimate", JSON, nullable=True),
        sa.ForeignKeyConstraint(
            ["vehicle_id"], ["vehicles.id"], name="fk_flights_vehicle_id_vehicles",
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_flights"),
    )  # fmt: skip
    op.create_index("ix_flights_vehicle_id", "flights", ["vehicle_id"])
    op.create_table(
        "flight_samples",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("flight_id", sa.Integer(), nullable=False),
        sa.Column("k", sa.Integer(), nullable=False),
        sa.Column("time_s", sa.Float(), nullable=False),
        sa.Column("v_v_mps", sa.Float(), nullable=False),
        sa.Column("v_h_mps", sa.Float(), nullable=False),
        sa.Column("voltage_v", sa.Float(), nullable=True),
        sa.Column("current_a", sa.Float(), nullable=True),
        sa.Column("power_w", sa.Float(), nullable=False),
        sa.Column("thrust", sa.Float(), nullable=True),
        sa.Column("battery_valid", sa.Boolean(), nullable=False),
        sa.Column("mission_seq", sa.Integer(), nullable=False),
        sa.Column("lat_deg", sa.Float(), nullable=True),
        sa.Column("lon_deg", sa.Float(), nullable=True),
        sa.Column("alt_m", sa.Float(), nullable=True),
        sa.Column("in_air", sa.Boolean(), nullable=False),
        sa.Column("degraded", sa.String(500), nullable=False),
        sa.ForeignKeyConstraint(
            ["flight_id"], ["flights.id"], name="fk_flight_samples_flight_id_flights",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_flight_samples"),
        sa.UniqueConstraint("flight_id", "k", name="uq_flight_samples_flight_id"),
    )  # fmt: skip
    op.create_table(
        "flight_estimates",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("flight_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("sample_index", sa.Integer(), nullable=False),
        sa.Column("time_s", sa.Float(), nullable=True),
        sa.Column("data", JSON, nullable=False),
        sa.ForeignKeyConstraint(
            ["flight_id"], ["flights.id"], name="fk_flight_estimates_flight_id_flights",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_flight_estimates"),
        sa.UniqueConstraint("flight_id", "seq", name="uq_flight_estimates_flight_id"),
    )  # fmt: skip


def downgrade() -> None:
    op.drop_table("flight_estimates")
    op.drop_table("flight_samples")
    op.drop_index("ix_flights_vehicle_id", table_name="flights")
    op.drop_table("flights")
