"""docker-compose.yml and the Dockerfile, checked without a Docker engine (none runs here).

The compose file is validated against the Compose Specification schema (the copy Debian's
docker-compose ships), then for the wiring the schema cannot see.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

from tests.servers import missing

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = Path(__file__).resolve().parents[1] / "data" / "deploy" / "compose_spec.json"


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    return data


def test_compose_file_matches_the_compose_specification(compose: dict[str, Any]) -> None:
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft201909Validator(schema).validate(compose)


def test_schema_check_rejects_a_broken_file(compose: dict[str, Any]) -> None:
    schema = json.loads(SCHEMA.read_text())
    broken = json.loads(json.dumps(compose))
    broken["services"]["db"]["healthcheck"]["interval"] = ["not", "a", "duration"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.Draft201909Validator(schema).validate(broken)


def test_services_are_wired(compose: dict[str, Any]) -> None:
    services = compose["services"]
    assert {"app", "db", "redis", "worker", "vehicle"} <= set(services)
    for name, svc in services.items():
        for dep in svc.get("depends_on", {}):
            assert dep in services, f"{name} depends on unknown service {dep}"
    # PostgreSQL keeps its data in a named volume and reports health
    db = services["db"]
    volume = db["volumes"][0].split(":")[0]
    assert volume in compose["volumes"]
    assert "pg_isready" in " ".join(db["healthcheck"]["test"])
    # the app and the worker reach the same database and queue
    for name in ("app", "worker"):
        env = services[name]["environment"]
        assert env["DATABASE_URL"].startswith("postgresql+psycopg://")
        assert "@db:5432/" in env["DATABASE_URL"]
        assert env["REDIS_URL"] == "redis://redis:6379/0"
    # the simulated vehicle keeps MAVLink on loopback by sharing the app's network namespace
    assert services["vehicle"]["network_mode"] == "service:app"
    assert "--url udpout:127.0.0.1:14550" in " ".join(services["vehicle"]["command"])


def test_dockerfile_copies_paths_that_exist() -> None:
    text = (ROOT / "Dockerfile").read_text()
    copied = re.findall(r"^COPY\s+(?!--from)(.+?)\s+\S+$", text, flags=re.MULTILINE)
    assert copied, "the Dockerfile copies nothing"
    for sources in copied:
        for src in sources.split():
            assert (ROOT / src).exists(), f"Dockerfile copies {src}, which is not in the repo"


def test_dockerfile_pins_its_base_and_installs_the_lock() -> None:
    text = (ROOT / "Dockerfile").read_text()
    base = re.search(r"^ARG PYTHON_IMAGE=(\S+)$", text, flags=re.MULTILINE)
    assert base is not None and re.fullmatch(r"python:\d+\.\d+\.\d+-slim-\w+", base.group(1))
    assert "-r requirements.lock" in text and "--no-index" in text
    lock = (ROOT / "requirements.lock").read_text().splitlines()
    pins = [line for line in lock if line and not line.startswith("#")]
    assert pins and all(re.fullmatch(r"[a-z0-9-]+==[\w.]+", p) for p in pins), pins
    names = {p.split("==")[0] for p in pins}
    assert {"fastapi", "numpy", "scikit-fuzzy", "mavsdk", "sqlalchemy", "uvicorn"} <= names
    assert not names & {"pytest", "ruff", "mypy"}, "dev tools are not in the image"


def test_every_service_has_a_health_check_it_can_pass(compose: dict[str, Any]) -> None:
    """The worker inherited the image's HTTP check on :8000, which it never serves."""
    services = compose["services"]
    assert "redis" in " ".join(services["worker"]["healthcheck"]["test"])
    assert services["vehicle"]["healthcheck"] == {"disable": True}
    for name in ("db", "redis"):
        assert services[name]["healthcheck"]["test"]


def _compose_config(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("docker-compose")
    if exe is None:
        missing("docker-compose (Debian's package, for `docker-compose config`)")
    clean = {k: v for k, v in os.environ.items() if k not in ("POSTGRES_PASSWORD",
             "FLIGHTMARGIN_API_TOKEN")}  # fmt: skip
    return subprocess.run(
        [str(exe), "-f", str(ROOT / "docker-compose.yml"), "config", "-q"],
        env={**clean, **env}, capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip


def test_compose_config_passes_with_the_secrets_and_refuses_without() -> None:
    ok = _compose_config({"FLIGHTMARGIN_API_TOKEN": "t0ken", "POSTGRES_PASSWORD": "pw"})
    assert ok.returncode == 0, ok.stderr
    for absent in ("FLIGHTMARGIN_API_TOKEN", "POSTGRES_PASSWORD"):
        env = {"FLIGHTMARGIN_API_TOKEN": "t0ken", "POSTGRES_PASSWORD": "pw"}
        del env[absent]
        refused = _compose_config(env)
        assert refused.returncode != 0 and f"set {absent}" in refused.stderr, refused.stderr
