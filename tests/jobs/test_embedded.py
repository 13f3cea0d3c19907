"""Jobs in the embedded process pool: two at once, each the model of a serial run with the
same seed; progress stored as it goes; cancel; unfinished jobs failed on restart."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app.core.power_training import TrainingSettings
from app.db.engine import make_engine
from app.db.models import JobRow
from app.services.batteries import fit_battery
from app.services.documents import dump_battery
from app.services.power_models import train_power
from tests.jobs.conftest import SMALL_TRAINING, wait_for_job, without_timings

DATA = Path(__file__).resolve().parents[1] / "data"
LOG = DATA / "logs" / "ardupilot-copter-mechanical_fail.log"
ULOG = DATA / "logs" / "px4-real-esc_status_log.ulg"
HPPC = DATA / "battery" / "ornl-cell-hppc-25c.csv"
DISCHARGE = DATA / "battery" / "ornl-cell-discharge-1c.csv"


def serial_model(log: Path, *, seed: int) -> dict[str, Any]:
    report = train_power(
        [(log.name, log.read_bytes())],
        settings=TrainingSettings(n_particles=4, n_iterations=2, e_p_lead_s=0.0),
        seed=seed,
    )
    return without_timings(report.model_document())


def start_training(client: Any, log: Path, **form: str) -> dict[str, Any]:
    response = client.post(
        "/api/power-models/train",
        files={"file": (log.name, log.read_bytes())},
        data={**SMALL_TRAINING, **form},
    )
    assert response.status_code == 202, response.text
    assert response.headers["location"] == f"/api/jobs/{response.json()['id']}"
    job: dict[str, Any] = response.json()
    return job


def test_two_trainings_at_once_give_the_serial_models(
    make_client: Callable[..., Any], sqlite_url: str
) -> None:
    with make_client(sqlite_url) as client:
        a = start_training(client, LOG, seed="3", name="a")
        b = start_training(client, LOG, seed="4", name="b")
        seen: list[dict[str, Any]] = []

        def record(job: dict[str, Any]) -> bool:
            seen.append(job["progress"])
            return job["state"] in ("succeeded", "failed", "cancelled")

        done_a = wait_for_job(client, a["id"], until=record)
        done_b = wait_for_job(client, b["id"])
        assert done_a["state"] == "succeeded", done_a["error"]
        assert done_b["state"] == "succeeded", done_b["error"]
        # the two ran at the same time, in two worker processes
        assert done_a["started_at"] < done_b["finished_at"]
        assert done_b["started_at"] < done_a["finished_at"]
        # progress was stored while it ran: PSO iterations of both subsystems, a best cost
        training = [p for p in seen if p.get("stage") == "training"]
        assert {p["subsystem"] for p in training} >= {1, 2}, seen
        assert all(p["best_cost"] > 0 and 0 <= p["fraction"] <= 1 for p in training)
        models = {}
        for job in (done_a, done_b):
            pid = job["result"]["power_model_id"]
            stored = client.get(f"/api/power-models/{pid}").json()
            models[job["id"]] = without_timings(stored["document"])
        assert models[a["id"]] == serial_model(LOG, seed=3)
        assert models[b["id"]] == serial_model(LOG, seed=4)
        assert models[a["id"]] != models[b["id"]]  # the seeds matter, so the check can fail


def test_training_on_a_ulog_and_a_dataflash_log(
    make_client: Callable[..., Any], sqlite_url: str
) -> None:
    with make_client(sqlite_url) as client:
        response = client.post(
            "/api/power-models/train",
            files=[
                ("file", (LOG.name, LOG.read_bytes())),
                ("file", (ULOG.name, ULOG.read_bytes())),
            ],
            data=SMALL_TRAINING,
        )
        assert response.status_code == 202, response.text
        job = wait_for_job(client, response.json()["id"])
        assert job["state"] == "succeeded", job["error"]
        names = [p["name"] for p in job["result"]["report"]["provenance"]["logs"]]
        assert names == [LOG.name, ULOG.name]


def test_fit_job_stores_the_serial_fit(make_client: Callable[..., Any], sqlite_url: str) -> None:
    with make_client(sqlite_url) as client:
        response = client.post(
            "/api/batteries/fit",
            files=[
                ("file", (HPPC.name, HPPC.read_bytes())),
                ("validation", (DISCHARGE.name, DISCHARGE.read_bytes())),
            ],
            data={"cells_series": "3", "name": "ornl-3s"},
        )
        assert response.status_code == 202, response.text
        job = wait_for_job(client, response.json()["id"])
        assert job["state"] == "succeeded", job["error"]
        battery = client.get(f"/api/batteries/{job['result']['battery_id']}").json()
        assert battery["name"] == "ornl-3s" and battery["cells_series"] == 3
        assert "validation" in battery["document"]["fit_stats"]
        serial = fit_battery(
            HPPC.read_bytes(), source=HPPC.name, validation=DISCHARGE.read_bytes(),
            validation_source=DISCHARGE.name, cells_series=3, name="ornl-3s",
        )  # fmt: skip
        assert without_timings(battery["document"]) == without_timings(dump_battery(serial.battery))


def test_cancel_a_running_training(make_client: Callable[..., Any], sqlite_url: str) -> None:
    with make_client(sqlite_url) as client:
        job = start_training(client, LOG, iterations="400", particles="10")
        running = wait_for_job(
            client, job["id"], until=lambda j: j["progress"].get("stage") == "training"
        )
        assert running["state"] == "running"
        cancel = client.post(f"/api/jobs/{job['id']}/cancel")
        assert cancel.status_code == 200 and cancel.json()["cancel_requested"] is True
        final = wait_for_job(client, job["id"], timeout_s=60)
        assert final["state"] == "cancelled" and final["result"] is None
        assert client.get("/api/power-models").json()[-1]["builtin"] is True  # nothing stored
        assert client.post(f"/api/jobs/{job['id']}/cancel").status_code == 409


def test_restart_marks_unfinished_jobs_failed(
    make_client: Callable[..., Any], sqlite_url: str
) -> None:
    with make_client(sqlite_url) as client:
        assert client.get("/api/health").status_code == 200
    engine = make_engine(sqlite_url, pool=False)
    with Session(engine) as session, session.begin():
        for job_id, state in (("a" * 32, "running"), ("b" * 32, "queued"), ("c" * 32, "succeeded")):
            session.add(JobRow(id=job_id, kind="train-power", state=state, params={},
                               progress={"stage": "training"}, cancel_requested=False))  # fmt: skip
    engine.dispose()
    with make_client(sqlite_url) as client:
        running = client.get(f"/api/jobs/{'a' * 32}").json()
        queued = client.get(f"/api/jobs/{'b' * 32}").json()
        done = client.get(f"/api/jobs/{'c' * 32}").json()
    assert running["state"] == "failed" and "server stopped" in running["error"]
    assert "it was running" in running["error"]
    assert queued["state"] == "failed" and "it was queued" in queued["error"]
    assert done["state"] == "succeeded" and done["error"] is None


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc: Linux, as the CI machine)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_killed_servers_workers_die_with_it_and_its_job_stays_failed(tmp_path: Path) -> None:
    """SIGKILL the server while a training runs: its pool workers end within seconds (they
    finished the jobs and flipped them failed -> succeeded), and the restarted server's
    "failed" is the job's last state."""
    from tests.live.procs import ServerProcess

    env = {"DATABASE_URL": f"sqlite:///{tmp_path / 'kill.db'}", "REDIS_URL": "",
           "FLIGHTMARGIN_API_TOKEN": "", "FLIGHTMARGIN_JOB_WORKERS": "2"}  # fmt: skip
    first = ServerProcess(env, tmp_path / "first.log").wait_ready()
    try:
        with first.client() as http:
            resp = http.post(
                "/api/power-models/train",
                files={"file": (LOG.name, LOG.read_bytes())},
                data={"particles": "30", "iterations": "200", "seed": "1"},  # minutes of work
            )
            assert resp.status_code == 202, resp.text
            job_id = resp.json()["id"]
            deadline = time.monotonic() + 120
            while http.get(f"/api/jobs/{job_id}").json()["state"] != "running":
                assert time.monotonic() < deadline, "the job never started"
                time.sleep(0.1)
        workers = [p for p in _children(first.proc.pid) if _alive(p)]
        assert workers, "no worker process under the server"
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(timeout=10)
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in workers):
            assert time.monotonic() < deadline, f"orphaned workers still alive: {workers}"
            time.sleep(0.1)
    finally:
        first.stop()
    second = ServerProcess(env, tmp_path / "second.log").wait_ready()
    try:
        with second.client() as http:
            job = http.get(f"/api/jobs/{job_id}").json()
    finally:
        second.stop()
    assert job["state"] == "failed" and "it was running" in job["error"]
