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


def test_evaluation_summaries_are_filled_in_for_the_history(empty_database_url: str) -> None:
    """0004 fills the summary of every stored evaluation from its report, and lists read it
    without loading any report."""
    import json

    from sqlalchemy import event, text

    from app.db import repositories as repo
    from app.db.engine import make_session_factory

    url = empty_database_url
    migrate.upgrade(url, "0003_flight_resume")
    engine = make_engine(url, pool=False)
    report = {"feasible": False, "reason": "short", "flight_time_margin_s": -12.5,
              "waypoints": [{"leg": 0}] * 3, "soc_final": -0.1}  # fmt: skip
    try:
        with engine.begin() as conn:
            conn.execute(text(
                "INSERT INTO missions (id, name, filename, content, size_bytes, sha256, "
                "file_format, firmware, n_items, parsed, warnings, created_at) VALUES "
                "(1, 'm', 'm.plan', :c, 1, 'x', 'qgc-plan', '', 1, '{}', '[]', :t)"
            ), {"c": b"x", "t": "2026-12-01 00:00:00+00:00"})  # fmt: skip
            conn.execute(text(
                "INSERT INTO batteries (id, name, capacity_ah, nominal_voltage_v, cells_series, "
                "cells_parallel, document, source, builtin, created_at, updated_at) VALUES "
                "(1, 'b', 4, 11.1, 3, 1, '{}', '', false, :t, :t)"
            ), {"t": "2026-12-01 00:00:00+00:00"})  # fmt: skip
            conn.execute(text(
                "INSERT INTO power_models (id, name, document, source, builtin, created_at, "
                "updated_at) VALUES (1, 'p', '{}', '', false, :t, :t)"
            ), {"t": "2026-12-01 00:00:00+00:00"})  # fmt: skip
            conn.execute(text(
                "INSERT INTO vehicles (id, name, description, battery_id, power_model_id, "
                "margin, navigation, builtin, created_at, updated_at) VALUES "
                "(1, 'v', '', 1, 1, '{}', '{}', false, :t, :t)"
            ), {"t": "2026-12-01 00:00:00+00:00"})  # fmt: skip
            conn.execute(text(
                "INSERT INTO evaluations (id, mission_id, vehicle_id, soc0, extra_hover_s, "
                "feasible, report, vehicle_document, created_at) VALUES "
                "(1, 1, 1, 0.3, 0, false, :r, '{}', :t)"
            ), {"r": json.dumps(report), "t": "2026-12-01 00:00:00+00:00"})  # fmt: skip
        migrate.upgrade(url)
        statements: list[str] = []
        event.listen(engine, "before_cursor_execute",
                     lambda c, cur, stmt, *a: statements.append(stmt))  # fmt: skip
        with make_session_factory(engine)() as session:
            (row,) = repo.list_evaluations(session).rows
            kept = ("feasible", "reason", "flight_time_margin_s", "soc_final")
            assert row.summary == {k: report[k] for k in kept}
        assert statements and not any("report" in s for s in statements), statements
    finally:
        engine.dispose()
