"""Server settings, read from the environment (pydantic-settings).

Nothing here is read at import: :func:`app.api.app.create_app` builds a :class:`Settings`
in its lifespan (or takes one from the caller, as the tests do).

=================================  =====================================================
variable                           meaning
=================================  =====================================================
``DATABASE_URL``                   SQLAlchemy URL; default ``sqlite:///DATA_DIR/flightmargin.db``
                                   (WAL journal). PostgreSQL: ``postgresql+psycopg://...``
``FLIGHTMARGIN_DATA_DIR``          where the default SQLite file lives (default ``./data``)
``FLIGHTMARGIN_API_TOKEN``         when set, every request needs ``Authorization: Bearer TOKEN``
                                   (the operator's: reads and writes; see app.api.auth)
``FLIGHTMARGIN_VIEWER_TOKEN``      a read-only token beside it
``FLIGHTMARGIN_PUBLIC_READ``       reads need no token (default no; logged when set)
``FLIGHTMARGIN_UPLOAD_LIMIT_BYTES`` largest accepted upload or JSON body (default 64 MiB)
``FLIGHTMARGIN_CORS_ORIGINS``      comma-separated origins allowed by CORS (default none)
``FLIGHTMARGIN_JOB_WORKERS``       embedded job pool size (default 2: two jobs at once)
``FLIGHTMARGIN_MAX_PENDING_JOBS``  jobs queued or running at most; a submission beyond is 429
                                   with ``Retry-After`` (default 16)
``REDIS_URL``                      when set, jobs go through RQ to ``flightmargin worker``
                                   and live estimates are shared over Redis pub/sub
``FLIGHTMARGIN_LIVE_ALLOW_ALL_INTERFACES`` accept ``udpin://0.0.0.0`` vehicle URLs (default no)
``FLIGHTMARGIN_RESUME_FLIGHTS``    resume flights a stopped server left (default yes)
``FLIGHTMARGIN_RESUME_STALE_S``    a flight not written for this long has lost its server
                                   and is resumed here (default 5 s)
=================================  =====================================================
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import AliasChoices, Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from app.db.engine import normalise_database_url

DEFAULT_UPLOAD_LIMIT_BYTES = 64 * 1024 * 1024


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="FLIGHTMARGIN_", extra="ignore")

    data_dir: Path = Path("data")
    database_url: str | None = Field(
        default=None, validation_alias=AliasChoices("DATABASE_URL", "FLIGHTMARGIN_DATABASE_URL")
    )
    api_token: str | None = None
    viewer_token: str | None = None
    public_read: bool = False
    upload_limit_bytes: int = Field(default=DEFAULT_UPLOAD_LIMIT_BYTES, gt=0)
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    job_workers: int = Field(default=2, ge=1, le=64)
    # Processes that parse and evaluate missions for requests (app.api.compute); 0: in the
    # server's own threads (the event loop and the reads then wait on that work).
    compute_workers: int = Field(default=2, ge=0, le=64)
    max_pending_jobs: int = Field(default=16, ge=1, le=10_000)
    redis_url: str | None = Field(
        default=None, validation_alias=AliasChoices("REDIS_URL", "FLIGHTMARGIN_REDIS_URL")
    )
    rq_queue: str = "flightmargin"
    live_allow_all_interfaces: bool = False
    resume_flights: bool = True
    resume_stale_s: float = Field(default=5.0, gt=0, le=600)
    migrate_on_start: bool = True
    # A pack's health threshold (issue 20; app.core.battery.pack_history): flagged below this
    # share of its nominal capacity, or above this multiple of its battery model's R_i.
    pack_min_capacity_fraction: float = Field(default=0.8, gt=0, lt=1)
    pack_max_resistance_ratio: float = Field(default=1.5, gt=1, le=10)
    seed_on_start: bool = True

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _split_origins(cls, value: object) -> object:
        if isinstance(value, str):
            return [o.strip() for o in value.split(",") if o.strip()]
        return value

    @field_validator("api_token", "viewer_token", "redis_url", "database_url", mode="before")
    @classmethod
    def _empty_is_unset(cls, value: object) -> object:
        return None if isinstance(value, str) and not value.strip() else value

    def resolved_database_url(self) -> str:
        """``DATABASE_URL``, or the default SQLite file in the data directory."""
        if self.database_url:
            return normalise_database_url(self.database_url)
        path = self.data_dir.expanduser().resolve() / "flightmargin.db"
        return f"sqlite:///{path}"
