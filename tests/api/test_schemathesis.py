"""Property-based fuzzing of the app's own OpenAPI document (schemathesis 4), on both
engines: no 5xx, and every response's status, content type and body as documented.

The schema is read from a bare ``create_app()`` (the document needs no database); every
generated request goes to the session's running app, inside the test's rolled-back
transaction (``client`` swaps the session in), so nothing the fuzzer writes is kept.
"""

from __future__ import annotations

from typing import Any

import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis import checks

from app.api.app import create_app

MAX_EXAMPLES = 8

schema = schemathesis.openapi.from_asgi("/openapi.json", create_app())


def without_lifespan(app: FastAPI) -> Any:
    """The app with its lifespan answered here: it already runs once for the session
    (schemathesis' client would start it again, with a second engine and job pool)."""

    async def asgi(scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "lifespan":
            await app(scope, receive, send)
            return
        while True:
            message = await receive()
            if message["type"] == "lifespan.startup":
                await send({"type": "lifespan.startup.complete"})
            elif message["type"] == "lifespan.shutdown":
                await send({"type": "lifespan.shutdown.complete"})
                return

    return asgi


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                           HealthCheck.filter_too_much, HealthCheck.data_too_large],
)  # fmt: skip
def test_the_api_keeps_its_openapi_promises(
    case: schemathesis.Case, app: FastAPI, client: TestClient
) -> None:
    case.call_and_validate(
        app=without_lifespan(app),
        checks=[
            checks.not_a_server_error,
            checks.status_code_conformance,
            checks.content_type_conformance,
            checks.response_schema_conformance,
        ],
    )
