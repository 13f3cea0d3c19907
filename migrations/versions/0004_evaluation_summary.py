"""Evaluation summaries: what a list shows, stored beside the whole report.

A list of 50 evaluations decoded 50 whole reports (134 KB each for a 100-waypoint mission)
to show a dozen figures of each; the summary column holds those figures.

Revision ID: 0004_evaluation_summary
Revises: 0003_flight_resume
Create Date: 2026-12-24
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0004_evaluation_summary"
down_revision: str | None = "0003_flight_resume"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")

# As app.db.repositories.EVALUATION_SUMMARY_KEYS on the day of this migration (a migration
# does not import the application: it must give the same result whatever the code becomes).
KEYS = (
    "feasible", "reason", "energy_required_j", "energy_required_band_j", "flight_time_margin_s",
    "flight_time_margin_band_s", "mission_time_s", "point_of_no_return_index", "mission",
    "vehicle", "soc0", "soc0_source", "soc_final", "soc_min", "mean_power_w",
    "flight_time_margin_eq39_s", "extra_hover_time_s", "warnings", "wind_mps", "payload_kg",
)  # fmt: skip


def upgrade() -> None:
    with op.batch_alter_table("evaluations") as batch:
        batch.add_column(sa.Column("summary", JSON, nullable=True))
    table = sa.table("evaluations", sa.column("id", sa.Integer), sa.column("report", JSON),
                     sa.column("summary", JSON))  # fmt: skip
    conn = op.get_bind()
    last = 0
    while True:  # in pages: a long history is not held in memory at once
        rows = conn.execute(
            sa.select(table.c.id, table.c.report)
            .where(table.c.id > last)
            .order_by(table.c.id)
            .limit(200)
        ).all()
        if not rows:
            break
        for row_id, report in rows:
            summary = {k: report[k] for k in KEYS if isinstance(report, dict) and k in report}
            conn.execute(table.update().where(table.c.id == row_id).values(summary=summary))
        last = rows[-1][0]


def downgrade() -> None:
    with op.batch_alter_table("evaluations") as batch:
        batch.drop_column("summary")
