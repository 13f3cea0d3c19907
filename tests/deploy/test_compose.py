"""docker-compose.yml and the Dockerfile, checked without a Docker engine (none runs here).

The compose file is validated against the Compose Specification schema (the copy Debian's
docker-compose ships), then for the wiring the schema cannot see.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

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
    assert "udpout:127.0.0.1:14550" in services["vehicle"]["command"]


def test_dockerfile_copies_paths_that_exist() -> None:
    text = (ROOT / "Dockerfile").read_text()
    copied = re.findall(r"^COPY\s+(.+?)\s+\S+$", text, flags=re.MULTILINE)
    assert copied, "the Dockerfile copies nothing"
    for sources in copied:
        for src in sources.split():
            assert (ROOT / src).exists(), f"Dockerfile copies {src}, which is not in the repo"
