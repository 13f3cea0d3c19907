"""The migrations build exactly the ORM's schema, and undo it, on SQLite and PostgreSQL."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect

from app.db import migrate
from app.db.engine import make_engine
from app.db.models import Base

TABLES = {
    "batteries", "power_models", "vehicles", "missions", "evaluations", "jobs", "job_files",
    "flights", "flight_samples", "flight_estimates",
}  # fmt: skip


def test_upgrade_to_head_matches_the_models_and_downgrade_empties(empty_database_url: str) -> None:
    url = empty_database_url
    assert migrate.current_revision(url) is None
    migrate.upgrade(url)
    assert migrate.current_revision(url) == migrate.head_revision()
    engine = make_engine(url, pool=False)
    try:
        with engine.connect() as conn:
            assert TABLES <= set(inspect(conn).get_table_names())
            diff = compare_metadata(
                MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata
            )
            assert diff == [], f"migrations and app/db/models.py disagree: {diff}"
        migrate.downgrade(url, "base")
        assert migrate.current_revision(url) is None
        with engine.connect() as conn:
            assert set(inspect(conn).get_table_names()) <= {"alembic_version"}
        # and up again: a downgrade leaves nothing that blocks the next upgrade
        migrate.upgrade(url)
        assert migrate.current_revision(url) == migrate.head_revision()
    finally:
        engine.dispose()


def test_upgrade_is_idempotent(empty_database_url: str) -> None:
    migrate.upgrade(empty_database_url)
    migrate.upgrade(empty_database_url)
    assert migrate.current_revision(empty_database_url) == migrate.head_revision()
