"""Packs in the database (issue 20): the rows, their flights' estimates, their state.

A pack's current estimate is never stored: it is combined from its flights on every read
(:func:`app.core.battery.pack_history.combine_flights`), with the health thresholds of the
caller (a setting), so a changed threshold or a deleted flight changes it at once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.battery.model import BatteryModel
from app.core.battery.pack_history import (
    FlightPackEstimate,
    HealthThresholds,
    PackState,
    combine_flights,
    estimate_flight,
)
from app.db.models import FlightRow, FlightSampleRow, PackFlightRow, PackRow
from app.db.repositories import Listing, _get, _listing, battery_from_row, get_battery
from app.services.errors import Conflict, InvalidInput, NotFound
from app.services.packs import PackFields, check_pack, estimate_json

MAX_PACK_ID = 2**31 - 1
MAX_HISTORY = 1000
"""Flights a pack's history shows (the newest); the estimate uses the same ones."""


def create_pack(session: Session, *, battery_id: int, fields: PackFields) -> PackRow:
    """A new pack of the battery model ``battery_id``; nothing is stored on bad input."""
    try:
        battery_row = get_battery(session, battery_id=battery_id)
    except NotFound as exc:
        raise InvalidInput(
            f"refers to a {exc.message.removeprefix('no ')}", location=["body", "battery_id"]
        ) from None
    checked = check_pack(fields, battery_from_row(battery_row))
    if session.scalar(select(PackRow.id).where(PackRow.name == checked.name)) is not None:
        raise Conflict(f"a pack named {checked.name!r} exists", location=["body", "name"])
    row = PackRow(
        name=checked.name, serial=checked.serial, chemistry=checked.chemistry,
        cells_series=checked.cells_series, capacity_ah=checked.capacity_ah,
        battery_id=battery_row.id, notes=checked.notes,
    )  # fmt: skip
    session.add(row)
    session.flush()
    return row


def get_pack(session: Session, *, pack_id: int) -> PackRow:
    return _get(session, PackRow, pack_id, "pack")


def find_pack(session: Session, ref: int | str, *, location: Sequence[str]) -> PackRow:
    """A pack by id or by name (as a request names it); unknown: 422 at ``location``."""
    row: PackRow | None = None
    if isinstance(ref, int) and not isinstance(ref, bool):
        if 1 <= ref <= MAX_PACK_ID:  # beyond: no such row (and no integer overflow on PG)
            row = session.get(PackRow, ref)
    else:
        text = str(ref).strip()
        row = session.scalar(select(PackRow).where(PackRow.name == text))
        if row is None and text.isdigit() and 1 <= int(text) <= MAX_PACK_ID:
            row = session.get(PackRow, int(text))
    if row is None:
        raise InvalidInput(f"refers to no pack {ref!r} (give its id or name)", location=location)
    return row


def list_packs(
    session: Session, *, limit: int = 100, offset: int = 0, before: int | None = None
) -> Listing[PackRow]:
    return _listing(session, select(PackRow), PackRow.id, limit=limit, offset=offset, before=before)


def pack_battery(row: PackRow) -> BatteryModel:
    """The pack's battery model (the nominal profile it is read through)."""
    return battery_from_row(row.battery)


def flights_of(session: Session, pack_id: int) -> Sequence[PackFlightRow]:
    rows = session.scalars(
        select(PackFlightRow)
        .where(PackFlightRow.pack_id == pack_id)
        .order_by(PackFlightRow.cycle.desc())
        .limit(MAX_HISTORY)
    ).all()
    return list(reversed(rows))


def _flight_estimate(r: PackFlightRow) -> FlightPackEstimate:
    def f(x: float | None) -> float:
        return math.nan if x is None else float(x)

    return FlightPackEstimate(
        capacity_ah=f(r.capacity_ah), capacity_std_ah=f(r.capacity_std_ah),
        capacity_determined=r.capacity_determined, resistance_ohm=f(r.resistance_ohm),
        resistance_std_ohm=f(r.resistance_std_ohm),
        resistance_determined=r.resistance_determined, n_samples=r.n_samples,
    )  # fmt: skip


def _state(
    row: PackRow, battery: BatteryModel, flights: Sequence[PackFlightRow], th: HealthThresholds
) -> PackState:
    return combine_flights(
        [f.cycle for f in flights], [_flight_estimate(f) for f in flights],
        nominal_capacity_ah=row.capacity_ah, nominal_resistance_ohm=battery.ecm.r_i_ohm,
        thresholds=th,
    )  # fmt: skip


def pack_state(session: Session, row: PackRow, thresholds: HealthThresholds) -> PackState:
    """The pack's current estimate from its flights, and its health flag."""
    return _state(row, pack_battery(row), flights_of(session, row.id), thresholds)


def pack_json(
    session: Session, row: PackRow, thresholds: HealthThresholds, *, history: bool = False
) -> dict[str, Any]:
    """The pack as the API gives it; ``history``: every flight's estimate, and the pack's
    estimate as it stood after each flight (what the pack page plots with its band)."""
    battery = pack_battery(row)
    flights = flights_of(session, row.id)
    state = _state(row, battery, flights, thresholds)
    out: dict[str, Any] = {
        "id": row.id,
        "name": row.name,
        "serial": row.serial,
        "chemistry": row.chemistry,
        "cells_series": row.cells_series,
        "capacity_ah": row.capacity_ah,
        "battery_id": row.battery_id,
        "battery_name": row.battery.name,
        "notes": row.notes,
        "n_flights": len(flights),
        "created_at": row.created_at.isoformat(),
        **estimate_json(state),
    }
    if history:
        items = []
        for k, f in enumerate(flights):
            after = _state(row, battery, flights[: k + 1], thresholds)
            items.append(
                {
                    "cycle": f.cycle,
                    "flight_id": f.flight_id,
                    "created_at": f.created_at.isoformat(),
                    "capacity_ah": f.capacity_ah,
                    "capacity_std_ah": f.capacity_std_ah,
                    "capacity_determined": f.capacity_determined,
                    "resistance_ohm": f.resistance_ohm,
                    "resistance_std_ohm": f.resistance_std_ohm,
                    "resistance_determined": f.resistance_determined,
                    "n_samples": f.n_samples,
                    "after": estimate_json(after),
                }
            )
        out["history"] = items
    return out


def count_packs(session: Session) -> int:
    return int(session.scalar(select(func.count()).select_from(PackRow)) or 0)


@dataclass(frozen=True)
class FlightSamples:
    time_s: np.ndarray
    current_a: np.ndarray
    voltage_v: np.ndarray
    valid: np.ndarray
    airborne: bool


def flight_samples(session: Session, flight_id: int) -> FlightSamples:
    rows = session.execute(
        select(
            FlightSampleRow.time_s, FlightSampleRow.current_a, FlightSampleRow.voltage_v,
            FlightSampleRow.battery_valid, FlightSampleRow.in_air,
        )
        .where(FlightSampleRow.flight_id == flight_id)
        .order_by(FlightSampleRow.k)
    ).all()  # fmt: skip

    def col(j: int) -> np.ndarray:
        return np.array([math.nan if r[j] is None else r[j] for r in rows], dtype=float)

    return FlightSamples(
        time_s=col(0), current_a=col(1), voltage_v=col(2),
        valid=np.array([bool(r[3]) for r in rows], dtype=bool),
        airborne=any(bool(r[4]) for r in rows),
    )  # fmt: skip


def reestimate_flight(session: Session, *, flight_id: int) -> PackFlightRow | None:
    """Re-estimate the pack of a recorded flight from its samples and store it (once).

    ``None`` when the flight has no pack, never left the ground, or is already counted.
    The estimate is read through the pack's battery model (not the estimate the flight
    was flown with), so that every flight of a pack is read alike.
    """
    flight = session.get(FlightRow, flight_id)
    if flight is None or flight.pack_id is None:
        return None
    if session.scalar(select(PackFlightRow.id).where(PackFlightRow.flight_id == flight_id)):
        return None
    pack = session.get(PackRow, flight.pack_id)
    if pack is None:
        return None
    samples = flight_samples(session, flight_id)
    if not samples.airborne:
        return None
    est = estimate_flight(
        pack_battery(pack), samples.time_s, samples.current_a, samples.voltage_v, samples.valid
    )
    last = session.scalar(
        select(func.max(PackFlightRow.cycle)).where(PackFlightRow.pack_id == pack.id)
    )

    def opt(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    row = PackFlightRow(
        pack_id=pack.id, flight_id=flight_id, cycle=int(last or 0) + 1,
        capacity_ah=opt(est.capacity_ah), capacity_std_ah=opt(est.capacity_std_ah),
        capacity_determined=est.capacity_determined, resistance_ohm=opt(est.resistance_ohm),
        resistance_std_ohm=opt(est.resistance_std_ohm),
        resistance_determined=est.resistance_determined, n_samples=est.n_samples,
    )  # fmt: skip
    session.add(row)
    session.flush()
    return row
