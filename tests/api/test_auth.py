"""Issue 19's auth: with a token set, every read needs a credential (the operator's or a
read-only viewer's) unless FLIGHTMARGIN_PUBLIC_READ=1, writes need the operator's, and the
WebSockets check the token and the Origin (any page in the operator's browser could read
where the vehicles are)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.api.auth import Role, origin_allowed, role_of, startup_warnings
from app.api.settings import Settings
from tests.api.helpers import battery_document

OPERATOR, VIEWER = "op-s3cret", "view-s3cret"
READS = ["/api/vehicles", "/api/missions", "/api/evaluations", "/api/flights", "/api/live",
         "/api/batteries", "/api/power-models", "/api/jobs"]  # fmt: skip


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def secured(app: FastAPI, settings: Settings) -> Iterator[Settings]:
    app.state.settings = settings.model_copy(update={"api_token": OPERATOR, "viewer_token": VIEWER})
    yield app.state.settings
    app.state.settings = settings


def test_every_read_needs_a_credential(client: TestClient, secured: Settings) -> None:
    for path in READS:
        for headers in ({}, _auth("wrong"), {"Authorization": f"Basic {OPERATOR}"}):
            response = client.get(path, headers=headers)
            assert response.status_code == 401, (path, headers, response.text)
            assert response.headers["www-authenticate"] == "Bearer"
        for token in (VIEWER, OPERATOR):
            assert client.get(path, headers=_auth(token)).status_code == 200, (path, token)
    # the dashboard's static files carry no data and stay public (they ask for the token),
    # and so does the health check (compose and load balancers carry no token)
    assert client.get("/").status_code == 200
    assert client.get("/api/health").status_code == 200


def test_a_viewer_reads_but_does_not_write(client: TestClient, secured: Settings) -> None:
    refused = client.post("/api/batteries", json=battery_document(), headers=_auth(VIEWER))
    assert refused.status_code == 403 and "read-only" in refused.text
    ok = client.post("/api/batteries", json=battery_document(), headers=_auth(OPERATOR))
    assert ok.status_code == 201


def test_public_read_opens_reads_only(app: FastAPI, client: TestClient, secured: Settings) -> None:
    app.state.settings = secured.model_copy(update={"public_read": True})
    assert client.get("/api/vehicles").status_code == 200
    write = client.post("/api/batteries", json=battery_document())
    assert write.status_code == 401
    assert any("PUBLIC_READ=1" in w for w in startup_warnings(app.state.settings))


def test_the_role_rule() -> None:
    open_server = Settings(api_token=None)
    assert role_of(None, open_server) is Role.OPERATOR
    assert any("not set" in w for w in startup_warnings(open_server))
    s = Settings(api_token=OPERATOR, viewer_token=VIEWER)
    assert role_of(OPERATOR, s) is Role.OPERATOR
    assert role_of(VIEWER, s) is Role.VIEWER
    assert role_of(None, s) is Role.NONE
    assert role_of("", s) is Role.NONE
    assert role_of(OPERATOR + "x", s) is Role.NONE
    assert role_of(VIEWER, Settings(api_token=OPERATOR)) is Role.NONE  # no viewer configured
    assert startup_warnings(s) == []


def test_origins() -> None:
    s = Settings(cors_origins=["https://ops.example"])
    assert origin_allowed(None, "127.0.0.1:8000", s)  # not a browser
    assert origin_allowed("http://127.0.0.1:8000", "127.0.0.1:8000", s)
    assert origin_allowed("https://ops.example", "127.0.0.1:8000", s)
    assert not origin_allowed("http://evil.example", "127.0.0.1:8000", s)
    assert not origin_allowed("http://127.0.0.1:9999", "127.0.0.1:8000", s)


def _ws_refused(client: TestClient, path: str, **kwargs: object) -> bool:
    try:
        with client.websocket_connect(path, **kwargs):  # type: ignore[arg-type]
            return False
    except WebSocketDisconnect as exc:
        assert exc.code == 1008
        return True


def test_websockets_check_the_origin_even_on_an_open_server(client: TestClient) -> None:
    foreign = {"origin": "http://evil.example"}
    assert _ws_refused(client, "/ws/fleet", headers=foreign)
    assert _ws_refused(client, "/ws/vehicles/1", headers=foreign)
    assert not _ws_refused(client, "/ws/fleet", headers={"origin": "http://testserver"})
    assert not _ws_refused(client, "/ws/fleet")


def test_websockets_need_the_token(client: TestClient, secured: Settings) -> None:
    same = {"origin": "http://testserver"}
    assert _ws_refused(client, "/ws/fleet", headers=same)
    assert _ws_refused(client, "/ws/fleet?token=wrong", headers=same)
    assert not _ws_refused(client, f"/ws/fleet?token={VIEWER}", headers=same)
    assert not _ws_refused(client, "/ws/vehicles/1", headers={**same, **_auth(OPERATOR)})
    # a foreign page holding a stolen token is still refused
    assert _ws_refused(client, f"/ws/fleet?token={OPERATOR}", headers={"origin": "http://x.y"})
