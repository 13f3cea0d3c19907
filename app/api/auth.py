"""Who may do what: the one rule the REST routes and the WebSockets share.

=================================  ==================================================
``FLIGHTMARGIN_API_TOKEN``         the operator's token: reads and writes
``FLIGHTMARGIN_VIEWER_TOKEN``      a read-only token (dashboards on a wall, auditors)
``FLIGHTMARGIN_PUBLIC_READ=1``     reads need no token (the demo); logged at start-up
=================================  ==================================================

With no operator token the server is open to anyone who reaches it (a machine of one's
own, ``make demo``), and says so in its log. Tokens are compared in constant time, both
of them every time, so that the time taken says nothing about either.

A browser cannot put a header on a WebSocket, so the dashboard passes its token as
``?token=``; and a WebSocket carries no CORS protection, so one whose ``Origin`` is not
this server's (nor a configured CORS origin) is refused whatever it carries: any page in
the operator's browser could otherwise read where the vehicles are.
"""

from __future__ import annotations

import hmac
from enum import Enum
from urllib.parse import urlsplit

from app.api.settings import Settings


class Role(Enum):
    NONE = 0
    VIEWER = 1
    OPERATOR = 2


def _matches(given: bytes, expected: str | None) -> bool:
    if expected is None:
        hmac.compare_digest(given, given)  # the same work as a comparison that fails
        return False
    return hmac.compare_digest(given, expected.encode())


def role_of(given: str | None, settings: Settings) -> Role:
    """The role a presented token (``None``: none presented) gives on this server
    (``FLIGHTMARGIN_PUBLIC_READ`` aside: see :func:`may_read`)."""
    if not settings.api_token:
        return Role.OPERATOR  # an open server: said at start-up
    text = (given or "").encode()
    operator = _matches(text, settings.api_token)
    viewer = _matches(text, settings.viewer_token)
    if operator:
        return Role.OPERATOR
    return Role.VIEWER if viewer else Role.NONE


def may_read(given: str | None, settings: Settings) -> bool:
    return settings.public_read or role_of(given, settings) is not Role.NONE


def origin_allowed(origin: str | None, host: str | None, settings: Settings) -> bool:
    """A browser's WebSocket from this server's own pages or a configured CORS origin;
    clients that send no ``Origin`` (scripts, ``websockets``) are not browsers."""
    if origin is None:
        return True
    if origin in settings.cors_origins:
        return True
    parts = urlsplit(origin)
    return bool(host) and parts.netloc.lower() == (host or "").lower()


def startup_warnings(settings: Settings) -> list[str]:
    """What the server logs at start about who can reach its data."""
    out = []
    if not settings.api_token:
        out.append(
            "FLIGHTMARGIN_API_TOKEN is not set: anyone who reaches this server can read and "
            "change everything (vehicle positions, missions, profiles)"
        )
    elif settings.public_read:
        out.append(
            "FLIGHTMARGIN_PUBLIC_READ=1: every read (vehicle positions, missions, flights) is "
            "open to anyone who reaches this server; writes need the token"
        )
    return out
