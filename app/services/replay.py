"""Replaying a recorded flight through the online estimator (``replay``, Section 4.3).

:func:`mission_ahead` builds the segments the estimator predicts with from a mission
(its velocity profile on the vehicle's navigation limits, Eq. (17)); :func:`replay`
validates the knobs with the same rules as everywhere else (start SoC by
:func:`app.services.evaluation.check_soc0`) and runs
:func:`app.core.replay.replay_flight`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.core.mission.ahead import MissionAhead
from app.core.mission.model import Mission
from app.core.mission.parse import MissionError, mission_from_native
from app.core.power import PowerModel
from app.core.record import FlightRecord
from app.core.replay import ReplayResult, ReplaySettings, replay_flight
from app.core.vehicle import VehicleProfile
from app.services.errors import InvalidInput, located
from app.services.evaluation import check_soc0

MAX_INTERVAL_S = 3600.0


def mission_ahead(mission: Mission, vehicle: VehicleProfile) -> MissionAhead:
    """The mission's velocity profile as the estimator's :class:`MissionAhead`."""
    try:
        ahead = MissionAhead.from_mission(mission, vehicle.navigation, flight=vehicle.flight_model)
    except MissionError as exc:
        raise located(exc, source=mission.source) from None
    if ahead.duration_s.size == 0:
        raise InvalidInput("the mission never leaves the ground", location=(mission.source,))
    return ahead


@dataclass(frozen=True, eq=False)
class ReplayReport:
    """Result of :func:`replay`: the core's result with the names it was run with."""

    result: ReplayResult
    source: str
    vehicle: VehicleProfile

    def to_json(self) -> dict[str, Any]:
        out = self.result.to_dict()
        out["source"] = self.source
        out["vehicle"] = self.vehicle.name
        from app.services.documents import json_safe

        safe: dict[str, Any] = json_safe(out)
        return safe


def replay(
    record: FlightRecord,
    vehicle: VehicleProfile,
    *,
    power_model: PowerModel | None = None,
    mission: Mission | None = None,
    interval_s: float = 10.0,
    soc0: float | None = None,
    correct_time: bool = True,
    seq_offset: int | None = None,
) -> ReplayReport:
    """Replay ``record`` with ``vehicle`` (and ``power_model`` instead of the vehicle's).

    Without ``mission``, the mission in the record's metadata (an exported flight's, see
    :func:`recorded_mission`) if any. ``seq_offset`` is ``item_index - mission_seq``
    (PX4 1, ArduPilot 0); by default what the record's metadata says
    (:func:`app.core.replay.mission_seq_offset`).

    Raises
    ------
    InvalidInput
        ``interval_s`` not in (0, 3600] s, a bad ``soc0``, a record the estimator refuses.
    """
    if not (
        isinstance(interval_s, int | float)
        and math.isfinite(interval_s)
        and 0 < interval_s <= MAX_INTERVAL_S
    ):
        raise InvalidInput(
            f"must be a number of seconds in (0, {MAX_INTERVAL_S:g}], got {interval_s!r}",
            location=("interval_s",),
        )
    notes: list[str] = []
    if mission is None:
        mission, note = recorded_mission(record)
        if note:
            notes.append(note)
    if soc0 is not None:
        soc0 = check_soc0(soc0)
    if power_model is not None:
        vehicle = dataclasses.replace(vehicle, power_model=power_model)
    ahead = mission_ahead(mission, vehicle) if mission is not None else None
    if ahead is not None and seq_offset is not None:
        ahead = dataclasses.replace(ahead, seq_offset=int(seq_offset))
    try:
        settings = ReplaySettings(
            waypoint_interval_s=float(interval_s), soc0=soc0, correct_time=bool(correct_time)
        )
        with np.errstate(all="ignore"):
            result = replay_flight(record, vehicle, settings=settings, mission=ahead)
    except ValueError as exc:
        message = str(exc).removeprefix(f"{record.source}: ")
        raise InvalidInput(message, location=(record.source,)) from None
    if notes:
        result = dataclasses.replace(result, warnings=(*notes, *result.warnings))
    return ReplayReport(result=result, source=record.source, vehicle=vehicle)


def recorded_mission(record: FlightRecord) -> tuple[Mission | None, str | None]:
    """The mission a recorded flight flew, from its export's metadata (``export-flight``).

    The mission is the one the live estimator predicted with; flown again by a replay
    that was not told another (``--mission``).
    """
    native = (record.metadata or {}).get("mission")
    if not isinstance(native, dict):
        return None, None
    try:
        mission = mission_from_native(native, source=f"{record.source} (metadata)")
    except MissionError as exc:
        raise located(exc, source=record.source) from None
    return mission, "the mission flown, from the record's metadata (--mission to use another)"
