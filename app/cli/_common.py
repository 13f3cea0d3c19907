"""Helpers the command modules share: reading input files and documents by flag."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from app.cli import UserError


def read_bytes(path: str, *, label: str, max_bytes: int) -> bytes:
    """A whole input file, at most ``max_bytes``; failures name ``label`` (``--battery x``)."""
    from app.services.errors import PayloadTooLarge

    try:
        if os.path.isdir(path):
            raise UserError(f"{label}: is a directory, not a file")
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise UserError(f"{label}: no such file, cannot read it") from None
    except OSError as exc:
        raise UserError(f"{label}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:
        raise PayloadTooLarge(f"file is larger than {max_bytes} bytes", location=(label,))
    return raw


def read_json(path: str, *, label: str) -> Any:
    from app.services.documents import MAX_DOCUMENT_BYTES, load_json_bytes

    raw = read_bytes(path, label=label, max_bytes=MAX_DOCUMENT_BYTES)
    return load_json_bytes(raw, source=label)


def load_vehicle_arg(name_or_path: str) -> Any:
    """A built-in profile name or a profile file (the one loader: app.profiles)."""
    from app.profiles import load_vehicle

    return load_vehicle(name_or_path)


_HINTS = {
    "is a power model": "use --power-model",
    "is a battery": "use --battery",
    "is a vehicle profile": "use --from",
}


def _with_hint(exc: Any) -> Any:
    """A document of the wrong kind: say which flag takes it."""
    from app.services.errors import InvalidInput

    for start, hint in _HINTS.items():
        if exc.message.startswith(start):
            return InvalidInput(f"{exc.message} ({hint})", location=exc.location)
    return exc


def load_power_model_arg(path: str, *, flag: str = "--power-model") -> Any:
    from app.services.documents import parse_power_model
    from app.services.errors import InvalidInput

    label = f"{flag} {path}"
    try:
        return parse_power_model(read_json(path, label=label), source=label)
    except InvalidInput as exc:
        raise _with_hint(exc) from None


def load_battery_arg(path: str, *, flag: str = "--battery") -> Any:
    from app.services.documents import parse_battery
    from app.services.errors import InvalidInput

    label = f"{flag} {path}"
    try:
        return parse_battery(read_json(path, label=label), source=label)
    except InvalidInput as exc:
        raise _with_hint(exc) from None


def load_mission_arg(path: str) -> Any:
    """A mission file through :func:`app.services.missions.parse_mission`."""
    from app.services.missions import MAX_MISSION_BYTES, parse_mission

    raw = read_bytes(path, label=path, max_bytes=MAX_MISSION_BYTES)
    return parse_mission(raw, filename=Path(path).name)


def finite(value: float | None, flag: str, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> None:  # fmt: skip
    """A float flag must be finite (argparse accepts ``nan`` and ``inf``) and in range."""
    import math

    if value is None:
        return
    if not math.isfinite(value):
        raise UserError(f"{flag} must be a finite number, got {value}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise UserError(f"{flag} must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
    if hi is not None and value > hi:
        raise UserError(f"{flag} must be <= {hi:g}, got {value:g}")
