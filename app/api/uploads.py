"""Reading uploads: multipart files in memory, never a path on the server."""

from __future__ import annotations

import re
from pathlib import PurePosixPath

from fastapi import UploadFile
from starlette.requests import Request

from app.api.errors import BodyTooLarge
from app.services.documents import load_json_bytes
from app.services.errors import InvalidInput

_UNSAFE = re.compile(r"[\x00-\x1f\x7f]")


def clean_filename(name: str | None, default: str) -> str:
    """The last part of a client's file name, for messages and records only."""
    base = PurePosixPath((name or "").replace("\\", "/")).name
    base = _UNSAFE.sub("", base).strip()[:255]
    return base or default


async def read_upload(file: UploadFile, *, default_name: str, limit: int) -> tuple[str, bytes]:
    """``(file name, bytes)`` of an uploaded file; empty or over-limit files are refused."""
    name = clean_filename(file.filename, default_name)
    data = await file.read(limit + 1)
    if len(data) > limit:
        raise BodyTooLarge(limit)
    if not data:
        raise InvalidInput("the file is empty", location=[name])
    return name, data


async def read_json_body(request: Request, *, limit: int, source: str = "request body") -> object:
    """The JSON body, read by the services' loader (depth limit, no NaN, clear errors)."""
    raw = await request.body()
    if len(raw) > limit:
        raise BodyTooLarge(limit)
    if not raw.strip():
        raise InvalidInput("the request body is empty; send a JSON document", location=["body"])
    return load_json_bytes(raw, source=source, max_bytes=limit)
