"""Pieces the resource routers share."""

from __future__ import annotations

from typing import Any

JSON_DOCUMENT = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": {"type": "object", "additionalProperties": True},
            }
        },
    }
}


def document_body(description: str) -> dict[str, Any]:
    """``openapi_extra`` for a route that reads a profile document from the raw body."""
    body = {**JSON_DOCUMENT["requestBody"], "description": description}
    return {"requestBody": body}
