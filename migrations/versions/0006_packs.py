"""Packs as things (issue 20): packs, their per-flight estimates, the pack of a flight and
of an evaluation.

Revision ID: 0006_packs
Revises: 0005_flight_evaluation
Create Date: 2026-12-24
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006_packs"
down_revision: str | None = "0005_flight_evaluation"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "packs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("serial", sa.String(200), nullable=False),
        sa.Column("chemistry", sa.String(32), nullable=False),
        sa.Column("cells_series", sa.Integer(), nullable=False),
        sa.Column("capacity_ah", sa.Float(), nullable=False),
        sa.Column("battery_id", sa.Integer(), nullable=False),
        sa.Column("notes", sa.Text(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["battery_id"], ["batteries.id"], name="fk_packs_battery_id_batteries",
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_packs"),
        sa.UniqueConstraint("name", name="uq_packs_name"),
    )  # fmt: skip
    op.create_index("ix_packs_battery_id", "packs", ["battery_id"])
    op.create_table(
        "pack_flights",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("pack_id", sa.Integer(), nullable=False),
        sa.Column("flight_id", sa.Integer(), nullable=True),
        sa.Column("cycle", sa.Integer(), nullable=False),
        sa.Column("capacity_ah", sa.Float(), nullable=True),
        sa.Column("capacity_std_ah", sa.Float(), nullable=True),
        sa.Column("capacity_determined", sa.Boolean(), nullable=False),
        sa.Column("resistance_ohm", sa.Float(), nullable=True),
        sa.Column("resistance_std_ohm", sa.Float(), nullable=True),
        sa.Column("resistance_determined", sa.Boolean(), nullable=False),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["pack_id"], ["packs.id"], name="fk_pack_flights_pack_id_packs", ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["flight_id"], ["flights.id"], name="fk_pack_flights_flight_id_flights",
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_pack_flights"),
        sa.UniqueConstraint("flight_id", name="uq_pack_flights_flight_id"),
    )  # fmt: skip
    op.create_index("ix_pack_flights_pack_id", "pack_flights", ["pack_id"])
    with op.batch_alter_table("flights") as batch:
        batch.add_column(sa.Column("pack_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(
            "fk_flights_pack_id_packs", "packs", ["pack_id"], ["id"], ondelete="SET NULL"
        )
        batch.create_index("ix_flights_pack_id", ["pack_id"])
    with op.batch_alter_table("evaluations") as batch:
        batch.add_column(sa.Column("pack_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(
            "fk_evaluations_pack_id_packs", "packs", ["pack_id"], ["id"], ondelete="SET NULL"
        )
        batch.create_index("ix_evaluations_pack_id", ["pack_id"])


def downgrade() -> None:
    with op.batch_alter_table("evaluations") as batch:
        batch.drop_index("ix_evaluations_pack_id")
        batch.drop_constraint("fk_evaluations_pack_id_packs", type_="foreignkey")
        batch.drop_column("pack_id")
    with op.batch_alter_table("flights") as batch:
        batch.drop_index("ix_flights_pack_id")
        batch.drop_constraint("fk_flights_pack_id_packs", type_="foreignkey")
        batch.drop_column("pack_id")
    op.drop_index("ix_pack_flights_pack_id", table_name="pack_flights")
    op.drop_table("pack_flights")
    op.drop_index("ix_packs_battery_id", table_name="packs")
    op.drop_table("packs")
