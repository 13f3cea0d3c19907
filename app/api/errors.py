"""Error responses: one JSON shape for every error, and no stack trace for any client.

Every error body is ``{"error", "message", "location", "detail"}`` (plus ``details``
when several problems were found, and ``error_id`` for a 500): the same shape as the
services' :meth:`ServiceError.to_dict`, whose ``location`` names the file, item and field
the parsers found the problem at. A bug becomes a 500 that says only "internal error"
and an id; the traceback goes to the server log under that id.
"""

from __future__ import annotations

import errno
import logging
import uuid
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.services.errors import ServiceError

log = logging.getLogger("app.api")

_HTTP_NAMES = {
    400: "BadRequest",
    401: "Unauthorized",
    403: "Forbidden",
    404: "NotFound",
    405: "MethodNotAllowed",
    409: "Conflict",
    413: "PayloadTooLarge",
    415: "UnsupportedMediaType",
    422: "InvalidInput",
    503: "Unavailable",
}


class ErrorDetail(BaseModel):
    message: str
    location: list[str] = []


class ErrorBody(BaseModel):
    """What every error response carries."""

    model_config = ConfigDict(extra="allow")

    error: str
    message: str
    location: list[str] = []
    detail: str
    details: list[ErrorDetail] | None = None
    error_id: str | None = None


def error_body(
    status: int,
    message: str,
    *,
    location: list[str] | tuple[str, ...] = (),
    details: list[dict[str, Any]] | None = None,
    error: str | None = None,
) -> dict[str, Any]:
    loc = [str(p) for p in location if p not in (None, "")]
    body: dict[str, Any] = {
        "error": error or _HTTP_NAMES.get(status, "Error"),
        "message": message,
        "location": loc,
        "detail": f"{', '.join(loc)}: {message}" if loc else message,
    }
    if details:
        body["details"] = details
    return body


def error_response(
    status: int, message: str, *, headers: dict[str, str] | None = None, **kwargs: Any
) -> JSONResponse:
    return JSONResponse(error_body(status, message, **kwargs), status_code=status, headers=headers)


def too_large_message(limit: int) -> str:
    return (
        f"the request body is larger than the upload limit of {limit} bytes "
        "(FLIGHTMARGIN_UPLOAD_LIMIT_BYTES)"
    )


class BodyTooLarge(StarletteHTTPException):
    """The request body passed the upload limit while it was being received.

    An HTTPException, so that FastAPI's body parsing passes it on instead of turning it
    into a 400 "error parsing the body".
    """

    def __init__(self, limit: int) -> None:
        super().__init__(status_code=413, detail=too_large_message(limit))
        self.limit = limit


# Shown in the OpenAPI document for every operation (schemathesis checks responses
# against it).
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorBody, "description": text}
    for status, text in (
        (400, "a body that cannot be parsed at all"),
        (401, "no token, or not this server's, when one is configured"),
        (403, "a write with the read-only viewer token"),
        (413, "the request body is larger than the upload limit"),
        (507, "the server's storage is full: nothing was stored"),
        (422, "invalid input: what and where (file, item, field)"),
        (500, "internal error: a generic message and an id for the server log"),
    )
}
Responses = dict[int | str, dict[str, Any]]
NOT_FOUND: Responses = {404: {"model": ErrorBody, "description": "no object with this id"}}
CONFLICT: Responses = {409: {"model": ErrorBody, "description": "contradicts stored state"}}
QUEUE_FULL: Responses = {
    429: {"model": ErrorBody, "description": "the job queue is full: retry after Retry-After s"}
}


def _location_of(loc: tuple[Any, ...]) -> list[str]:
    out: list[str] = []
    for part in loc:
        if isinstance(part, int) and out:
            out[-1] = f"{out[-1]}[{part}]"
        else:
            out.append(str(part))
    return out


def is_storage_full(exc: BaseException) -> bool:
    """A full disk or database, from the OS (ENOSPC, EDQUOT), SQLite (SQLITE_FULL) or
    PostgreSQL (SQLSTATE 53100 disk_full), raw or wrapped by SQLAlchemy."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, OSError) and current.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if getattr(current, "sqlstate", None) == "53100":  # psycopg's DiskFull
            return True
        if "database or disk is full" in str(current):  # sqlite3.OperationalError
            return True
        current = getattr(current, "orig", None) or current.__cause__ or current.__context__
    return False


def install(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def _service_error(_request: Request, exc: ServiceError) -> JSONResponse:
        status = int(getattr(exc, "status_code", 400))
        retry = getattr(exc, "retry_after_s", None)
        headers = {"Retry-After": str(retry)} if retry is not None else None
        return JSONResponse(exc.to_dict(), status_code=status, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
        details: list[dict[str, Any]] = [
            {"message": str(e.get("msg", "invalid")), "location": _location_of(tuple(e["loc"]))}
            for e in exc.errors()
        ]
        first = details[0] if details else {"message": "invalid request", "location": []}
        extra = f" (and {len(details) - 1} more problems)" if len(details) > 1 else ""
        return error_response(
            422,
            str(first["message"]) + extra,
            location=first["location"],
            details=details,
            error="InvalidInput",
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return error_response(
            exc.status_code,
            str(exc.detail),
            headers=getattr(exc, "headers", None),
            location=["body"] if isinstance(exc, BodyTooLarge) else [],
        )

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        if is_storage_full(exc):
            log.error("storage full on %s %s: %s", request.method, request.url.path, exc)
            return error_response(
                507,
                "the server's storage is full: nothing of this request was stored; free space "
                "(or raise the database's quota) and send it again",
                error="InsufficientStorage",
            )
        error_id = uuid.uuid4().hex[:12]
        log.error(
            "internal error %s on %s %s", error_id, request.method, request.url.path, exc_info=exc
        )
        body = error_body(
            500,
            f"internal error; quote id {error_id} to the operator (the server log has it)",
            error="InternalError",
        )
        body["error_id"] = error_id
        return JSONResponse(body, status_code=500)
