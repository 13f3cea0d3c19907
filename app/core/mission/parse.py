"""Mission parsers: QGroundControl ``.plan``, ``QGC WPL 110`` text, MAVLink item lists, native JSON.

Every format is first read into MAVLink-like items (command, frame, four parameters,
latitude, longitude, the altitude as the file gives it), then goes through one common path,
:func:`mission_from_items`, which validates, converts altitudes to metres above home,
unrolls DO_JUMP and fills in the positions that autopilots take from the previous item.
So a file from QGroundControl, one from Mission Planner and a mission downloaded from a
vehicle are checked and interpreted the same way.

The parsers are pure: they take text. :func:`read_mission_file` only reads bytes (with a
size limit) and hands them over.

Errors are :class:`MissionError` (a ``ValueError``) whose message names the file, the item
(``mission.items[3]`` for JSON, ``line 5 (seq 4)`` for text) and the field.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.core.mission import commands as cmd
from app.core.mission.model import HomePosition, Mission, MissionItem
from app.core.mission.structure_scan import (
    StructureScanError,
    StructureScanPath,
    structure_scan_path,
)
from app.core.serial import json_safe

MAX_MISSION_BYTES = 64_000_000
"""Largest mission file accepted (64 MB). The real limit is :data:`MAX_FILE_ITEMS`:
QGroundControl's indented layout takes about 550 bytes per item (10,000 waypoints: 5.5 MB)."""

MAX_FILE_ITEMS = 100_000
"""Most items a mission file may hold (complex items' stored items counted)."""

MAX_UNROLLED_ITEMS = 200_000
"""Largest mission after DO_JUMP unrolling; beyond it the jumps are refused as runaway."""

NATIVE_KIND = "flightmargin.mission/1"

MIN_SPEED_MPS = 0.1
"""Slowest positive speed a plan may ask for: below it no navigator holds a path, and the
mission time is the speed's typo, not a plan."""
MAX_SPEED_MPS = 1000.0
MAX_ITEM_TIME_S = 86_400.0
"""Longest hold, loiter or delay of one item (a day): no multirotor hovers longer."""
MAX_ALT_REL_M = 10_000.0
"""Highest altitude above home of a multirotor mission item."""
MAX_LOITER_TURNS = 1000.0
MAX_LOITER_RADIUS_M = 10_000.0

_ALT_TOLERANCE_M = 0.01
_QGC_FIRMWARE = {12: "px4", 3: "ardupilot"}
# QGroundControl AltitudeMode values (QGroundControlQmlGlobal::AltMode).
_QGC_ALTMODE_RELATIVE, _QGC_ALTMODE_AMSL, _QGC_ALTMODE_CALC_TERRAIN, _QGC_ALTMODE_TERRAIN = (
    1,
    2,
    3,
    4,
)


class MissionError(ValueError):
    """A mission that cannot be read or flown, with where the problem is.

    Parameters
    ----------
    message : str
        What is wrong.
    source : str
        File name or origin.
    item : str, optional
        Which item, as the user can find it in the file (``mission.items[3]``,
        ``line 5 (seq 4)``).
    field : str, optional
        Which field of the item (``params[4] (latitude)``, ``alt``).
    """

    def __init__(
        self, message: str, *, source: str = "", item: str | None = None, field: str | None = None
    ) -> None:
        self.source = source
        self.item = item
        self.field = field
        where = [w for w in (source, item, None if field is None else f"field {field}") if w]
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


# ----------------------------------------------------------------------------- reading


def read_mission_file(path: str | Path, *, max_bytes: int = MAX_MISSION_BYTES) -> Mission:
    """Read a mission file (at most ``max_bytes``) and parse it with :func:`parse_mission_text`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise MissionError(f"cannot read the file: {exc.strerror or exc}", source=str(p)) from exc
    if len(raw) > max_bytes:
        raise MissionError(
            f"file is larger than the {max_bytes} byte limit for a mission", source=p.name
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MissionError(
            f"not a text file (byte {exc.start} is not UTF-8)", source=p.name
        ) from exc
    return parse_mission_text(text, p.name)


def parse_mission_text(text: str, filename: str) -> Mission:
    """Parse a mission from its text, whatever the planner: dispatch on the content.

    ``QGC WPL <version>`` on the first line means Mission Planner / MAVLink text; JSON
    with ``"kind": "flightmargin.mission/1"`` the native form; other JSON a QGroundControl
    plan (``.plan`` or the older ``.mission``).

    Raises
    ------
    MissionError
    """
    if len(text) > MAX_MISSION_BYTES:
        raise MissionError(
            f"mission text is larger than the {MAX_MISSION_BYTES} character limit",
            source=filename,
        )
    body = text.lstrip("\ufeff \t\r\n")
    if not body:
        raise MissionError("the file is empty", source=filename)
    if body.startswith("QGC WPL"):
        return parse_wpl(body, filename)
    try:
        data = json.loads(body)
    except json.JSONDecodeError as exc:
        raise MissionError(
            f"not JSON ({exc.msg} at line {exc.lineno} column {exc.colno}) and not a "
            "'QGC WPL 110' waypoint file",
            source=filename,
        ) from exc
    if isinstance(data, dict) and data.get("kind") == NATIVE_KIND:
        return mission_from_native(data, source=filename)
    return parse_qgc_plan(data, filename)


# ----------------------------------------------------------------------------- helpers


def _num(value: Any, *, source: str, item: str, field: str, allow_null: bool = True) -> float:
    """A JSON/text number as float; ``null`` becomes NaN (MAVLink's "unchanged")."""
    if value is None and allow_null:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MissionError(
            f"expected a number, got {value!r}", source=source, item=item, field=field
        )
    return float(value)


def _int(value: Any, *, source: str, item: str, field: str) -> int:
    f = _num(value, source=source, item=item, field=field, allow_null=False)
    if not math.isfinite(f) or f != int(f):
        raise MissionError(
            f"expected an integer, got {value!r}", source=source, item=item, field=field
        )
    return int(f)


def _check_home(home: HomePosition, source: str, where: str) -> None:
    for name, value, limit in (
        ("latitude", home.lat_deg, 90.0),
        ("longitude", home.lon_deg, 180.0),
    ):
        if not (math.isfinite(value) and abs(value) <= limit):
            raise MissionError(
                f"home {name} {value!r} is not a finite value within +/-{limit:g} deg",
                source=source,
                item=where,
                field=name,
            )
    if home.alt_amsl_m is not None and not math.isfinite(home.alt_amsl_m):
        raise MissionError(
            f"home altitude {home.alt_amsl_m!r} is not finite",
            source=source,
            item=where,
            field="altitude",
        )


# ----------------------------------------------------------------------------- common path


def mission_from_items(
    items: Sequence[MissionItem],
    home: HomePosition,
    *,
    cruise_speed_mps: float | None = None,
    hover_speed_mps: float | None = None,
    source: str = "vehicle",
    warnings: Sequence[str] = (),
    labels: Sequence[str] | None = None,
    file_format: str = "mavlink-items",
    firmware: str = "",
) -> Mission:
    """Validate MAVLink mission items and build the :class:`Mission` every parser returns.

    Parameters
    ----------
    items : sequence of MissionItem, length N
        As transmitted or stored: ``source_index`` is the sequence number (home = 0,
        first item = 1; for a PX4 download add 1 to ``seq``), ``alt_rel_m`` holds the
        item's z *in its own frame* (AMSL for frame 0, above home for frame 3, above terrain
        for frame 10), latitude/longitude 0/0 means "where the vehicle is". DO_JUMP
        targets (param 1) refer to ``source_index``.
    home : HomePosition
        Planned home. Latitude = longitude = 0 means unknown: the first item with a
        position takes its place, with a warning.
    cruise_speed_mps, hover_speed_mps : float, optional
        Speeds the planner stored (QGroundControl: ``hoverSpeed`` is the multirotor speed).
    source : str
        Name for messages.
    warnings : sequence of str
        Warnings already found by the format parser.
    labels : sequence of str, length N, optional
        How to name each item in messages (default ``item <k> (seq <source_index>)``).

    Returns
    -------
    Mission
        Items in flight order: DO_JUMP unrolled (the DO_JUMP items removed), altitudes
        relative to home, positions filled in (non-positional items carry the position
        where the vehicle executes them), nothing after the first LAND / RTL / LOITER_UNLIM.

    Raises
    ------
    MissionError
        No items, bad coordinates, altitude below home, no navigation item, an infinite or
        dangling DO_JUMP, an unsupported frame.
    """
    warn: list[str] = list(warnings)
    if len(items) == 0:
        raise MissionError("the mission has no items", source=source, field="items")
    if len(items) > MAX_FILE_ITEMS:
        raise MissionError(
            f"the mission has {len(items)} items, more than the limit of {MAX_FILE_ITEMS}",
            source=source,
            field="items",
        )
    names = (
        list(labels)
        if labels is not None
        else [f"item {k} (seq {it.source_index})" for k, it in enumerate(items)]
    )

    if home.lat_deg == 0.0 and home.lon_deg == 0.0:
        first = next(
            (
                it
                for it in items
                if it.command in cmd.POSITIONAL
                and math.isfinite(it.lat_deg)
                and math.isfinite(it.lon_deg)
                and not (it.lat_deg == 0.0 and it.lon_deg == 0.0)
            ),
            None,
        )
        if first is None:
            raise MissionError(
                "home is at latitude = longitude = 0 (unknown) and no item has a position",
                source=source,
                field="home",
            )
        home = HomePosition(first.lat_deg, first.lon_deg, None)
        warn.append(
            "home position is 0/0 (unknown): the first positioned item "
            f"({first.lat_deg:.7f}, {first.lon_deg:.7f}) is used as home, ground at its level"
        )
    else:
        _check_zero_positions(items, names, source, warn)
    _check_home(home, source, "home")

    terrain_items: list[int] = []
    checked: list[MissionItem] = []
    for k, it in enumerate(items):
        where = names[k]
        command = int(it.command)
        frame = cmd.FRAME_ALIASES.get(int(it.frame), int(it.frame))
        if command not in cmd.KNOWN:
            warn.append(
                f"{where}: unknown command {command} ignored (no effect on the path assumed)"
            )
        _check_times_and_speeds(it, command, source, where)
        if command == cmd.DO_JUMP:
            repeat = it.params[1]
            if not math.isfinite(repeat) or repeat < 0:
                raise MissionError(
                    f"DO_JUMP repeats forever (repeat count {repeat:g}): the mission never ends",
                    source=source,
                    item=where,
                    field="param2 (repeat count)",
                )
        lat, lon, alt = it.lat_deg, it.lon_deg, it.alt_rel_m
        if command in cmd.POSITIONAL:
            for name, value, limit in (("latitude", lat, 90.0), ("longitude", lon, 180.0)):
                if not (math.isfinite(value) and abs(value) <= limit):
                    raise MissionError(
                        f"{name} {value!r} is not a finite value within +/-{limit:g} deg",
                        source=source,
                        item=where,
                        field=name,
                    )
            if command == cmd.NAV_LAND:
                alt = 0.0  # lands on the ground whatever z says
            else:
                if not math.isfinite(alt):
                    raise MissionError(
                        f"altitude {alt!r} is not a finite number",
                        source=source,
                        item=where,
                        field="altitude",
                    )
                if frame == cmd.FRAME_GLOBAL:
                    if home.alt_amsl_m is None:
                        raise MissionError(
                            f"altitude {alt:g} m is above mean sea level but the home altitude is "
                            "unknown",
                            source=source,
                            item=where,
                            field="altitude",
                        )
                    alt = alt - home.alt_amsl_m
                elif frame == cmd.FRAME_GLOBAL_TERRAIN_ALT:
                    terrain_items.append(it.source_index)
                elif frame == cmd.FRAME_MISSION:
                    warn.append(
                        f"{where}: frame 2 (MISSION) on a positional item: altitude taken as "
                        "relative to home"
                    )
                elif frame != cmd.FRAME_GLOBAL_RELATIVE_ALT:
                    raise MissionError(
                        f"frame {it.frame} is not supported for a positional item (use 0, 3 or 10)",
                        source=source,
                        item=where,
                        field="frame",
                    )
                if alt < -_ALT_TOLERANCE_M:
                    raise MissionError(
                        f"altitude {alt:.1f} m is below home",
                        source=source,
                        item=where,
                        field="altitude",
                    )
                if alt > MAX_ALT_REL_M:
                    raise MissionError(
                        f"altitude {alt:.6g} m above home is beyond a multirotor's "
                        f"{MAX_ALT_REL_M:g} m",
                        source=source,
                        item=where,
                        field="altitude",
                    )
        checked.append(
            replace(it, command=command, frame=frame, lat_deg=lat, lon_deg=lon, alt_rel_m=alt)
        )
    splines = [it.source_index for it in checked if it.command == cmd.NAV_SPLINE_WAYPOINT]
    if splines:
        warn.append(
            f"spline waypoints at seq {', '.join(str(s) for s in splines[:10])}: flown as "
            "straight legs (the curve is a little longer)"
        )
    if terrain_items:
        warn.append(
            "terrain-relative altitudes (frame 10) at seq "
            + ", ".join(str(s) for s in terrain_items[:10])
            + (" ..." if len(terrain_items) > 10 else "")
            + ": terrain is unknown here, so it is taken as flat at the home level"
        )
    if not any(it.command in cmd.NAVIGATION for it in checked):
        raise MissionError(
            "the mission has no navigation item (waypoint, takeoff, loiter, land, RTL)",
            source=source,
            field="items",
        )

    flown, jumps = _unroll_jumps(checked, names, source)
    flown = _truncate_after_end(flown, warn)
    flown = _fill_positions(flown, home)

    for name, speed in (("cruise speed", cruise_speed_mps), ("hover speed", hover_speed_mps)):
        if speed is not None and not (
            math.isfinite(speed) and MIN_SPEED_MPS <= speed <= MAX_SPEED_MPS
        ):
            raise MissionError(
                f"{name} {speed!r} m/s must be a number from {MIN_SPEED_MPS:g} to "
                f"{MAX_SPEED_MPS:g} m/s",
                source=source,
                field=name,
            )

    return Mission(
        home=home,
        items=tuple(flown),
        cruise_speed_mps=cruise_speed_mps,
        hover_speed_mps=hover_speed_mps,
        source=source,
        warnings=tuple(warn),
        file_format=file_format,
        firmware=firmware,
        n_file_items=len(items),
        jumps_unrolled=jumps,
    )


def _check_zero_positions(
    items: Sequence[MissionItem], names: Sequence[str], source: str, warn: list[str]
) -> None:
    """Latitude = longitude = 0 means "where the vehicle is" (MAVLink), which is right for a
    take-off, a land or a loiter, but a waypoint's purpose is a position: with a real home,
    waypoints at 0/0 are a planner that wrote no coordinates, and all of them at 0/0 is a
    mission that would be evaluated as never leaving home (a wrong GO)."""
    waypoints = [
        k for k, it in enumerate(items) if it.command in (cmd.NAV_WAYPOINT, cmd.NAV_SPLINE_WAYPOINT)
    ]
    at_zero = [k for k in waypoints if items[k].lat_deg == 0.0 and items[k].lon_deg == 0.0]
    if not at_zero:
        return
    if len(at_zero) == len(waypoints):
        raise MissionError(
            f"every waypoint ({len(waypoints)}) is at latitude = longitude = 0 while home is a "
            "real position: the file has no waypoint coordinates",
            source=source,
            item=names[at_zero[0]],
            field="latitude",
        )
    shown = ", ".join(names[k] for k in at_zero[:5]) + (" ..." if len(at_zero) > 5 else "")
    warn.append(
        f"{len(at_zero)} waypoint(s) at latitude = longitude = 0 ({shown}): flown as "
        "'stay where the vehicle is', as MAVLink reads 0/0"
    )


# Commands whose param1 is a time in seconds that must not be negative.
_TIME_PARAM1 = {
    cmd.NAV_WAYPOINT: "param1 (hold time, s)",
    cmd.NAV_SPLINE_WAYPOINT: "param1 (hold time, s)",
    cmd.NAV_LOITER_TIME: "param1 (loiter time, s)",
    cmd.CONDITION_DELAY: "param1 (delay, s)",
}


def _check_times_and_speeds(it: MissionItem, command: int, source: str, where: str) -> None:
    """A negative hold, loiter or delay time, or a negative speed, is not a plan: refused."""
    field = _TIME_PARAM1.get(command)
    if field is not None:
        value = it.params[0]
        if math.isinf(value) or value < 0:
            raise MissionError(
                f"{value:g} s is not a time: it must be >= 0", source=source, item=where,
                field=field,
            )  # fmt: skip
        if value > MAX_ITEM_TIME_S:
            raise MissionError(
                f"{value:g} s is longer than any multirotor hovers (at most {MAX_ITEM_TIME_S:g} s)",
                source=source, item=where, field=field,
            )  # fmt: skip
    if command == cmd.NAV_DELAY:
        value = it.params[0]
        if math.isinf(value) or (value < 0 and value != -1) or value > MAX_ITEM_TIME_S:
            raise MissionError(
                f"delay {value:g} s must be 0-{MAX_ITEM_TIME_S:g} s (or -1 for a time of day)",
                source=source, item=where, field="param1 (delay, s)",
            )  # fmt: skip
    if command == cmd.NAV_LOITER_TURNS:
        turns, radius = it.params[0], it.params[2]
        # NaN is MAVLink's "unset"; the legs fly an unset count as none.
        if not math.isnan(turns) and not 0 <= turns <= MAX_LOITER_TURNS:
            raise MissionError(
                f"{turns:g} turns must be 0-{MAX_LOITER_TURNS:g}", source=source, item=where,
                field="param1 (turns)",
            )  # fmt: skip
        if not math.isnan(radius) and not abs(radius) <= MAX_LOITER_RADIUS_M:
            raise MissionError(
                f"loiter radius {radius:g} m is beyond {MAX_LOITER_RADIUS_M:g} m",
                source=source, item=where, field="param3 (radius, m)",
            )  # fmt: skip
    if command == cmd.DO_CHANGE_SPEED:
        value = it.params[1]
        # MAVLink: -1 "no change", -2 "return to default"; other negatives are nonsense.
        if math.isinf(value) or (value < 0 and value not in (-1.0, -2.0)):
            raise MissionError(
                f"speed {value:g} m/s must be >= 0 (or -1 for no change, -2 for the default)",
                source=source, item=where, field="param2 (speed, m/s)",
            )  # fmt: skip
        if value > MAX_SPEED_MPS or 0 < value < MIN_SPEED_MPS:
            raise MissionError(
                f"speed {value:g} m/s is not a multirotor's ({MIN_SPEED_MPS:g}-{MAX_SPEED_MPS:g} "
                "m/s, 0 or -2 for the default, -1 for no change)", source=source, item=where,
                field="param2 (speed, m/s)",
            )  # fmt: skip


def _unroll_jumps(
    items: list[MissionItem], names: list[str], source: str
) -> tuple[list[MissionItem], int]:
    """Execute DO_JUMPs as the autopilot does: each jumps ``param2`` times, then falls through."""
    seq_to_pos: dict[int, int] = {}
    for pos, it in enumerate(items):
        seq_to_pos.setdefault(it.source_index, pos)
    counters: dict[int, int] = {}
    out: list[MissionItem] = []
    jumps = 0
    pos = 0
    # Recursive by nature (the next position depends on every counter so far).
    while pos < len(items):
        it = items[pos]
        if it.command != cmd.DO_JUMP:
            out.append(it)
            if len(out) > MAX_UNROLLED_ITEMS:
                raise MissionError(
                    f"DO_JUMP unrolling exceeds {MAX_UNROLLED_ITEMS} items",
                    source=source,
                    item=names[pos],
                )
            pos += 1
            continue
        target = it.params[0]
        if not math.isfinite(target) or int(target) not in seq_to_pos:
            raise MissionError(
                f"DO_JUMP target {target:g} is not an item of this mission",
                source=source,
                item=names[pos],
                field="param1 (target)",
            )
        done = counters.get(pos, 0)
        if done < int(it.params[1]):
            counters[pos] = done + 1
            jumps += 1
            pos = seq_to_pos[int(target)]
        else:
            pos += 1
    return out, jumps


def _truncate_after_end(items: list[MissionItem], warn: list[str]) -> list[MissionItem]:
    """Stop at the first LAND, RTL or LOITER_UNLIM: the autopilot does not go on from there."""
    enders = {cmd.NAV_LAND, cmd.NAV_RETURN_TO_LAUNCH, cmd.NAV_LOITER_UNLIM, cmd.NAV_VTOL_LAND}
    for k, it in enumerate(items):
        if it.command in enders:
            rest = items[k + 1 :]
            if any(r.command in cmd.NAVIGATION for r in rest):
                warn.append(
                    f"seq {it.source_index} (command {it.command}) ends the flight; the "
                    f"{len(rest)} item(s) after it are not evaluated"
                )
            if it.command == cmd.NAV_LOITER_UNLIM:
                warn.append(
                    f"seq {it.source_index} loiters until the pilot intervenes: the evaluation "
                    "ends on arrival there, without landing"
                )
            return items[: k + 1]
    return items


def _fill_positions(items: list[MissionItem], home: HomePosition) -> list[MissionItem]:
    """lat = lon = 0 means 'here'; non-positional items carry the current position."""
    lat, lon, alt = home.lat_deg, home.lon_deg, 0.0
    out = []
    for it in items:  # sequential: each position depends on the previous one
        if it.command in cmd.POSITIONAL:
            if not (it.lat_deg == 0.0 and it.lon_deg == 0.0):
                lat, lon = it.lat_deg, it.lon_deg
            alt = it.alt_rel_m
            out.append(replace(it, lat_deg=lat, lon_deg=lon))
        elif it.command == cmd.NAV_RETURN_TO_LAUNCH:
            lat, lon, alt = home.lat_deg, home.lon_deg, 0.0
            out.append(replace(it, lat_deg=lat, lon_deg=lon, alt_rel_m=alt))
        else:
            out.append(replace(it, lat_deg=lat, lon_deg=lon, alt_rel_m=alt))
    return out


# ----------------------------------------------------------------------------- QGC WPL


_WPL_COLUMNS = (
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "latitude",
    "longitude",
    "altitude",
    "autocontinue",
)


def mission_from_dataflash_cmd(rows: Sequence[Mapping[str, Any]], filename: str) -> Mission:
    """The mission an ArduPilot DataFlash log carries as CMD messages.

    ``rows``: ``metadata["mission_cmd"]`` of :func:`app.logs.dataflash.load_dataflash` (``seq``,
    ``command``, ``params`` (4), ``lat_deg``, ``lon_deg``, ``alt_m``, ``frame``), item 0 home
    (altitude AMSL). Written as the ``QGC WPL 110`` rows they are and read by
    :func:`parse_wpl`, so every check of a waypoint file applies; a missing parameter (3.x
    logs ``Prm1`` only) is 0, an item without a frame is relative to home (frame 3), the
    frame ArduPilot's ground stations upload.
    """

    def num(x: Any) -> float:
        v = float(x) if x is not None else math.nan
        return v if math.isfinite(v) else 0.0

    lines = ["QGC WPL 110"]
    for r in rows:
        seq = int(r["seq"])
        params = [num(p) for p in list(r.get("params") or [])[:4]]
        params += [0.0] * (4 - len(params))
        frame = r.get("frame")
        frame = 0 if seq == 0 else (3 if frame is None else int(frame))
        lines.append("\t".join(str(v) for v in (
            seq, 0, frame, int(r["command"]), *params,
            num(r.get("lat_deg")), num(r.get("lon_deg")), num(r.get("alt_m")), 1,
        )))  # fmt: skip
    return parse_wpl("\n".join(lines) + "\n", filename)


def parse_wpl(text: str, filename: str) -> Mission:
    """Parse Mission Planner / MAVLink ``QGC WPL 110`` text.

    Tab- or space-separated, CRLF or LF. Row seq 0 is home (frame 0, altitude AMSL);
    a file that starts at seq 1 has no home, and the first positioned item takes its place.
    """
    lines = text.splitlines()
    header = lines[0].strip()
    warn: list[str] = []
    m = re.fullmatch(r"QGC WPL (\d+)", header)
    if m is None:
        raise MissionError(
            f"first line {header!r} is not 'QGC WPL 110'", source=filename, item="line 1"
        )
    if m.group(1) != "110":
        warn.append(f"waypoint file version {m.group(1)} read as version 110")
    rows: list[tuple[int, list[float]]] = []
    for lineno, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields:
            continue
        where = f"line {lineno}"
        if len(fields) != len(_WPL_COLUMNS):
            raise MissionError(
                f"expected {len(_WPL_COLUMNS)} tab- or space-separated columns, "
                f"found {len(fields)}",
                source=filename,
                item=where,
            )
        values = []
        for col, raw in zip(_WPL_COLUMNS, fields, strict=True):
            try:
                values.append(float(raw))
            except ValueError:
                raise MissionError(
                    f"{raw!r} is not a number", source=filename, item=where, field=col
                ) from None
        rows.append((lineno, values))
    if not rows:
        raise MissionError("the mission has no items", source=filename, field="items")

    home = HomePosition(0.0, 0.0, None)
    if int(rows[0][1][0]) == 0:
        _, h = rows.pop(0)
        home = HomePosition(h[8], h[9], None if h[8] == 0.0 and h[9] == 0.0 else h[10])
    else:
        warn.append("no home row (seq 0): the first positioned item is used as home")
    items: list[MissionItem] = []
    labels: list[str] = []
    for lineno, v in rows:
        where = f"line {lineno} (seq {int(v[0])})"
        for col, idx in (("seq", 0), ("frame", 2), ("command", 3)):
            if not math.isfinite(v[idx]) or v[idx] != int(v[idx]):
                raise MissionError(
                    f"{v[idx]!r} is not an integer", source=filename, item=where, field=col
                )
        items.append(
            MissionItem(
                source_index=int(v[0]),
                command=int(v[3]),
                frame=int(v[2]),
                params=(v[4], v[5], v[6], v[7]),
                lat_deg=v[8],
                lon_deg=v[9],
                alt_rel_m=v[10],
                autocontinue=bool(v[11]),
            )
        )
        labels.append(where)
    return mission_from_items(
        items, home, source=filename, warnings=warn, labels=labels, file_format="qgc-wpl"
    )


# ----------------------------------------------------------------------------- QGC .plan


def parse_qgc_plan(data: Any, filename: str) -> Mission:
    """Parse a QGroundControl plan (``.plan``, or the older ``.mission`` layout) from its JSON.

    SimpleItems (v2 ``params`` of 7, or v1 ``param1..4`` + ``coordinate``), survey and
    CorridorScan ComplexItems through their stored ``TransectStyleComplexItem.Items``.
    A StructureScan stores no items: its path is regenerated as QGroundControl builds it
    (:mod:`app.core.mission.structure_scan`), with a warning. ``hoverSpeed`` is the multirotor
    speed and ``cruiseSpeed`` the fixed-wing one.
    """
    if not isinstance(data, dict):
        raise MissionError("JSON is not an object: not a QGroundControl plan", source=filename)
    warn: list[str] = []
    if "mission" in data:
        mission = data["mission"]
        prefix = "mission."
    elif "items" in data:
        mission = data  # QGC .mission files (before .plan) keep items at the top level
        prefix = ""
    else:
        raise MissionError(
            "no 'mission' section: not a QGroundControl plan", source=filename, field="mission"
        )
    if not isinstance(mission, dict):
        raise MissionError("'mission' is not an object", source=filename, field="mission")
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise MissionError(
            "'items' is missing or not a list", source=filename, field=f"{prefix}items"
        )
    if not raw_items:
        raise MissionError("the mission has no items", source=filename, field=f"{prefix}items")
    home = _qgc_home(mission.get("plannedHomePosition"), filename, f"{prefix}plannedHomePosition")
    firmware = _QGC_FIRMWARE.get(mission.get("firmwareType"), "")  # type: ignore[arg-type]
    vehicle_type = mission.get("vehicleType")
    if vehicle_type in (1, 19, 20, 21, 22, 23, 24, 25):  # fixed wing and VTOLs
        warn.append(f"plan is for MAV_TYPE {vehicle_type}, evaluated as a multirotor")

    speeds: dict[str, float | None] = {}
    for key in ("cruiseSpeed", "hoverSpeed"):
        value = mission.get(key)
        speeds[key] = (
            None
            if value is None
            else _num(value, source=filename, item=f"{prefix}{key}", field=key, allow_null=False)
        )

    items: list[MissionItem] = []
    labels: list[str] = []
    for i, it in enumerate(raw_items):
        where = f"{prefix}items[{i}]"
        if not isinstance(it, dict):
            raise MissionError("item is not an object", source=filename, item=where)
        kind = it.get("type")
        if kind == "ComplexItem":
            ctype = it.get("complexItemType")
            transect = it.get("TransectStyleComplexItem")
            stored = transect.get("Items") if isinstance(transect, dict) else None
            if (
                ctype in ("survey", "CorridorScan", "StructureScan")
                and isinstance(stored, list)
                and stored
            ):
                for j, sub in enumerate(stored):
                    sub_where = f"{where}.TransectStyleComplexItem.Items[{j}]"
                    items.append(_qgc_simple(sub, filename, sub_where, len(items) + 1))
                    labels.append(sub_where)
            elif ctype == "StructureScan":
                items_before = len(items)
                scan = _qgc_structure_scan(it, filename, where, len(items) + 1)
                items.extend(scan.items)
                labels.extend(
                    f"{where} (StructureScan, generated item {j})" for j in range(len(scan.items))
                )
                alts = [f"{a:g}" for a in scan.layer_alt_m]
                alts = alts if len(alts) <= 6 else [*alts[:3], "...", alts[-1]]
                warn.append(
                    f"{where}: StructureScan path generated by FlightMargin, not stored by "
                    f"QGroundControl: {len(scan.flight_lat_deg)} vertices offset "
                    f"{scan.distance_to_surface_m:g} m outward, {len(scan.layer_alt_m)} layer(s) "
                    f"at {', '.join(alts)} m, "
                    f"{scan.n_waypoints} waypoints (seq {items_before + 1}-{len(items)}); "
                    "check it against QGroundControl's plan view"
                )
                warn.extend(f"{where}: {w}" for w in scan.warnings)
            elif ctype in ("survey", "CorridorScan"):
                raise MissionError(
                    f"{ctype} has no stored TransectStyleComplexItem.Items: save it again with a "
                    "recent QGroundControl",
                    source=filename,
                    item=where,
                    field="TransectStyleComplexItem.Items",
                )
            else:
                raise MissionError(
                    f"complex item {ctype!r} is not supported (multirotor missions only)",
                    source=filename,
                    item=where,
                    field="complexItemType",
                )
        elif kind in ("SimpleItem", "MissionItem", "missionItem") or (
            kind is None and "command" in it
        ):
            items.append(_qgc_simple(it, filename, where, len(items) + 1))
            labels.append(where)
        else:
            raise MissionError(
                f"unknown item type {kind!r}", source=filename, item=where, field="type"
            )
    return mission_from_items(
        items,
        home,
        cruise_speed_mps=speeds["cruiseSpeed"],
        hover_speed_mps=speeds["hoverSpeed"],
        source=filename,
        warnings=warn,
        labels=labels,
        file_format="qgc-plan",
        firmware=firmware,
    )


def _qgc_structure_scan(
    it: dict[str, Any], source: str, where: str, first_seq: int
) -> StructureScanPath:
    """Regenerate a StructureScan's items (the file stores none); see :mod:`.structure_scan`."""
    try:
        return structure_scan_path(it, first_seq=first_seq)
    except StructureScanError as exc:
        raise MissionError(
            f"StructureScan cannot be generated: {exc}", source=source, item=where, field=exc.field
        ) from exc


def _qgc_home(value: Any, source: str, field: str) -> HomePosition:
    if value is None:
        return HomePosition(0.0, 0.0, None)
    if isinstance(value, dict):  # v1: a whole mission item with "coordinate"
        value = value.get("coordinate")
    if not isinstance(value, list) or len(value) < 2:
        raise MissionError("expected [latitude, longitude, altitude]", source=source, field=field)
    lat = _num(value[0], source=source, item="home", field=f"{field}[0]", allow_null=False)
    lon = _num(value[1], source=source, item="home", field=f"{field}[1]", allow_null=False)
    alt = (
        _num(value[2], source=source, item="home", field=f"{field}[2]")
        if len(value) > 2
        else math.nan
    )
    home = HomePosition(lat, lon, alt if math.isfinite(alt) else None)
    _check_home(home, source, field)
    return home


def _qgc_simple(it: Any, source: str, where: str, position: int) -> MissionItem:
    if not isinstance(it, dict):
        raise MissionError("item is not an object", source=source, item=where)
    command = _int(it.get("command"), source=source, item=where, field="command")
    frame = _int(
        it.get("frame", cmd.FRAME_GLOBAL_RELATIVE_ALT), source=source, item=where, field="frame"
    )
    if "params" in it:
        params = it["params"]
        if not isinstance(params, list) or len(params) != 7:
            raise MissionError(
                "expected a list of 7 params", source=source, item=where, field="params"
            )
        p = [_num(v, source=source, item=where, field=f"params[{k}]") for k, v in enumerate(params)]
        nulls = [v is None for v in params[4:7]]
        lat_field, lon_field, alt_field = (
            "params[4] (latitude)",
            "params[5] (longitude)",
            "params[6] (altitude)",
        )
    else:  # v1: param1..param4 and coordinate [lat, lon, alt]
        if "coordinate" not in it:
            raise MissionError(
                "the item has neither 'params' (QGroundControl plan v2) nor 'coordinate' "
                "(v1): its position is unknown",
                source=source,
                item=where,
                field="params",
            )
        coord = it["coordinate"]
        if not isinstance(coord, list) or len(coord) != 3:
            raise MissionError(
                "expected [latitude, longitude, altitude]",
                source=source,
                item=where,
                field="coordinate",
            )
        p = [
            _num(it.get(f"param{k}", 0.0), source=source, item=where, field=f"param{k}")
            for k in (1, 2, 3, 4)
        ]
        p += [
            _num(v, source=source, item=where, field=f"coordinate[{k}]")
            for k, v in enumerate(coord)
        ]
        nulls = [v is None for v in coord]
        lat_field, lon_field, alt_field = "coordinate[0]", "coordinate[1]", "coordinate[2]"
    lat, lon, alt = p[4], p[5], p[6]
    if command in cmd.POSITIONAL:
        if nulls[0] or nulls[1]:
            field = lat_field if nulls[0] else lon_field
            raise MissionError("position is null", source=source, item=where, field=field)
        if nulls[2] and command != cmd.NAV_LAND:
            alt, frame = _qgc_altitude_fallback(it, source, where, alt_field)
    else:
        lat = 0.0 if math.isnan(lat) else lat
        lon = 0.0 if math.isnan(lon) else lon
        alt = 0.0 if math.isnan(alt) else alt
    seq = it.get("doJumpId", it.get("id", position))
    return MissionItem(
        source_index=_int(seq, source=source, item=where, field="doJumpId"),
        command=command,
        frame=frame,
        params=(p[0], p[1], p[2], p[3]),
        lat_deg=lat,
        lon_deg=lon,
        alt_rel_m=alt,
        autocontinue=bool(it.get("autoContinue", True)),
    )


def _qgc_altitude_fallback(
    it: dict[str, Any], source: str, where: str, alt_field: str
) -> tuple[float, int]:
    """QGC leaves params[6] null when it could not query terrain: use Altitude + AltitudeMode."""
    altitude = it.get("Altitude")
    mode = it.get("AltitudeMode")
    if altitude is None:
        raise MissionError("altitude is null", source=source, item=where, field=alt_field)
    value = _num(altitude, source=source, item=where, field="Altitude", allow_null=False)
    if mode == _QGC_ALTMODE_AMSL:
        return value, cmd.FRAME_GLOBAL
    if mode in (_QGC_ALTMODE_CALC_TERRAIN, _QGC_ALTMODE_TERRAIN):
        return value, cmd.FRAME_GLOBAL_TERRAIN_ALT  # above terrain: warned as terrain frame
    return value, cmd.FRAME_GLOBAL_RELATIVE_ALT


# ----------------------------------------------------------------------------- native


def mission_from_native(data: Mapping[str, Any], *, source: str = "native") -> Mission:
    """Build a mission from the API's JSON form (see :func:`mission_to_native`).

    ``{"kind": "flightmargin.mission/1", "home": {"lat_deg", "lon_deg", "alt_amsl_m"},
    "cruise_speed_mps", "hover_speed_mps", "items": [{"command", "frame" (default 3),
    "params" [p1..p4], "lat_deg", "lon_deg", "alt_m" (in the frame), "seq",
    "autocontinue"}]}``. Items go through :func:`mission_from_items` like any file.
    """
    if not isinstance(data, Mapping):
        raise MissionError("mission JSON is not an object", source=source)
    src = str(data.get("source") or source)
    home_d = data.get("home")
    if not isinstance(home_d, Mapping):
        raise MissionError("'home' is missing or not an object", source=src, field="home")
    lat = _num(home_d.get("lat_deg"), source=src, item="home", field="lat_deg", allow_null=False)
    lon = _num(home_d.get("lon_deg"), source=src, item="home", field="lon_deg", allow_null=False)
    alt_raw = home_d.get("alt_amsl_m")
    alt = None if alt_raw is None else _num(alt_raw, source=src, item="home", field="alt_amsl_m")
    raw_items = data.get("items")
    if not isinstance(raw_items, list):
        raise MissionError("'items' is missing or not a list", source=src, field="items")
    items: list[MissionItem] = []
    labels: list[str] = []
    for k, it in enumerate(raw_items):
        where = f"items[{k}]"
        if not isinstance(it, Mapping):
            raise MissionError("item is not an object", source=src, item=where)
        params = it.get("params", [0.0, 0.0, 0.0, 0.0])
        if not isinstance(params, list) or len(params) != 4:
            raise MissionError(
                "expected a list of 4 params", source=src, item=where, field="params"
            )
        p = tuple(
            _num(v, source=src, item=where, field=f"params[{j}]") for j, v in enumerate(params)
        )
        items.append(
            MissionItem(
                source_index=_int(it.get("seq", k + 1), source=src, item=where, field="seq"),
                command=_int(it.get("command"), source=src, item=where, field="command"),
                frame=_int(it.get("frame", 3), source=src, item=where, field="frame"),
                params=(p[0], p[1], p[2], p[3]),
                lat_deg=_num(it.get("lat_deg", 0.0), source=src, item=where, field="lat_deg"),
                lon_deg=_num(it.get("lon_deg", 0.0), source=src, item=where, field="lon_deg"),
                alt_rel_m=_num(it.get("alt_m", 0.0), source=src, item=where, field="alt_m"),
                autocontinue=bool(it.get("autocontinue", True)),
            )
        )
        labels.append(where)
    speeds = {}
    for key in ("cruise_speed_mps", "hover_speed_mps"):
        v = data.get(key)
        speeds[key] = (
            None if v is None else _num(v, source=src, item=key, field=key, allow_null=False)
        )
    return mission_from_items(
        items,
        HomePosition(lat, lon, alt),
        cruise_speed_mps=speeds["cruise_speed_mps"],
        hover_speed_mps=speeds["hover_speed_mps"],
        source=src,
        labels=labels,
        file_format="native",
        firmware=str(data.get("firmware", "")),
    )


def mission_to_native(mission: Mission) -> dict[str, Any]:
    """The native JSON form of a parsed mission (already unrolled, altitudes relative);
    a NaN parameter (MAVLink's "unchanged") is written as null."""
    out: dict[str, Any] = json_safe(
        {
            "kind": NATIVE_KIND,
            "source": mission.source,
            "firmware": mission.firmware,
            "home": {
                "lat_deg": mission.home.lat_deg,
                "lon_deg": mission.home.lon_deg,
                "alt_amsl_m": mission.home.alt_amsl_m,
            },
            "cruise_speed_mps": mission.cruise_speed_mps,
            "hover_speed_mps": mission.hover_speed_mps,
            "items": [
                {
                    "seq": it.source_index,
                    "command": it.command,
                    "frame": cmd.FRAME_GLOBAL_RELATIVE_ALT
                    if it.frame == cmd.FRAME_GLOBAL
                    else it.frame,
                    "params": list(it.params),
                    "lat_deg": it.lat_deg,
                    "lon_deg": it.lon_deg,
                    "alt_m": it.alt_rel_m,
                    "autocontinue": it.autocontinue,
                }
                for it in mission.items
            ],
        }
    )
    return out
