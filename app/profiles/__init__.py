"""Vehicle profiles: the built-in ones shipped in this package, and profile JSON files.

A profile file is the vehicle document of :mod:`app.services.documents`
(``dump_vehicle``). Built-in profiles are JSON files beside this module;
``paper-hexarotor`` is the reference paper's vehicle (Tables 1-6). Every profile, built-in
or file, is validated by :func:`app.services.documents.parse_vehicle`: the CLI, the API
and the simulator accept and refuse the same profiles.

:func:`load_vehicle` reads a path the caller names: for the command line and tests only.
The API never calls it with a client's string (it stores documents).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.core.vehicle import VehicleProfile
from app.services.errors import InvalidInput

MAX_PROFILE_BYTES = 16_000_000


class ProfileError(InvalidInput, ValueError):
    """A profile name that does not exist, or a profile file that cannot be used."""


def builtin_names() -> list[str]:
    """Names of the profiles shipped with FlightMargin."""
    from app.services.vehicles import builtin_names as names

    return names()


def profile_from_dict(data: Any, *, source: str) -> VehicleProfile:
    """Validate and build a profile; every failure names the source and the cause."""
    from app.services.documents import parse_vehicle

    try:
        return parse_vehicle(data, source=source)
    except InvalidInput as exc:
        raise ProfileError(exc.message, location=exc.location, details=exc.details) from None


def builtin_dict(name: str) -> dict[str, Any]:
    """The raw JSON of a built-in profile (including published-only tables)."""
    from app.services.errors import NotFound
    from app.services.vehicles import builtin_document

    try:
        return builtin_document(name)
    except NotFound as exc:
        raise ProfileError(exc.message) from None


def load_vehicle(name_or_path: str | Path) -> VehicleProfile:
    """A built-in profile by name, or a profile JSON file by path."""
    from app.services.documents import load_json_bytes
    from app.services.vehicles import builtin_vehicle

    key = str(name_or_path)
    if key in builtin_names():
        return builtin_vehicle(key)
    path = Path(key)
    if not path.exists():
        raise ProfileError(
            f"no such profile file, and not a built-in profile "
            f"(built-in: {', '.join(builtin_names())})",
            location=(key,),
        )
    if not path.is_file():
        raise ProfileError("not a file", location=(key,))
    if path.stat().st_size > MAX_PROFILE_BYTES:
        raise ProfileError(f"file is larger than {MAX_PROFILE_BYTES} bytes", location=(key,))
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ProfileError(f"cannot read it ({exc.strerror or exc})", location=(key,)) from None
    try:
        data = load_json_bytes(raw, source=key, max_bytes=MAX_PROFILE_BYTES)
    except InvalidInput as exc:
        raise ProfileError(exc.message, location=exc.location) from None
    return profile_from_dict(data, source=key)
