"""The app around the routes: internal errors, CORS, the dashboard mount, settings."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

import app.api.app as app_module
from app.api.deps import get_runner
from app.api.settings import Settings


def test_an_internal_error_is_a_generic_500_with_an_id(
    app: FastAPI, client: TestClient, caplog: pytest.LogCaptureFixture
) -> None:
    def broken() -> None:
        raise RuntimeError("secret detail /etc/flightmargin")

    app.dependency_overrides[get_runner] = broken
    with caplog.at_level(logging.ERROR, logger="app.api"):
        response = client.get("/api/health")
    assert response.status_code == 500
    body = response.json()
    assert body["error"] == "InternalError" and len(body["error_id"]) == 12
    assert body["error_id"] in body["message"]
    assert "secret" not in response.text and "Traceback" not in response.text
    logged = [r for r in caplog.records if body["error_id"] in r.getMessage()]
    assert logged and logged[0].exc_info is not None  # the traceback stays in the log


def test_cors_only_for_the_configured_origins(
    app: FastAPI, client: TestClient, settings: Settings
) -> None:
    preflight = {
        "Origin": "http://dashboard.test",
        "Access-Control-Request-Method": "POST",
    }
    assert (
        "access-control-allow-origin"
        not in client.options("/api/missions", headers=preflight).headers
    )
    app.state.settings = settings.model_copy(update={"cors_origins": ["http://dashboard.test"]})
    allowed = client.options("/api/missions", headers=preflight)
    assert allowed.headers["access-control-allow-origin"] == "http://dashboard.test"
    other = client.get("/api/health", headers={"Origin": "http://evil.test"})
    assert "access-control-allow-origin" not in other.headers


def test_the_dashboard_is_served_at_the_root_after_the_api(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "index.html").write_text("<html><body>FlightMargin dashboard</body></html>")
    monkeypatch.setattr(app_module, "FRONTEND_DIR", tmp_path)
    bare = TestClient(app_module.create_app())  # no lifespan: static files need no database
    assert "FlightMargin dashboard" in bare.get("/").text
    assert bare.get("/docs").status_code == 200
    assert bare.get("/openapi.json").json()["info"]["title"] == "FlightMargin"


def test_settings_from_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("DATABASE_URL", "postgresql://u@127.0.0.1:5/db")
    monkeypatch.setenv("FLIGHTMARGIN_API_TOKEN", "t0k")
    monkeypatch.setenv("FLIGHTMARGIN_UPLOAD_LIMIT_BYTES", "1234")
    monkeypatch.setenv("FLIGHTMARGIN_CORS_ORIGINS", "http://a.test, http://b.test")
    monkeypatch.setenv("REDIS_URL", "")
    s = Settings()
    assert s.resolved_database_url() == "postgresql+psycopg://u@127.0.0.1:5/db"
    assert s.api_token == "t0k" and s.upload_limit_bytes == 1234 and s.redis_url is None
    assert s.cors_origins == ["http://a.test", "http://b.test"]
    monkeypatch.delenv("DATABASE_URL")
    monkeypatch.setenv("FLIGHTMARGIN_DATA_DIR", str(tmp_path))
    assert Settings().resolved_database_url() == f"sqlite:///{tmp_path.resolve()}/flightmargin.db"
