"""Alembic environment: the URL comes from the caller (app.db.migrate) or DATABASE_URL.

``flightmargin db upgrade`` and the server's start-up both go through
:func:`app.db.migrate.upgrade`, which passes its connection in ``config.attributes``;
plain ``alembic -c alembic.ini upgrade head`` reads ``DATABASE_URL`` (or the default
SQLite file) instead.
"""

from __future__ import annotations

from alembic import context

from app.db.engine import make_engine
from app.db.models import Base

config = context.config
target_metadata = Base.metadata


def _run(connection: object) -> None:
    context.configure(
        connection=connection,  # type: ignore[arg-type]
        target_metadata=target_metadata,
        render_as_batch=True,  # SQLite alters tables by copying them
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    from app.api.settings import Settings

    url = config.get_main_option("sqlalchemy.url") or Settings().resolved_database_url()
    engine = make_engine(url, pool=False)
    with engine.connect() as conn:
        _run(conn)
    engine.dispose()


if context.is_offline_mode():
    raise SystemExit("offline (--sql) migrations are not supported; give a DATABASE_URL")
run_migrations_online()
