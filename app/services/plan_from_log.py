"""A mission from a recorded flight (``plan-from-log``, ``POST /api/missions/from-log``).

Reads the log as every other command does (:func:`app.services.power_models.load_log`),
reads the route out of its track (:func:`app.core.mission.from_track.route_from_track`:
turning points by Ramer-Douglas-Peucker, speeds, dwell, climb and descent rates), writes it
as a QGroundControl ``.plan`` and parses that back with the project's own parser, so what
is stored or written is exactly what ``evaluate`` will read.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from app.core.mission.from_track import (
    DEFAULT_ALT_TOLERANCE_M,
    DEFAULT_TOLERANCE_M,
    TrackRoute,
    route_from_track,
    route_to_qgc_plan,
)
from app.core.mission.model import Mission
from app.services.errors import InvalidInput
from app.services.missions import parse_mission
from app.services.power_models import LogInput, load_log

MAX_TOLERANCE_M = 1000.0
MAX_SPEED_MPS = 100.0


@dataclass(frozen=True, eq=False)
class PlanFromLog:
    """The route read, the ``.plan`` bytes written and that file parsed back."""

    route: TrackRoute
    plan_bytes: bytes
    mission: Mission
    filename: str


def plan_from_log(
    name: str,
    data: bytes | Path,
    *,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    alt_tolerance_m: float = DEFAULT_ALT_TOLERANCE_M,
    speed_mps: float | None = None,
    climb_rate_mps: float | None = None,
) -> PlanFromLog:
    """The mission flown in the log ``name`` (its bytes or path).

    ``speed_mps`` flies every leg at that ground speed (the programmed speed) instead of
    the speeds measured on the track; ``climb_rate_mps`` replaces the measured climb rate.

    Raises
    ------
    InvalidInput
        An unreadable log, a flight with no route (never airborne, never away from its
        take-off point), or an option out of range, located by the option's name.
    """
    for field, value, hi in (
        ("tolerance_m", tolerance_m, MAX_TOLERANCE_M),
        ("alt_tolerance_m", alt_tolerance_m, MAX_TOLERANCE_M),
        ("speed_mps", speed_mps, MAX_SPEED_MPS),
        ("climb_rate_mps", climb_rate_mps, MAX_SPEED_MPS),
    ):
        if value is not None and not (math.isfinite(value) and 0 < value <= hi):
            raise InvalidInput(f"must be a number in (0, {hi:g}], got {value!r}", location=(field,))
    record = load_log(LogInput(name, data))
    try:
        route = route_from_track(
            record["time_s"], record["lat_deg"], record["lon_deg"], record["alt_m"],
            record["v_h_mps"], record["in_air"] == 1, tolerance_m=tolerance_m,
            alt_tolerance_m=alt_tolerance_m,
            home_alt_amsl_m=record.metadata.get("takeoff_altitude_amsl_m"),
        )  # fmt: skip
    except ValueError as exc:
        raise InvalidInput(str(exc), location=(name,)) from None
    plan = route_to_qgc_plan(route, speed_mps=speed_mps, climb_rate_mps=climb_rate_mps)
    raw = (json.dumps(plan, indent=1) + "\n").encode("utf-8")
    stem = Path(name).name.split(".")[0] or "flight"
    filename = f"{stem}-route.plan"
    mission = parse_mission(raw, filename=filename)
    return PlanFromLog(route=route, plan_bytes=raw, mission=mission, filename=filename)


def describe(result: PlanFromLog) -> list[str]:
    """The route in lines with units (for the CLI)."""
    r = result.route
    lines = [
        f"route from {r.airborne_s:.0f} s airborne: take-off to {r.takeoff_alt_m:.1f} m at "
        f"{r.climb_rate_mps:.2f} m/s, {len(r.waypoints)} turning points "
        f"(RDP tolerance {r.tolerance_m:g} m), cruise {r.cruise_speed_mps:.2f} m/s",
    ]
    for k, w in enumerate(r.waypoints, start=1):
        lines.append(
            f"  waypoint {k}: {w.lat_deg:.7f}, {w.lon_deg:.7f}, {w.alt_rel_m:.1f} m, "
            f"leg {w.speed_mps:.2f} m/s, hold {w.hold_s:.1f} s"
        )
    for s in r.descent:
        lines.append(f"  descent to {s.alt_rel_m:.1f} m at {s.rate_mps:.2f} m/s")
    lines.append(f"  land at {r.land_lat_deg:.7f}, {r.land_lon_deg:.7f}")
    return lines
