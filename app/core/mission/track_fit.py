"""Mission progress for a log that has none: the route read from its own track (issue 21).

:func:`app.core.mission.flight_model.fit_flight_model` learns how a vehicle flies its legs
from the time each mission item took. Logs without mission progress (the DJI Matrice 100's
CSVs, a ULog without ``mission_result``, a manual flight along waypoints) still hold the
track, and the track holds the route: :func:`flight_log_from_track` reads the route as
``plan-from-log`` does (:func:`app.core.mission.from_track.route_from_track`, turning points
by RDP, dwell, climb and descent steps), plans its legs with the profile's navigation limits
at the speed the flight was programmed for when known (else at each leg's measured speed, so
the speed reached over commanded is 1 by construction), and marks the item flown at each
sample (:func:`app.core.mission.from_track.progress_from_track`). The fit then compares the
velocity profile of that plan with the times the vehicle took: its accelerations, the speed
it reached against the programmed one, its slowing at the corners and its settling at stops.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from app.core.mission.flight_model import FlightLog
from app.core.mission.from_track import (
    DEFAULT_TOLERANCE_M,
    progress_from_track,
    route_from_track,
    route_to_qgc_plan,
)
from app.core.mission.legs import Leg, plan_legs
from app.core.mission.parse import parse_qgc_plan
from app.core.record import FlightRecord
from app.core.vehicle import NavigationLimits


def has_mission_progress(record: FlightRecord) -> bool:
    """Whether ``mission_seq`` is known anywhere in the air."""
    air = np.asarray(record["in_air"]) == 1
    return bool(np.any(np.asarray(record["mission_seq"])[air] >= 0))


def flight_log_from_track(
    record: FlightRecord,
    nav: NavigationLimits,
    *,
    speed_mps: float | None = None,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    legs: Sequence[Leg] | None = None,
) -> FlightLog:
    """A :class:`FlightLog` with the route and progress read from the record's track.

    ``speed_mps`` is the programmed horizontal speed of every leg; by default the record's
    ``metadata["programmed_speed_mps"]`` (the M100 reader takes it from ``parameters.csv``),
    else the speeds measured on the track. ``legs``: the mission flown when it is known
    (an ArduPilot log's CMD messages) but its progress is not: only the progress is read
    from the track (the legs' rates are then commands, not the track's).

    Raises
    ------
    ValueError
        No route in the track (never airborne, never away from the take-off point).
    """
    if legs is not None:
        seq = progress_from_track(
            record["time_s"], record["lat_deg"], record["lon_deg"], record["alt_m"],
            record["v_h_mps"], record["in_air"] == 1, legs, tolerance_m=tolerance_m,
        )  # fmt: skip
        return FlightLog(
            record=replace(
                record,
                data={**record.data, "mission_seq": seq},
                valid={**record.valid, "mission_seq": seq >= 0},
            ),
            legs=tuple(legs),
            seq_offset=0,
        )
    if speed_mps is None:
        meta = record.metadata.get("programmed_speed_mps")
        if isinstance(meta, int | float) and math.isfinite(meta) and meta > 0:
            speed_mps = float(meta)
    route = route_from_track(
        record["time_s"], record["lat_deg"], record["lon_deg"], record["alt_m"],
        record["v_h_mps"], record["in_air"] == 1, tolerance_m=tolerance_m,
    )  # fmt: skip
    plan = route_to_qgc_plan(route, speed_mps=speed_mps)
    mission = parse_qgc_plan(plan, f"{record.source or 'record'} (route from the track)")
    legs = plan_legs(mission, nav)
    seq = progress_from_track(
        record["time_s"], record["lat_deg"], record["lon_deg"], record["alt_m"],
        record["v_h_mps"], record["in_air"] == 1, legs, tolerance_m=tolerance_m,
    )  # fmt: skip
    data = {**record.data, "mission_seq": seq}
    valid = {**record.valid, "mission_seq": seq >= 0}
    return FlightLog(
        record=replace(record, data=data, valid=valid), legs=legs, seq_offset=0, from_track=True
    )
