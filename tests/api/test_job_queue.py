"""A bounded job queue: with the limit's worth of jobs queued or running, a submission is
429 with Retry-After and nothing is stored (50 submissions from 10 clients left the server
unanswered for minutes and 9 jobs crashed)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.api.settings import Settings
from app.db.models import JobRow
from tests.api.helpers import HPPC_CSV, assert_error, nothing_stored

LOG = HPPC_CSV.parents[1] / "logs" / "ardupilot-copter-mechanical_fail.log"


@pytest.fixture
def limit_two(app: FastAPI, settings: Settings) -> Iterator[None]:
    app.state.settings = settings.model_copy(update={"max_pending_jobs": 2})
    yield
    app.state.settings = settings


def _waiting(session: Session, *states: str) -> None:
    for k, state in enumerate(states):
        session.add(JobRow(id=f"{k:032d}", kind="train-power", state=state, params={},
                           progress={"stage": state}, cancel_requested=False))  # fmt: skip
    session.flush()


@pytest.mark.parametrize(
    ("path", "files"),
    [
        ("/api/batteries/fit", {"file": ("h.csv", HPPC_CSV.read_bytes())}),
        ("/api/power-models/train", {"file": (LOG.name, LOG.read_bytes())}),
    ],
)
def test_a_full_queue_refuses_with_429_and_stores_nothing(
    client: TestClient, db_session: Session, limit_two: None, path: str, files: dict
) -> None:
    _waiting(db_session, "queued", "running", "failed", "succeeded")  # 2 unfinished
    with nothing_stored(db_session):
        response = client.post(path, files=files)
    body = assert_error(response, 429, "jobs")
    assert "2 jobs are already queued or running" in body["message"]
    assert int(response.headers["retry-after"]) > 0


def test_finished_jobs_do_not_count(
    client: TestClient, db_session: Session, limit_two: None
) -> None:
    _waiting(db_session, "queued", "failed", "succeeded", "cancelled")  # 1 unfinished
    response = client.post("/api/batteries/fit", files={"file": ("h.csv", HPPC_CSV.read_bytes())})
    assert response.status_code == 202, response.text
