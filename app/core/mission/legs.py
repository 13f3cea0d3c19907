"""The mission as the autopilot flies it: a list of straight legs between targets.

This is the one interpretation of a mission that the velocity profile
(:mod:`app.core.mission.profile`) and the simulator share. A leg goes in a straight line
from the previous leg's target (the first from home, on the ground) to its own target,
within its horizontal and vertical speed limits, then holds for ``hold_s``.

How commands become legs (PX4 multicopter behaviour, which ArduPilot Copter matches
closely enough for energy):

* TAKEOFF (22): vertical climb at ``takeoff_speed_mps`` (or at the climb speed a
  DO_CHANGE_SPEED type 2 set before it: the plan's own rate) to ``max(item alt,
  MIS_TAKEOFF_ALT)`` above the current position, then a waypoint leg to the item's
  position if it is farther than the acceptance radius. A mission that starts in the air
  with a waypoint gets the same implicit vertical takeoff to that waypoint's altitude
  (PX4 ``Mission::calculate_takeoff_altitude``).
* WAYPOINT (16) and SPLINE_WAYPOINT (82, flown straight): param 1 hold time, param 2
  acceptance radius.
* LOITER_TIME (19): fly there, hold param 1 s. LOITER_TURNS (18): fly there, then param 1
  turns of radius param 3 at the current speed, counted as hold time at the position.
  LOITER_UNLIM (17) and LOITER_TO_ALT (31): fly there (the parser already ended the
  mission at an unlimited loiter).
* LAND (21): fly to above the land position at the current altitude, then descend at
  ``descent_speed_mps`` down to ``LAND_SLOW_ALT_M`` and at ``land_speed_mps`` below it
  (PX4 MPC_LAND_ALT2).
* RTL (20): climb vertically to ``RTL_RETURN_ALT`` if lower (not within
  ``RTL_MIN_DIST_M`` of home), fly home at that altitude at
  the vehicle's cruise speed, then land as above.
* NAV_DELAY (93), CONDITION_DELAY (112): hold param 1 s where the vehicle is (ArduPilot
  only delays DO commands on 112; holding is the conservative reading).
* DO_CHANGE_SPEED (178): param 1 type 0/1 sets the horizontal speed, 2 climb, 3 descent,
  to param 2 m/s (-1 unchanged, -2 back to default), capped at the vehicle maximum.
* Everything else (yaw, camera, gimbal, ROI) does not move the vehicle.

Positions are in a local NED frame at home (down positive, ``down_m = -alt``), north/east
from an azimuthal equidistant projection so that the distance to home is exact; each
leg's ``horizontal_m`` is the great-circle (haversine) distance from the previous target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.core.mission import commands as cmd
from app.core.mission.model import Mission
from app.core.vehicle import NavigationLimits

EARTH_RADIUS_M = 6_371_008.8
"""Mean Earth radius (IUGG), for haversine distances."""

LAND_SLOW_ALT_M = 5.0
"""Below this altitude a landing descends at land speed (PX4 MPC_LAND_ALT2)."""

RTL_MIN_DIST_M = 10.0
"""Closer to home than this, RTL lands without climbing first (PX4 RTL_MIN_DIST)."""

LEG_KINDS = ("takeoff", "waypoint", "loiter", "land", "rtl-return", "hold")


@dataclass(frozen=True)
class Leg:
    """One straight leg of the flight.

    Attributes
    ----------
    kind : str
        One of ``LEG_KINDS``.
    north_m, east_m, down_m : float
        Target in the local NED frame at home (``down_m`` positive down: -altitude).
    horizontal_speed_mps : float
        Horizontal speed limit on this leg.
    climb_speed_mps, descent_speed_mps : float
        Vertical speed limits (both positive numbers).
    hold_s : float
        Time held at the target after arrival.
    acceptance_radius_m : float
        Radius at which the autopilot considers the target reached.
    item_index : int
        ``source_index`` of the mission item this leg flies (sequence number, home = 0).
    horizontal_m : float
        Great-circle distance from the previous leg's target, m.
    vertical_m : float
        Change of ``down_m`` from the previous target (positive when descending), m.
    lat_deg, lon_deg, alt_rel_m : float
        The target in geographic terms (altitude above home).
    """

    kind: str
    north_m: float
    east_m: float
    down_m: float
    horizontal_speed_mps: float
    climb_speed_mps: float
    descent_speed_mps: float
    hold_s: float
    acceptance_radius_m: float
    item_index: int
    horizontal_m: float
    vertical_m: float
    lat_deg: float
    lon_deg: float
    alt_rel_m: float


def haversine_m(
    lat1_deg: NDArray[np.float64] | float,
    lon1_deg: NDArray[np.float64] | float,
    lat2_deg: NDArray[np.float64] | float,
    lon2_deg: NDArray[np.float64] | float,
) -> NDArray[np.float64]:
    """Great-circle distance in m (broadcasting arrays of degrees)."""
    p1, p2 = np.radians(lat1_deg), np.radians(lat2_deg)
    dp = p2 - p1
    dl = np.radians(np.asarray(lon2_deg) - np.asarray(lon1_deg))
    h = np.sin(dp / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return np.asarray(2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0))))


def local_ne_m(
    home_lat_deg: float,
    home_lon_deg: float,
    lat_deg: NDArray[np.float64],
    lon_deg: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """North and east of home, azimuthal equidistant (exact distance and bearing from home)."""
    d = haversine_m(home_lat_deg, home_lon_deg, lat_deg, lon_deg)
    p1, p2 = math.radians(home_lat_deg), np.radians(lat_deg)
    dl = np.radians(np.asarray(lon_deg) - home_lon_deg)
    bearing = np.arctan2(
        np.sin(dl) * np.cos(p2), math.cos(p1) * np.sin(p2) - math.sin(p1) * np.cos(p2) * np.cos(dl)
    )
    return d * np.cos(bearing), d * np.sin(bearing)


@dataclass
class _State:
    lat: float
    lon: float
    alt: float
    airborne: bool
    speed: float
    climb: float
    descent: float
    climb_set: bool = False


def plan_legs(mission: Mission, nav: NavigationLimits) -> tuple[Leg, ...]:
    """Resolve a mission into the legs the autopilot will fly (see the module notes).

    Parameters
    ----------
    mission : Mission
        Parsed, with DO_JUMP unrolled (every parser returns it so).
    nav : NavigationLimits
        The vehicle's speeds, accelerations and default altitudes.

    Returns
    -------
    tuple of Leg, length L
        Empty only if the mission never leaves the ground.
    """
    default_speed = min(
        mission.hover_speed_mps if mission.hover_speed_mps is not None else nav.cruise_speed_mps,
        nav.max_horizontal_speed_mps,
    )
    home = mission.home
    st = _State(
        home.lat_deg,
        home.lon_deg,
        0.0,
        False,
        default_speed,
        nav.climb_speed_mps,
        nav.descent_speed_mps,
    )
    # (kind, lat, lon, alt, h_speed, climb, descent, hold, accept, item)
    raw: list[tuple[str, float, float, float, float, float, float, float, float, int]] = []

    def add(
        kind: str,
        lat: float,
        lon: float,
        alt: float,
        item: int,
        *,
        hold: float = 0.0,
        accept: float = nav.acceptance_radius_m,
        speed: float | None = None,
        climb: float | None = None,
        descent: float | None = None,
    ) -> None:
        raw.append(
            (
                kind,
                lat,
                lon,
                alt,
                st.speed if speed is None else speed,
                st.climb if climb is None else climb,
                st.descent if descent is None else descent,
                hold,
                accept,
                item,
            )
        )
        st.lat, st.lon, st.alt = lat, lon, alt

    def far(lat: float, lon: float, accept: float) -> bool:
        return float(haversine_m(st.lat, st.lon, lat, lon)) > accept

    def land_here(item: int) -> None:
        if st.alt > LAND_SLOW_ALT_M:
            add("land", st.lat, st.lon, LAND_SLOW_ALT_M, item)
        if st.alt > 0.0:
            add("land", st.lat, st.lon, 0.0, item, descent=nav.land_speed_mps)
        st.airborne = False

    def take_off(alt: float, item: int) -> None:
        add(
            "takeoff",
            st.lat,
            st.lon,
            max(alt, nav.takeoff_alt_m),
            item,
            climb=st.climb if st.climb_set else nav.takeoff_speed_mps,
        )
        st.airborne = True

    for it in mission.items:  # sequential: each item acts on the state the previous left
        c, p = it.command, it.params
        accept = (
            p[1]
            if c == cmd.NAV_WAYPOINT and math.isfinite(p[1]) and p[1] > 0
            else nav.acceptance_radius_m
        )
        if c in (cmd.NAV_TAKEOFF, cmd.NAV_VTOL_TAKEOFF) and not st.airborne:
            take_off(it.alt_rel_m, it.source_index)
            if far(it.lat_deg, it.lon_deg, accept):
                add("waypoint", it.lat_deg, it.lon_deg, st.alt, it.source_index)
        elif c in cmd.POSITIONAL and c not in (cmd.NAV_LAND, cmd.NAV_VTOL_LAND):
            if not st.airborne:
                take_off(it.alt_rel_m, it.source_index)
            hold = 0.0
            kind = "waypoint"
            if c in (cmd.NAV_WAYPOINT, cmd.NAV_SPLINE_WAYPOINT, cmd.NAV_LOITER_TIME):
                hold = p[0] if math.isfinite(p[0]) and p[0] > 0 else 0.0
            if c == cmd.NAV_LOITER_TURNS:
                radius = abs(p[2]) if math.isfinite(p[2]) and p[2] != 0 else nav.acceptance_radius_m
                turns = abs(p[0]) if math.isfinite(p[0]) else 0.0
                hold = turns * 2 * math.pi * radius / st.speed
            if c in (
                cmd.NAV_LOITER_UNLIM,
                cmd.NAV_LOITER_TURNS,
                cmd.NAV_LOITER_TIME,
                cmd.NAV_LOITER_TO_ALT,
            ):
                kind = "loiter"
            add(
                kind,
                it.lat_deg,
                it.lon_deg,
                it.alt_rel_m,
                it.source_index,
                hold=hold,
                accept=accept,
            )
        elif c in (cmd.NAV_LAND, cmd.NAV_VTOL_LAND) and st.airborne:
            if far(it.lat_deg, it.lon_deg, accept):
                add("waypoint", it.lat_deg, it.lon_deg, st.alt, it.source_index)
            land_here(it.source_index)
        elif c == cmd.NAV_RETURN_TO_LAUNCH and st.airborne:
            near = not far(home.lat_deg, home.lon_deg, RTL_MIN_DIST_M)
            rtl_alt = st.alt if near else max(st.alt, nav.rtl_return_alt_m)
            if rtl_alt > st.alt:
                add("rtl-return", st.lat, st.lon, rtl_alt, it.source_index)
            if far(home.lat_deg, home.lon_deg, nav.acceptance_radius_m):
                add(
                    "rtl-return",
                    home.lat_deg,
                    home.lon_deg,
                    rtl_alt,
                    it.source_index,
                    speed=min(nav.cruise_speed_mps, nav.max_horizontal_speed_mps),
                )
            land_here(it.source_index)
        elif c in (cmd.NAV_DELAY, cmd.CONDITION_DELAY) and st.airborne:
            if math.isfinite(p[0]) and p[0] > 0:
                add("hold", st.lat, st.lon, st.alt, it.source_index, hold=p[0])
        elif c == cmd.DO_CHANGE_SPEED:
            _change_speed(st, p[0], p[1], nav, default_speed)
    return _finish(raw, mission)


def _change_speed(
    st: _State, kind: float, value: float, nav: NavigationLimits, default: float
) -> None:
    if not math.isfinite(value) or value == -1:
        return
    k = int(kind) if math.isfinite(kind) else 1
    if k in (0, 1):
        st.speed = default if value <= 0 else min(value, nav.max_horizontal_speed_mps)
    elif k == 2:
        st.climb = nav.climb_speed_mps if value <= 0 else value
        st.climb_set = value > 0
    elif k == 3:
        st.descent = nav.descent_speed_mps if value <= 0 else value


def _finish(
    raw: list[tuple[str, float, float, float, float, float, float, float, float, int]],
    mission: Mission,
) -> tuple[Leg, ...]:
    if not raw:
        return ()
    home = mission.home
    cols = list(zip(*raw, strict=True))
    lat = np.asarray(cols[1], dtype=float)
    lon = np.asarray(cols[2], dtype=float)
    alt = np.asarray(cols[3], dtype=float)
    north, east = local_ne_m(home.lat_deg, home.lon_deg, lat, lon)
    prev_lat = np.concatenate([[home.lat_deg], lat[:-1]])
    prev_lon = np.concatenate([[home.lon_deg], lon[:-1]])
    prev_alt = np.concatenate([[0.0], alt[:-1]])
    horizontal = haversine_m(prev_lat, prev_lon, lat, lon)
    vertical = prev_alt - alt  # change of down_m
    return tuple(
        Leg(
            kind=r[0],
            north_m=float(north[k]),
            east_m=float(east[k]),
            down_m=float(-alt[k]),
            horizontal_speed_mps=float(r[4]),
            climb_speed_mps=float(r[5]),
            descent_speed_mps=float(r[6]),
            hold_s=float(r[7]),
            acceptance_radius_m=float(r[8]),
            item_index=int(r[9]),
            horizontal_m=float(horizontal[k]),
            vertical_m=float(vertical[k]),
            lat_deg=float(lat[k]),
            lon_deg=float(lon[k]),
            alt_rel_m=float(alt[k]),
        )
        for k, r in enumerate(raw)
    )
