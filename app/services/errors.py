"""Domain errors of the application layer, shared by the CLI and the REST API.

Every error carries a human message and a ``location``: the file (or upload name), the
item and the field, as far as they are known, in that order -- the same places the
parsers name (``("mission.plan", "mission.items[3]", "params[4] (latitude)")``).

How the shells map them:

============================  ===========  =========
error                         CLI exit     HTTP
============================  ===========  =========
:class:`InvalidInput`         2            422
:class:`PayloadTooLarge`      2            413
:class:`NotFound`             2            404
:class:`Conflict`             2            409
anything else (a bug)         3            500
============================  ===========  =========
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class ServiceError(Exception):
    """Base of the domain errors.

    Parameters
    ----------
    message : str
        What is wrong, in the user's terms (flags and fields, never internal names).
    location : iterable of str
        File, item, field (empty parts are dropped).
    details : list of dict, optional
        Further problems found at the same time (each ``{"message", "location"}``), for
        an API body that lists them all.
    """

    status_code = 400

    def __init__(
        self,
        message: str,
        *,
        location: Iterable[str | None] = (),
        details: list[dict[str, Any]] | None = None,
    ) -> None:
        self.message = message
        self.location: tuple[str, ...] = tuple(str(p) for p in location if p)
        self.details: list[dict[str, Any]] = list(details or [])
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{', '.join(self.location)}: {self.message}" if self.location else self.message

    def __reduce__(self) -> tuple[Any, ...]:
        # Raised in a worker process (app.api.compute), it must arrive as itself: the
        # default pickling keeps only str(self) and loses the location and the details.
        return (_rebuild, (type(self), self.message, self.location, self.details, self.__dict__))

    def to_dict(self) -> dict[str, Any]:
        """JSON body of an API error response."""
        out: dict[str, Any] = {
            "error": type(self).__name__,
            "message": self.message,
            "location": list(self.location),
            "detail": str(self),
        }
        if self.details:
            out["details"] = self.details
        return out


class InvalidInput(ServiceError):
    """The input cannot be used (malformed, out of physical bounds, inconsistent)."""

    status_code = 422


class PayloadTooLarge(InvalidInput):
    """The input is larger than the limit for its kind."""

    status_code = 413


class NotFound(ServiceError):
    """A named object (profile, stored document) does not exist."""

    status_code = 404


class Conflict(ServiceError):
    """The operation contradicts stored state (deleting a battery still in use)."""

    status_code = 409


class Unavailable(ServiceError):
    """The server cannot take this now (a capacity limit); another process or later can."""

    status_code = 503


class TooBusy(Unavailable):
    """Too much work already waits (the job queue is full): try again later."""

    status_code = 429
    retry_after_s = 30


def located(exc: Exception, *, source: str) -> InvalidInput:
    """An :class:`InvalidInput` from an adapter's ``ValueError`` that already names a place.

    MissionError/LogError/BatteryTestCsvError messages start with the file name; their
    structured parts are kept when they have them.
    """
    parts = [getattr(exc, "source", "") or source, getattr(exc, "item", None)]
    field = getattr(exc, "field", None)
    if field:
        parts.append(f"field {field}")
    message = str(exc)
    prefix = ", ".join(p for p in parts if p)
    # MissionError's message already starts with its location: strip it, keep it structured.
    if prefix and message.startswith(prefix + ": "):
        message = message[len(prefix) + 2 :]
    elif message.startswith(f"{source}: "):
        message = message[len(source) + 2 :]
    return InvalidInput(message, location=parts)


def _rebuild(
    cls: type[ServiceError],
    message: str,
    location: tuple[str, ...],
    details: list[dict[str, Any]],
    state: dict[str, Any],
) -> ServiceError:
    err = cls.__new__(cls)
    ServiceError.__init__(err, message, location=location, details=details)
    err.__dict__.update(state)
    return err
