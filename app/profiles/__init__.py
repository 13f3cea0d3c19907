"""Vehicle profiles: the built-in ones shipped in this package, and profile JSON files.

A profile file is the JSON form of :class:`app.core.vehicle.VehicleProfile`
(``VehicleProfile.to_dict()``). Built-in profiles are JSON files beside this module;
``paper-hexarotor`` is the reference paper's vehicle (Tables 1-6).
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from app.core.vehicle import VehicleProfile

MAX_PROFILE_BYTES = 5_000_000


class ProfileError(ValueError):
    """A profile name that does not exist, or a profile file that cannot be used."""


def builtin_names() -> list[str]:
    """Names of the profiles shipped with FlightMargin."""
    return sorted(
        p.name.removesuffix(".json")
        for p in resources.files(__name__).iterdir()
        if p.name.endswith(".json")
    )


def profile_from_dict(data: Any, *, source: str) -> VehicleProfile:
    """Validate and build a profile; every failure names the source and the cause."""
    if not isinstance(data, dict):
        raise ProfileError(f"{source}: a vehicle profile must be a JSON object")
    try:
        return VehicleProfile.from_dict(data)
    except KeyError as exc:
        raise ProfileError(f"{source}: missing field {exc.args[0]!r}") from exc
    except (TypeError, ValueError) as exc:
        raise ProfileError(f"{source}: {exc}") from exc


@cache
def _builtin(name: str) -> VehicleProfile:
    text = resources.files(__name__).joinpath(f"{name}.json").read_text(encoding="utf-8")
    return profile_from_dict(json.loads(text), source=f"built-in profile {name!r}")


def builtin_dict(name: str) -> dict[str, Any]:
    """The raw JSON of a built-in profile (including published-only tables)."""
    if name not in builtin_names():
        raise ProfileError(f"no built-in profile {name!r}; known: {', '.join(builtin_names())}")
    text = resources.files(__name__).joinpath(f"{name}.json").read_text(encoding="utf-8")
    data: dict[str, Any] = json.loads(text)
    return data


def load_vehicle(name_or_path: str | Path) -> VehicleProfile:
    """A built-in profile by name, or a profile JSON file by path."""
    key = str(name_or_path)
    if key in builtin_names():
        return _builtin(key)
    path = Path(key)
    if not path.exists():
        raise ProfileError(
            f"{key}: no such profile file, and not a built-in profile "
            f"(built-in: {', '.join(builtin_names())})"
        )
    if path.is_file() and path.stat().st_size > MAX_PROFILE_BYTES:
        raise ProfileError(f"{key}: file is larger than {MAX_PROFILE_BYTES} bytes")
    if not path.is_file():
        raise ProfileError(f"{key}: not a file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ProfileError(f"{key}: cannot read it ({exc.strerror or exc})") from exc
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProfileError(f"{key}: not valid JSON ({exc})") from exc
    return profile_from_dict(data, source=key)
