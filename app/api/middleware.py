"""ASGI middleware whose configuration comes from the settings built in the lifespan."""

from __future__ import annotations

from typing import Any

from starlette.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.errors import BodyTooLarge, error_body, too_large_message


class BodyLimitMiddleware:
    """Refuse request bodies over ``settings.upload_limit_bytes`` with a 413.

    A declared ``Content-Length`` over the limit is refused before anything is read; a
    body without one (chunked) is counted while it arrives, and the parser reading it
    gets :class:`BodyTooLarge`, which the error handlers turn into the same 413.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        settings = getattr(scope["app"].state, "settings", None)
        if settings is None:
            await self.app(scope, receive, send)
            return
        limit = int(settings.upload_limit_bytes)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            await _send_413(send, limit)
            return
        received = 0

        async def counting_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        await self.app(scope, counting_receive, send)


async def _send_413(send: Send, limit: int) -> None:
    import json

    body = json.dumps(error_body(413, too_large_message(limit), location=["body"])).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class SettingsCORSMiddleware:
    """CORS for ``settings.cors_origins`` (none: no CORS headers at all)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._cors: Any = None
        self._origins: tuple[str, ...] | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        app = scope.get("app")
        settings = getattr(app.state, "settings", None) if app is not None else None
        origins = tuple(settings.cors_origins) if settings is not None else ()
        if scope["type"] != "http" or not origins:
            await self.app(scope, receive, send)
            return
        if origins != self._origins:
            self._origins = origins
            self._cors = CORSMiddleware(
                self.app,
                allow_origins=list(origins),
                allow_methods=["*"],
                allow_headers=["*"],
            )
        await self._cors(scope, receive, send)
