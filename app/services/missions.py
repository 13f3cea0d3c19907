"""Missions from uploaded bytes: QGroundControl ``.plan``, ``QGC WPL 110`` text, native JSON.

One entry point, :func:`parse_mission`, for the CLI (a file's bytes) and the API (an
upload). The size is capped by items, not bytes: QGroundControl's indented layout takes
about 550 bytes per waypoint, so a 10,000-waypoint survey is 5.5 MB; the byte cap only
guards memory.
"""

from __future__ import annotations

from typing import Any

from app.core.mission.model import Mission
from app.core.mission.parse import (
    NATIVE_KIND,
    MissionError,
    mission_from_native,
    mission_to_native,
    parse_qgc_plan,
    parse_wpl,
)
from app.db.repositories import MissionRecord
from app.services.documents import (
    MAX_JSON_DEPTH,
    decode_text,
    json_depth,
    parse_json_text,
)
from app.services.errors import InvalidInput, PayloadTooLarge, located

MAX_MISSION_BYTES = 64_000_000
"""Largest mission file (64 MB: 100,000 indented QGroundControl items)."""

MAX_MISSION_ITEMS = 100_000
"""Most items a mission file may hold (complex items' stored items counted)."""

_NOT_MISSIONS = (
    (b"ULog\x01\x12\x35", "a PX4 ULog flight log"),
    (b"\xa3\x95", "an ArduPilot DataFlash binary log"),
    (b"\x89PNG", "a PNG image"),
    (b"PK\x03\x04", "a zip archive"),
)

__all__ = ["MAX_MISSION_BYTES", "MAX_MISSION_ITEMS", "mission_to_native", "parse_mission"]


def _too_many(n: int, max_items: int, filename: str) -> PayloadTooLarge:
    return PayloadTooLarge(
        f"the mission has {n} items, more than the limit of {max_items}", location=(filename,)
    )


def _count_plan_items(data: Any) -> int:
    mission = data.get("mission", data) if isinstance(data, dict) else None
    items = mission.get("items") if isinstance(mission, dict) else None
    if not isinstance(items, list):
        return 0
    n = 0
    for it in items:
        n += 1
        transect = it.get("TransectStyleComplexItem") if isinstance(it, dict) else None
        stored = transect.get("Items") if isinstance(transect, dict) else None
        if isinstance(stored, list):
            n += len(stored)
    return n


def parse_mission(
    raw: bytes,
    *,
    filename: str,
    max_bytes: int = MAX_MISSION_BYTES,
    max_items: int = MAX_MISSION_ITEMS,
) -> Mission:
    """Parse a mission file's bytes, whatever the planner.

    Parameters
    ----------
    raw : bytes
        The file as uploaded (UTF-8, a byte-order mark allowed).
    filename : str
        Name used in messages.

    Returns
    -------
    Mission

    Raises
    ------
    PayloadTooLarge
        More than ``max_bytes`` or ``max_items``.
    InvalidInput
        Anything else, located by file, item and field (``mission.items[3]``,
        ``line 5 (seq 4)``, ``params[4] (latitude)``).
    """
    if len(raw) > max_bytes:
        raise PayloadTooLarge(
            f"the file is {len(raw)} bytes, larger than the {max_bytes} byte limit for a mission",
            location=(filename,),
        )
    for magic, what in _NOT_MISSIONS:
        if raw.startswith(magic):
            raise InvalidInput(
                f"is {what}, not a mission (.plan, .waypoints or native JSON)",
                location=(filename,),
            )
    # Counted on the bytes before any object is built: a 60 MB plan parsed in full took
    # the server to 2.5 GB before its item count refused it. Every item of a plan, native
    # or QGroundControl, simple or inside a complex item, has a "command" key.
    n_commands = raw.count(b'"command"')
    if n_commands > max_items:
        raise _too_many(n_commands, max_items, filename)
    text = decode_text(raw, source=filename)
    body = text.lstrip("\ufeff \t\r\n")
    if not body:
        raise InvalidInput("the file is empty", location=(filename,))
    try:
        if body.startswith("QGC WPL"):
            n = sum(1 for line in body.splitlines()[1:] if line.strip())
            if n > max_items + 1:  # + the home row
                raise _too_many(n, max_items, filename)
            return parse_wpl(body, filename)
        # decoded once and scanned once: the raw bytes' nesting is the text's
        if json_depth(raw) > MAX_JSON_DEPTH:
            raise InvalidInput(
                f"JSON nested deeper than {MAX_JSON_DEPTH} levels: not a mission",
                location=(filename,),
            )
        try:
            data = parse_json_text(body, source=filename)
        except InvalidInput as exc:
            raise InvalidInput(
                exc.message.replace("not valid JSON", "not JSON", 1)
                + " and not a 'QGC WPL 110' waypoint file",
                location=exc.location,
            ) from None
        n = _count_plan_items(data)
        if n > max_items:
            raise _too_many(n, max_items, filename)
        if isinstance(data, dict) and data.get("kind") == NATIVE_KIND:
            return mission_from_native(data, source=filename)
        if isinstance(data, dict) and str(data.get("kind", "")).startswith("flightmargin."):
            raise InvalidInput(
                f"is a {data['kind']} document, not a mission", location=(filename, "field kind")
            )
        return parse_qgc_plan(data, filename)
    except MissionError as exc:
        raise located(exc, source=filename) from None


def parse_for_storage(raw: bytes, *, filename: str) -> MissionRecord:
    """What an upload stores of the file (:class:`app.db.repositories.MissionRecord`),
    computed in a worker process (:mod:`app.api.compute`)."""
    return MissionRecord.of(parse_mission(raw, filename=filename))
