"""Documents and files the API tests send."""

from __future__ import annotations

import contextlib
import copy
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import Base
from app.profiles import load_vehicle
from app.services.documents import dump_battery, dump_power_model

DATA = Path(__file__).resolve().parents[1] / "data"
MISSIONS = DATA / "missions"
LOGS = DATA / "logs"
BATTERY = DATA / "battery"
BOX_PLAN = MISSIONS / "PX4-Autopilot__MC_mission_box.plan"
WAYPOINTS_100 = MISSIONS / "qgroundcontrol__100Waypoints.waypoints.txt"
HPPC_CSV = BATTERY / "ornl-cell-hppc-25c.csv"
DISCHARGE_CSV = BATTERY / "ornl-cell-discharge-1c.csv"
ULOG = LOGS / "px4-real-esc_status_log.ulg"
DATAFLASH_TEXT = LOGS / "ardupilot-copter-mechanical_fail.log"


def battery_document() -> dict[str, Any]:
    return copy.deepcopy(dump_battery(load_vehicle("paper-hexarotor").battery))


def power_model_document() -> dict[str, Any]:
    return copy.deepcopy(dump_power_model(load_vehicle("paper-hexarotor").power_model))


def raw_json(text: str) -> dict[str, Any]:
    """Keyword arguments for a request whose JSON body is ``text`` verbatim (NaN...)."""
    return {"content": text.encode(), "headers": {"content-type": "application/json"}}


def json_with(doc: dict[str, Any], path: list[str | int], literal: str) -> dict[str, Any]:
    """The document with the value at ``path`` replaced by a raw JSON literal."""
    marker = "__REPLACED__"
    target: Any = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = marker
    return raw_json(json.dumps(doc).replace(f'"{marker}"', literal))


def row_counts(session: Session) -> dict[str, int]:
    """Rows per table: what "nothing was stored" is checked against."""
    session.expire_all()
    return {
        table.name: int(session.scalar(select(func.count()).select_from(table)) or 0)
        for table in Base.metadata.sorted_tables
    }


@contextlib.contextmanager
def nothing_stored(session: Session) -> Iterator[None]:
    """Asserts that no table gained or lost a row inside the block."""
    before = row_counts(session)
    yield
    after = row_counts(session)
    assert after == before, f"rows changed: {before} -> {after}"


def assert_error(response: Any, status: int, *where: str) -> dict[str, Any]:
    """The status, the error shape, no traceback, and each ``where`` named in it."""
    assert response.status_code == status, response.text
    body: dict[str, Any] = response.json()
    assert {"error", "message", "location", "detail"} <= set(body), body
    assert "Traceback" not in response.text and 'File "' not in response.text
    text = json.dumps(body)
    for part in where:
        assert part in text, f"{part!r} not named in {body}"
    return body
