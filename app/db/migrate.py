"""Applying the Alembic migrations in ``migrations/`` (``flightmargin db upgrade``, start-up).

Two server processes may start at once against one PostgreSQL database (the live
monitoring's scale-out runs several): a PostgreSQL advisory lock makes the second wait
for the first's migration instead of racing it.
"""

from __future__ import annotations

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, text

from app.db.engine import is_sqlite, make_engine, normalise_database_url
from app.paths import bundled_dir

MIGRATIONS_DIR = bundled_dir("migrations")
_LOCK_KEY = 0x466C_6D67  # "Flmg": any constant shared by every FlightMargin process


def alembic_config(connection: Connection | None = None) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None, f"no migrations in {MIGRATIONS_DIR}"
    return head


def current_revision(url: str) -> str | None:
    engine = make_engine(url, pool=False)
    try:
        with engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()
    finally:
        engine.dispose()


def _run(url: str, action: str, revision: str) -> None:
    url = normalise_database_url(url)
    engine = make_engine(url, pool=False)
    try:
        with engine.connect() as conn:
            if not is_sqlite(url):
                conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": _LOCK_KEY})
                conn.commit()
            try:
                config = alembic_config(conn)
                if action == "upgrade":
                    command.upgrade(config, revision)
                else:
                    command.downgrade(config, revision)
                conn.commit()
            finally:
                if not is_sqlite(url):
                    conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": _LOCK_KEY})
                    conn.commit()
    finally:
        engine.dispose()


def upgrade(url: str, revision: str = "head") -> None:
    """Migrate the database at ``url`` up to ``revision`` (default the newest)."""
    _run(url, "upgrade", revision)


def downgrade(url: str, revision: str) -> None:
    """Migrate the database at ``url`` down to ``revision`` (``base``: empty)."""
    _run(url, "downgrade", revision)
