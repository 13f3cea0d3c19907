"""The pack fitted for a live flight (issue 20): its estimate as the session flies it."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from sqlalchemy.orm import Session

from app.core.battery.pack_history import HealthThresholds, pack_batteries
from app.core.vehicle import VehicleProfile
from app.db import packs as packs_db
from app.services.packs import check_pack_fits, pack_summary
from app.vehicles.estimate import LivePack


def pack_for_flight(
    session: Session,
    ref: int | str,
    vehicle: VehicleProfile,
    thresholds: HealthThresholds,
    *,
    location: Sequence[str] = ("body", "pack"),
) -> tuple[VehicleProfile, LivePack]:
    """The vehicle on the pack's battery model, and the pack (its estimate's batteries).

    Raises :class:`app.services.errors.InvalidInput` at ``location`` for an unknown pack or
    one whose cells are not the vehicle's battery's.
    """
    row = packs_db.find_pack(session, ref, location=location)
    battery = packs_db.pack_battery(row)
    check_pack_fits(battery, vehicle.battery.cells_series, field=location[-1])
    state = packs_db.pack_state(session, row, thresholds)
    pack = LivePack(
        pack_id=row.id, name=row.name, batteries=pack_batteries(battery, state),
        summary=pack_summary(row.id, row.name, state),
    )  # fmt: skip
    return dataclasses.replace(vehicle, battery=battery), pack
