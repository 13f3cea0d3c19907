"""``/api/packs``: physical packs (issue 20), each of a battery model, with its history.

``POST /api/packs`` adds one, ``GET /api/packs`` lists them (each with its current
estimate and ``pack_health``), ``GET /api/packs/{id}`` gives one with ``history``: every
recorded flight's estimate of its capacity (Ah) and resistance (ohm) with their doubt, and
the pack's estimate as it stood after each flight.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response, status

from app.api.deps import ListDep, PathId, SessionDep, SettingsDep, paged
from app.api.errors import NOT_FOUND
from app.api.schemas import PackCreate
from app.api.settings import Settings
from app.core.battery.pack_history import HealthThresholds
from app.db import packs as packs_db
from app.services.packs import PackFields, thresholds_from

router = APIRouter(prefix="/api/packs", tags=["packs"])


def thresholds(settings: Settings) -> HealthThresholds:
    """The health thresholds of the settings (``FLIGHTMARGIN_PACK_MIN_CAPACITY_FRACTION``,
    ``FLIGHTMARGIN_PACK_MAX_RESISTANCE_RATIO``; defaults 0.8 and 1.5)."""
    return thresholds_from(settings.pack_min_capacity_fraction, settings.pack_max_resistance_ratio)


@router.get("")
def list_packs(
    session: SessionDep, settings: SettingsDep, q: ListDep, request: Request, response: Response
) -> list[dict[str, Any]]:
    listing = packs_db.list_packs(session, limit=q.limit, offset=q.offset, before=q.before)
    th = thresholds(settings)
    return [packs_db.pack_json(session, r, th) for r in paged(listing, q, request, response)]


@router.post("", status_code=status.HTTP_201_CREATED)
def create_pack(body: PackCreate, session: SessionDep, settings: SettingsDep) -> dict[str, Any]:
    fields = PackFields(
        name=body.name, serial=body.serial, chemistry=body.chemistry,
        cells_series=body.cells_series, capacity_ah=body.capacity_ah, notes=body.notes,
    )  # fmt: skip
    row = packs_db.create_pack(session, battery_id=body.battery_id, fields=fields)
    out = packs_db.pack_json(session, row, thresholds(settings), history=True)
    session.commit()
    return out


@router.get("/{pack_id}", responses=NOT_FOUND)
def get_pack(pack_id: PathId, session: SessionDep, settings: SettingsDep) -> dict[str, Any]:
    row = packs_db.get_pack(session, pack_id=pack_id)
    return packs_db.pack_json(session, row, thresholds(settings), history=True)
