"""Jobs run in other processes, so these tests use committed databases of their own
(not the API suite's rolled-back transactions) and the app's real lifespan."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.api.app import create_app
from app.api.settings import Settings
from tests.servers import PostgresServer

_names = itertools.count()

WALL_CLOCK = frozenset({"seconds", "trained_at", "fit_time_s"})
SMALL_TRAINING = {"particles": "4", "iterations": "2", "seed": "7", "e_p_lead_s": "0"}


def without_timings(obj: Any) -> Any:
    """A document without its wall-clock figures (run times, dates)."""
    if isinstance(obj, dict):
        return {k: without_timings(v) for k, v in obj.items() if k not in WALL_CLOCK}
    if isinstance(obj, list):
        return [without_timings(v) for v in obj]
    return obj


def wait_for_job(
    client: TestClient,
    job_id: str,
    *,
    timeout_s: float = 240,
    until: Callable[[dict[str, Any]], bool] | None = None,
) -> dict[str, Any]:
    """Poll the job until it has finished (or ``until`` holds); returns its last state."""
    deadline = time.monotonic() + timeout_s
    while True:
        job: dict[str, Any] = client.get(f"/api/jobs/{job_id}").json()
        if until is not None and until(job):
            return job
        if until is None and job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} still {job['state']} after {timeout_s} s: {job}")
        time.sleep(0.1)


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'jobs.db'}"


@pytest.fixture
def postgres_url(postgres_server: PostgresServer) -> str:
    return postgres_server.create_database(f"jobs_{next(_names)}")


@pytest.fixture
def make_client(tmp_path: Path) -> Callable[..., Any]:
    """``with make_client(url, **settings) as client:`` a started app on ``url``."""

    @contextmanager
    def make(url: str, **overrides: Any) -> Iterator[TestClient]:
        values: dict[str, Any] = {
            "database_url": url, "data_dir": tmp_path / "data", "api_token": None,
            "redis_url": None, "job_workers": 2, **overrides,
        }  # fmt: skip
        settings = Settings(**values)
        with TestClient(create_app(settings), raise_server_exceptions=False) as client:
            yield client

    return make
