"""Flights tied to the pre-flight evaluation they flew; samples keep the armed flag.

Revision ID: 0005_flight_evaluation
Revises: 0004_evaluation_summary
Create Date: 2026-12-24
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_flight_evaluation"
down_revision: str | None = "0004_evaluation_summary"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("flights") as batch:
        batch.add_column(sa.Column("evaluation_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(
            "fk_flights_evaluation_id_evaluations",
            "evaluations",
            ["evaluation_id"],
            ["id"],
            ondelete="SET NULL",
        )
        batch.create_index("ix_flights_evaluation_id", ["evaluation_id"])
    with op.batch_alter_table("flight_samples") as batch:
        batch.add_column(sa.Column("armed", sa.Boolean(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("flight_samples") as batch:
        batch.drop_column("armed")
    with op.batch_alter_table("flights") as batch:
        batch.drop_index("ix_flights_evaluation_id")
        batch.drop_constraint("fk_flights_evaluation_id_evaluations", type_="foreignkey")
        batch.drop_column("evaluation_id")
