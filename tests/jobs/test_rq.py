"""The scale-out path: jobs through RQ on a real redis-server to ``flightmargin worker``
processes, on PostgreSQL; the same models as a serial run (and so as the embedded pool)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app.db.engine import make_engine
from app.db.models import JobRow
from tests.jobs.conftest import wait_for_job, without_timings
from tests.jobs.test_embedded import LOG, serial_model, start_training
from tests.servers import RedisServer

ROOT = Path(__file__).resolve().parents[2]


@contextmanager
def worker(database_url: str, redis_url: str) -> Iterator[subprocess.Popen[bytes]]:
    env = {**os.environ, "DATABASE_URL": database_url, "REDIS_URL": redis_url}
    process = subprocess.Popen(
        [sys.executable, "-m", "app", "worker"], cwd=ROOT, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        yield process
    finally:
        process.send_signal(signal.SIGTERM)  # RQ's warm shutdown
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)


def test_rq_jobs_give_the_serial_models(
    make_client: Callable[..., Any], postgres_url: str, redis_server: RedisServer
) -> None:
    with make_client(postgres_url, redis_url=redis_server.url) as client:
        assert client.get("/api/health").json()["jobs"] == "rq"
        # queued with no worker yet: cancelling it is immediate, and a worker skips it
        early = start_training(client, LOG, seed="1")
        assert early["backend"] == "rq" and early["state"] == "queued"
        assert client.post(f"/api/jobs/{early['id']}/cancel").json()["state"] == "cancelled"

        a = start_training(client, LOG, seed="3", name="a")
        b = start_training(client, LOG, seed="4", name="b")
        with worker(postgres_url, redis_server.url), worker(postgres_url, redis_server.url):
            done_a = wait_for_job(client, a["id"])
            done_b = wait_for_job(client, b["id"])
        assert done_a["state"] == "succeeded", done_a["error"]
        assert done_b["state"] == "succeeded", done_b["error"]
        assert done_a["started_at"] < done_b["finished_at"]  # two workers, at once
        assert done_b["started_at"] < done_a["finished_at"]
        assert done_a["progress"]["stage"] == "done"
        for job, seed in ((done_a, 3), (done_b, 4)):
            stored = client.get(f"/api/power-models/{job['result']['power_model_id']}").json()
            assert without_timings(stored["document"]) == serial_model(LOG, seed=seed)
        final = client.get(f"/api/jobs/{early['id']}").json()
        assert final["state"] == "cancelled" and final["started_at"] is None


def test_rq_restart_fails_only_the_jobs_redis_lost(
    make_client: Callable[..., Any], postgres_url: str, redis_server: RedisServer
) -> None:
    with make_client(postgres_url, redis_url=redis_server.url) as client:
        queued = start_training(client, LOG, seed="2")  # still in Redis: kept
    engine = make_engine(postgres_url, pool=False)
    with Session(engine) as session, session.begin():
        session.add(JobRow(id="d" * 32, kind="train-power", state="running", backend="rq",
                           params={}, progress={}, cancel_requested=False))  # fmt: skip
    engine.dispose()
    with make_client(postgres_url, redis_url=redis_server.url) as client:
        lost = client.get(f"/api/jobs/{'d' * 32}").json()
        kept = client.get(f"/api/jobs/{queued['id']}").json()
        assert lost["state"] == "failed" and "no longer knows" in lost["error"]
        assert kept["state"] == "queued"
        assert client.post(f"/api/jobs/{queued['id']}/cancel").status_code == 200
