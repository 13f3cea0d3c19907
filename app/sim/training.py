"""Training flights (the paper's Experiment 2) and the validation mission (like Fig. 13).

Training flights combine patterns of horizontal and vertical motion at random speeds,
each flown as a real mission (takeoff, DO_CHANGE_SPEED, waypoints, holds, land) through
:func:`app.core.mission.legs.plan_legs`, in the paper's weather by default
(:meth:`app.sim.wind.WindSettings.paper`: 3-8 km/h with gusts to 22 km/h).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from importlib import resources
from typing import Any

import numpy as np

from app.core.mission import commands as cmd
from app.core.mission.model import HomePosition, Mission, MissionItem
from app.core.mission.parse import mission_from_items, parse_mission_text
from app.core.vehicle import NavigationLimits
from app.sim.simulator import SimConfig, SimResult, Simulator
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings

PATTERNS = ("horizontal", "vertical", "mixed", "hover")
PAPER_SITE = HomePosition(lat_deg=19.3262, lon_deg=-99.1763, alt_amsl_m=2245.0)
VALIDATION_MISSION_FILE = "validation-42wp.plan"
_R = 6_371_008.8


def _latlon(home: HomePosition, north_m: float, east_m: float) -> tuple[float, float]:
    lat = home.lat_deg + math.degrees(north_m / _R)
    lon = home.lon_deg + math.degrees(east_m / (_R * math.cos(math.radians(home.lat_deg))))
    return lat, lon


class _Builder:
    def __init__(self, home: HomePosition) -> None:
        self.home = home
        self.items: list[MissionItem] = []

    def add(
        self,
        command: int,
        n: float = 0.0,
        e: float = 0.0,
        alt: float = 0.0,
        params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    ) -> None:
        positional = command in cmd.POSITIONAL
        lat, lon = _latlon(self.home, n, e) if positional else (0.0, 0.0)
        self.items.append(
            MissionItem(
                source_index=len(self.items) + 1,
                command=command,
                frame=3 if positional else 2,
                params=params,
                lat_deg=lat,
                lon_deg=lon,
                alt_rel_m=alt if positional else 0.0,
            )
        )

    def speed(self, kind: int, value: float) -> None:
        self.add(cmd.DO_CHANGE_SPEED, params=(float(kind), float(value), -1.0, 0.0))


def training_mission(
    rng: np.random.Generator,
    pattern: str,
    *,
    duration_s: float = 300.0,
    home: HomePosition = PAPER_SITE,
) -> Mission:
    """A random training mission of one pattern.

    Parameters
    ----------
    rng : np.random.Generator
    pattern : str
        ``horizontal`` (level legs at 1-10 m/s), ``vertical`` (climbs at 0.5-3 m/s and
        descents at 0.5-1.5 m/s), ``mixed`` (slanted legs, random speeds and slopes),
        ``hover`` (holds at several altitudes).
    duration_s : float
        Rough flight time to fill (the legs are added until their nominal time reaches it).
    """
    if pattern not in PATTERNS:
        raise ValueError(f"unknown training pattern {pattern!r}; known: {', '.join(PATTERNS)}")
    b = _Builder(home)
    alt = float(rng.uniform(8.0, 15.0))
    b.add(cmd.NAV_TAKEOFF, alt=alt)
    n = e = 0.0
    t = alt / 1.5
    while t < duration_s:
        if pattern == "horizontal" or (pattern == "mixed" and rng.random() < 0.3):
            v = float(rng.uniform(1.0, 10.0))
            d = float(rng.uniform(30.0, 90.0))
            heading = float(rng.uniform(0, 2 * math.pi))
            b.speed(1, v)
            n, e = n + d * math.cos(heading), e + d * math.sin(heading)
            b.add(cmd.NAV_WAYPOINT, n, e, alt)
            t += d / v + 3.0
        elif pattern == "vertical":
            up = alt < 12 or (alt < 45 and rng.random() < 0.5)
            new_alt = float(rng.uniform(alt + 5, 50.0)) if up else float(rng.uniform(5.0, alt - 3))
            vz = float(rng.uniform(0.5, 3.0) if up else rng.uniform(0.5, 1.5))
            b.speed(2 if up else 3, vz)
            b.add(cmd.NAV_WAYPOINT, n, e, new_alt, params=(float(rng.uniform(0, 5)), 0, 0, 0))
            t += abs(new_alt - alt) / vz + 4.0
            alt = new_alt
        elif pattern == "mixed":
            v = float(rng.uniform(1.0, 8.0))
            d = float(rng.uniform(20.0, 70.0))
            new_alt = float(np.clip(alt + rng.uniform(-15, 15), 5.0, 50.0))
            heading = float(rng.uniform(0, 2 * math.pi))
            b.speed(1, v)
            n, e = n + d * math.cos(heading), e + d * math.sin(heading)
            b.add(cmd.NAV_WAYPOINT, n, e, new_alt)
            t += max(d / v, abs(new_alt - alt) / 1.5) + 3.0
            alt = new_alt
        else:  # hover
            hold = float(rng.uniform(15.0, 45.0))
            alt = float(rng.uniform(5.0, 40.0))
            b.add(cmd.NAV_LOITER_TIME, n, e, alt, params=(hold, 0, 0, 0))
            t += hold + 10.0
    b.add(cmd.NAV_RETURN_TO_LAUNCH)
    return mission_from_items(b.items, home, source=f"training-{pattern}")


def training_flights(
    n: int,
    rng: np.random.Generator,
    *,
    vehicle: TruthVehicle | None = None,
    nav: NavigationLimits | None = None,
    duration_s: float = 300.0,
    patterns: Sequence[str] = PATTERNS,
    wind: WindSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[SimResult]:
    """Simulate ``n`` training flights, cycling through ``patterns``.

    Each flight draws the paper's wind (unless ``wind`` is given) and starts on a full
    pack. Returns the results in order.
    """
    vehicle = vehicle or TruthVehicle()
    nav = nav or NavigationLimits()
    out = []
    for k in range(n):
        mission = training_mission(rng, patterns[k % len(patterns)], duration_s=duration_s)
        sim = Simulator(
            mission,
            vehicle=vehicle,
            nav=nav,
            wind=wind or WindSettings.paper(rng),
            rng=rng,
            config=SimConfig(compute_margin=False),
        )
        out.append(sim.run())
        if progress is not None:
            progress(k + 1, n)
    return out


def validation_plan(home: HomePosition = PAPER_SITE) -> dict[str, Any]:
    """The validation mission as a QGroundControl plan (like the paper's Fig. 13).

    42 positional items: a takeoff to 10 m, 40 waypoints on a 30 m line flown back and
    forth while climbing to 20 m and descending to 10 m on alternate passes, with the
    horizontal speed raised every 5 legs (2, 3, ..., 9 m/s), and a landing.
    """
    items: list[dict[str, Any]] = []

    def simple(command: int, frame: int, params: list[Any]) -> None:
        items.append(
            {
                "type": "SimpleItem",
                "command": command,
                "frame": frame,
                "params": params,
                "autoContinue": True,
                "doJumpId": len(items) + 1,
            }
        )

    simple(cmd.NAV_TAKEOFF, 3, [0, 0, 0, None, home.lat_deg, home.lon_deg, 10])
    speeds = [2, 3, 4, 5, 6, 7, 8, 9]
    for k in range(40):
        if k % 5 == 0:
            simple(cmd.DO_CHANGE_SPEED, 2, [1, speeds[k // 5], -1, 0, 0, 0, 0])
        north = 30.0 if k % 2 == 0 else 0.0
        alt = 20.0 if k % 4 in (0, 1) else 10.0
        lat, lon = _latlon(home, north, 0.0)
        simple(cmd.NAV_WAYPOINT, 3, [0, 0, 0, None, round(lat, 8), round(lon, 8), alt])
    simple(cmd.NAV_LAND, 3, [0, 0, 0, None, home.lat_deg, home.lon_deg, 0])
    return {
        "fileType": "Plan",
        "groundStation": "FlightMargin",
        "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "vehicleType": 2,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_amsl_m],
            "items": items,
        },
    }


def validation_mission() -> Mission:
    """The shipped validation mission file (``app/sim/missions/validation-42wp.plan``), parsed."""
    text = (
        resources.files("app.sim")
        .joinpath("missions", VALIDATION_MISSION_FILE)
        .read_text(encoding="utf-8")
    )
    return parse_mission_text(text, VALIDATION_MISSION_FILE)


def write_validation_plan(path: str) -> None:
    """Regenerate the shipped plan file."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(validation_plan(), fh, indent=1)
        fh.write("\n")
