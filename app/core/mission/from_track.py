"""A mission from a flown track: turning points, altitudes, speeds and dwell, for ``plan-from-log``.

Model (each rule physical, none fitted to a data set):

* The flight is the airborne span of the record (the longest stretch of ``in_air``). Home
  is where it took off; it lands where it touched down.
* **Turning points**: the horizontal track (local north/east metres at home) simplified
  with Ramer-Douglas-Peucker (:func:`rdp`) at ``tolerance_m``: a point is a corner when the
  track leaves the straight line between its neighbours by more than that distance. The
  tolerance is the size of a position error that does not matter for energy (GNSS noise
  and an autopilot's acceptance radius are a few metres; 5 m by default). Corners within
  the tolerance of home or of the touchdown are the vertical columns of the take-off and
  the landing, not waypoints.
* **Altitude** of a corner: the median altitude over :data:`NEIGHBOURHOOD_S` around it.
* **Speed** of a leg: the median ground speed over the middle half (in time) of the leg,
  where an autopilot holds its cruise speed (the ends are acceleration and braking).
* **Dwell** at a corner: the time the vehicle stood there (ground speed below
  :data:`STOPPED_MPS` within the tolerance of the corner and ``alt_tolerance_m`` of its
  altitude), kept as the waypoint's hold
  time when at least :data:`MIN_DWELL_S`.
* **Climb** at take-off: the climb from the ground to the altitude where the horizontal
  motion starts, at its mean rate (altitude gained over the time taken, so the climb's
  duration is kept, between 10 % and 90 % of the climb, past the lift-off and before the
  levelling). **Descent** to the touchdown: its altitude-over-time curve simplified with RDP
  at ``alt_tolerance_m`` of altitude (:func:`rdp_profile`) so that a descent that slows down
  near the ground (a DJI lands that way) becomes a few vertical steps, each at its own mean rate.

:func:`progress_from_track` marks, for a log without mission progress, the item of such a
route flown at each sample (where the track passes its targets), so that ``fit-flight`` can
learn the vehicle's flight model from the track alone (:mod:`app.core.mission.track_fit`).

:func:`route_to_qgc_plan` writes the route as a QGroundControl plan: TAKEOFF to the cruise
altitude after DO_CHANGE_SPEED (type 2, climb), per leg DO_CHANGE_SPEED (type 1, ground
speed) and WAYPOINT (hold time), the descent steps as waypoints above the touchdown after
DO_CHANGE_SPEED (type 3, descent), and LAND.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.core.mission import commands as cmd
from app.core.mission.legs import Leg, local_ne_m

FloatArray = NDArray[np.float64]

DEFAULT_TOLERANCE_M = 5.0
DEFAULT_ALT_TOLERANCE_M = 2.0
NEIGHBOURHOOD_S = 2.0
STOPPED_MPS = 0.5
MIN_DWELL_S = 1.0
MIN_STEP_S = 3.0
"""A descent step shorter than this is a transient, merged into its neighbour."""
MIN_MOVING_MPS = 0.5


@dataclass(frozen=True)
class TrackWaypoint:
    """One turning point: position, altitude above home, the ground speed of the leg that
    arrives at it (m/s) and the time it stood there (s)."""

    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    speed_mps: float
    hold_s: float


@dataclass(frozen=True)
class DescentStep:
    """Down to ``alt_rel_m`` above the touchdown point at ``rate_mps`` (positive)."""

    alt_rel_m: float
    rate_mps: float


@dataclass(frozen=True)
class TrackRoute:
    """A route read from a track (see the module docstring)."""

    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float | None
    takeoff_alt_m: float
    climb_rate_mps: float
    waypoints: tuple[TrackWaypoint, ...]
    descent: tuple[DescentStep, ...]
    land_lat_deg: float
    land_lon_deg: float
    cruise_speed_mps: float
    tolerance_m: float
    airborne_s: float


def rdp(points: FloatArray, tolerance: float) -> NDArray[np.int64]:
    """Ramer-Douglas-Peucker: indices of the points kept, shape (K,), first and last included.

    ``points`` has shape (N, D); a point is kept when it is farther than ``tolerance`` from
    the segment joining the kept points around it.
    """
    n = len(points)
    if n <= 2:
        return np.arange(n, dtype=np.int64)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:  # iterative: a long track would exceed the recursion limit
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = points[i], points[j]
        seg = b - a
        length2 = float(seg @ seg)
        p = points[i + 1 : j] - a
        if length2 > 0:
            u = np.clip(p @ seg / length2, 0.0, 1.0)
            d = np.linalg.norm(p - np.outer(u, seg), axis=1)
        else:
            d = np.linalg.norm(p, axis=1)
        k = int(np.argmax(d))
        if d[k] > tolerance:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep).astype(np.int64)


def rdp_profile(x: FloatArray, y: FloatArray, tolerance: float) -> NDArray[np.int64]:
    """RDP on a curve ``y(x)`` (shapes (N,)) with the deviation measured along ``y`` only
    (metres of altitude, not a distance mixing seconds and metres): indices kept, shape (K,)."""
    n = x.size
    if n <= 2:
        return np.arange(n, dtype=np.int64)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        chord = np.interp(x[i + 1 : j], [x[i], x[j]], [y[i], y[j]])
        d = np.abs(y[i + 1 : j] - chord)
        k = int(np.argmax(d))
        if d[k] > tolerance:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep).astype(np.int64)


def _airborne_span(in_air: NDArray[np.bool_]) -> tuple[int, int]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], in_air.astype(int), [0]])))
    starts, stops = edges[::2], edges[1::2]
    if starts.size == 0:
        raise ValueError("the track has no airborne samples: nothing was flown")
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])


def route_from_track(
    time_s: FloatArray,
    lat_deg: FloatArray,
    lon_deg: FloatArray,
    alt_m: FloatArray,
    v_h_mps: FloatArray,
    in_air: NDArray[np.bool_],
    *,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    alt_tolerance_m: float = DEFAULT_ALT_TOLERANCE_M,
    home_alt_amsl_m: float | None = None,
) -> TrackRoute:
    """The route flown in a track; arrays of shape (N,), ``alt_m`` above the take-off point.

    Raises
    ------
    ValueError
        No airborne samples, no position in the air, a tolerance that is not positive, or a
        flight that never leaves the ground.
    """
    for name, tol in (("tolerance_m", tolerance_m), ("alt_tolerance_m", alt_tolerance_m)):
        if not (math.isfinite(tol) and tol > 0):
            raise ValueError(f"{name} must be a positive number of metres, got {tol!r}")
    a, b = _airborne_span(np.asarray(in_air, dtype=bool))
    sl = slice(a, b)
    t, lat, lon = time_s[sl], lat_deg[sl], lon_deg[sl]
    alt, vh = alt_m[sl], v_h_mps[sl]
    ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt)
    if ok.sum() < 3:
        raise ValueError("the airborne track has fewer than 3 samples with position and altitude")
    t, lat, lon, alt, vh = t[ok], lat[ok], lon[ok], alt[ok], np.nan_to_num(vh[ok])
    alt = alt - alt[0]  # above the point it took off from
    north, east = local_ne_m(float(lat[0]), float(lon[0]), lat, lon)
    xy = np.column_stack([north, east])
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
    from_home = np.hypot(north, east)
    from_land = np.hypot(north - north[-1], east - east[-1])
    away = np.flatnonzero((from_home > tolerance_m) & (from_land > tolerance_m))
    if away.size == 0:
        raise ValueError(
            f"the flight never went farther than {tolerance_m:g} m from where it took off "
            "and landed: there is no route to read"
        )
    depart = int(np.flatnonzero(from_home > tolerance_m)[0])
    arrive = int(np.flatnonzero(from_land > tolerance_m)[-1])

    # climb: ground to the altitude where the horizontal motion starts, at its mean rate
    climb_end = max(depart, 1)
    takeoff_alt = float(np.median(alt[max(climb_end - round(NEIGHBOURHOOD_S / dt), 0) :
                                      climb_end + 1]))  # fmt: skip
    rising = np.flatnonzero(alt[: climb_end + 1] > 0.1 * max(takeoff_alt, 0.0))
    climb_t0 = t[int(rising[0])] if rising.size else t[0]
    top = int(np.argmax(alt[: climb_end + 1] >= 0.9 * takeoff_alt)) if takeoff_alt > 0 else 0
    climb_s = float(t[top] - climb_t0)
    climb_rate = (0.8 * takeoff_alt / climb_s) if climb_s > 0 and takeoff_alt > 0 else math.nan

    corners = rdp(xy, tolerance_m)
    corners = corners[(from_home[corners] > tolerance_m) & (from_land[corners] > tolerance_m)]
    half = max(round(NEIGHBOURHOOD_S / dt), 1)
    waypoints: list[TrackWaypoint] = []
    marks = [depart, *[int(c) for c in corners], arrive]
    for k, idx in enumerate(marks[1:], start=1):
        prev = marks[k - 1]
        span = vh[prev : idx + 1]
        n = span.size
        middle = span[n // 4 : max(n - n // 4, n // 4 + 1)]
        speed = float(np.median(middle)) if middle.size else float("nan")
        lo, hi = max(idx - half, 0), min(idx + half + 1, alt.size)
        wp_alt = float(np.median(alt[lo:hi]))
        # standing at the corner at its altitude (not the vertical descent that may follow)
        near = np.hypot(north - north[idx], east - east[idx]) <= tolerance_m
        level = np.abs(alt - wp_alt) <= alt_tolerance_m
        dwell = float(np.sum(near & level & (vh < STOPPED_MPS)) * dt)
        waypoints.append(
            TrackWaypoint(
                lat_deg=float(lat[idx]),
                lon_deg=float(lon[idx]),
                alt_rel_m=wp_alt,
                speed_mps=speed,
                hold_s=round(dwell, 1) if dwell >= MIN_DWELL_S else 0.0,
            )
        )
    # the last mark is the arrival above the touchdown: its hold is the hover before descent
    moving = [w.speed_mps for w in waypoints if w.speed_mps > MIN_MOVING_MPS]
    if not moving:
        raise ValueError("the track has no leg flown faster than 0.5 m/s")
    cruise = float(np.median(moving))

    # descent: from the arrival above the touchdown to the ground, in steps of its own rates
    tail_t, tail_alt = t[arrive:], alt[arrive:]
    steps: list[DescentStep] = []
    if tail_t.size >= 3:
        knees = [int(k) for k in rdp_profile(tail_t, tail_alt, alt_tolerance_m)]
        i0 = knees[0]
        for i1 in knees[1:]:
            drop = float(tail_alt[i0] - tail_alt[i1])
            dur = float(tail_t[i1] - tail_t[i0])
            if drop <= alt_tolerance_m:  # level: the hover before the descent, not a step
                i0 = i1
                continue
            if dur < MIN_STEP_S and i1 != knees[-1]:  # a transient: extend to the next knee
                continue
            steps.append(DescentStep(alt_rel_m=max(float(tail_alt[i1]), 0.0),
                                     rate_mps=drop / dur))  # fmt: skip
            i0 = i1
    return TrackRoute(
        home_lat_deg=float(lat[0]),
        home_lon_deg=float(lon[0]),
        home_alt_amsl_m=home_alt_amsl_m,
        takeoff_alt_m=max(takeoff_alt, 0.0),
        climb_rate_mps=climb_rate,
        waypoints=tuple(waypoints),
        descent=tuple(steps),
        land_lat_deg=float(lat[-1]),
        land_lon_deg=float(lon[-1]),
        cruise_speed_mps=cruise,
        tolerance_m=tolerance_m,
        airborne_s=float(t[-1] - t[0]),
    )


def route_to_qgc_plan(
    route: TrackRoute, *, speed_mps: float | None = None, climb_rate_mps: float | None = None
) -> dict[str, object]:
    """The route as a QGroundControl ``.plan`` document (what :mod:`app.core.mission.parse` reads).

    ``speed_mps`` flies every leg at that ground speed (a programmed speed) instead of the
    speeds measured on the track; ``climb_rate_mps`` replaces the measured climb rate.
    """
    items: list[dict[str, object]] = []

    def simple(command: int, params: list[object]) -> None:
        items.append({
            "type": "SimpleItem", "command": command, "frame": 3, "params": params,
            "autoContinue": True, "doJumpId": len(items) + 1,
        })  # fmt: skip

    def change_speed(kind: int, value: float) -> None:
        simple(cmd.DO_CHANGE_SPEED, [kind, round(float(value), 3), -1, 0, 0, 0, 0])

    climb = climb_rate_mps if climb_rate_mps is not None else route.climb_rate_mps
    if math.isfinite(climb) and climb > 0:
        change_speed(2, climb)
    home = (route.home_lat_deg, route.home_lon_deg)
    simple(cmd.NAV_TAKEOFF, [0, 0, 0, None, home[0], home[1], round(route.takeoff_alt_m, 2)])
    for w in route.waypoints:
        v = speed_mps if speed_mps is not None else w.speed_mps
        if math.isfinite(v) and v > MIN_MOVING_MPS:
            change_speed(1, v)
        simple(cmd.NAV_WAYPOINT,
               [w.hold_s, 0, 0, None, w.lat_deg, w.lon_deg, round(w.alt_rel_m, 2)])  # fmt: skip
    land = (route.land_lat_deg, route.land_lon_deg)
    for step in route.descent:
        change_speed(3, step.rate_mps)
        if step.alt_rel_m > 0.5:
            simple(cmd.NAV_WAYPOINT,
                   [0, 0, 0, None, land[0], land[1], round(step.alt_rel_m, 2)])  # fmt: skip
    simple(cmd.NAV_LAND, [0, 0, 0, None, land[0], land[1], 0])
    cruise = speed_mps if speed_mps is not None else route.cruise_speed_mps
    home_alt = route.home_alt_amsl_m if route.home_alt_amsl_m is not None else 0.0
    return {
        "fileType": "Plan",
        "groundStation": "FlightMargin plan-from-log",
        "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": 0,
            "vehicleType": 2,
            "cruiseSpeed": round(float(cruise), 3),
            "hoverSpeed": round(float(cruise), 3),
            "plannedHomePosition": [home[0], home[1], home_alt],
            "items": items,
        },
    }


PROGRESS_ALT_TOLERANCE_M = 2.0
"""Vertical distance within which a target counts as reached (the altitude steps of a
``plan-from-log`` descent differ by more: :data:`DEFAULT_ALT_TOLERANCE_M`)."""


def progress_from_track(
    time_s: FloatArray,
    lat_deg: FloatArray,
    lon_deg: FloatArray,
    alt_m: FloatArray,
    v_h_mps: FloatArray,
    in_air: NDArray[np.bool_],
    legs: Sequence[Leg],
    *,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    alt_tolerance_m: float = PROGRESS_ALT_TOLERANCE_M,
) -> NDArray[np.float64]:
    """The mission item the vehicle was flying at each sample, read from its track.

    For logs without mission progress (the M100's CSVs, a ULog without ``mission_result``):
    the items of ``legs`` (planned from the route the same track gives,
    :func:`route_from_track`, so their targets lie on it) are passed in order. An item ends
    where the vehicle passes closest to its last leg's target (3-D distance), within the first
    stretch after the previous item's end that comes within ``tolerance_m`` horizontally and
    ``alt_tolerance_m`` vertically of it, and after the dwell there (ground speed below
    :data:`STOPPED_MPS` within that distance): the moment an autopilot that flies through its
    waypoints switches to the next. The last item (the landing) ends at the touchdown.

    Returns
    -------
    ndarray, shape (N,)
        ``item_index`` of the item flown (``mission_seq`` with offset 0), -1 outside the
        airborne span, as :func:`app.core.mission.flight_model.observe_legs` reads it. Items
        whose targets the vehicle reaches only at the touchdown (a descent step a metre above
        the ground) are not marked: the item reached last takes the landing.

    Raises
    ------
    ValueError
        No airborne samples, no legs, or a target the track never comes near (a route from
        another flight).
    """
    if not legs:
        raise ValueError("no mission legs to follow along the track")
    a, b = _airborne_span(np.asarray(in_air, dtype=bool))
    seq = np.full(np.asarray(time_s).size, -1.0)
    lat, lon = np.asarray(lat_deg[a:b], dtype=float), np.asarray(lon_deg[a:b], dtype=float)
    alt = np.asarray(alt_m[a:b], dtype=float)
    vh = np.nan_to_num(np.asarray(v_h_mps[a:b], dtype=float))
    ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt)
    if ok.sum() < 3:
        raise ValueError("the airborne track has fewer than 3 samples with position and altitude")
    t = np.asarray(time_s[a:b], dtype=float)
    lat, lon, alt = (np.interp(t, t[ok], x[ok]) for x in (lat, lon, alt))
    alt = alt - alt[0]  # above the point it took off from, as the route's altitudes
    home = legs[0]
    # The legs' frame: north/east at home, which the first leg (the take-off column) is over.
    h_lat = home.lat_deg
    h_lon = home.lon_deg
    north, east = local_ne_m(h_lat, h_lon, lat, lon)
    last_leg: dict[int, Leg] = {}
    for lg in legs:
        last_leg[lg.item_index] = lg  # an item's end is its last leg's target
    items = list(dict.fromkeys(lg.item_index for lg in legs))
    start = 0
    for k, item in enumerate(items):
        if k == len(items) - 1:
            seq[a + start : b] = item
            break
        lg = last_leg[item]
        t_n, t_e = local_ne_m(h_lat, h_lon, np.array([lg.lat_deg]), np.array([lg.lon_deg]))
        dh = np.hypot(north[start:] - t_n[0], east[start:] - t_e[0])
        dz = np.abs(alt[start:] - lg.alt_rel_m)
        near = (dh <= tolerance_m) & (dz <= alt_tolerance_m)
        if not near.any():
            raise ValueError(
                f"the track never comes within {tolerance_m:g} m (and {alt_tolerance_m:g} m of "
                f"altitude) of mission item {item}'s target: the route is not this flight's"
            )
        i0 = int(np.argmax(near))
        run_end = i0 + (int(np.argmin(near[i0:])) if not near[i0:].all() else near.size - i0)
        end = i0 + int(np.argmin(np.hypot(dh, dz)[i0:run_end]))
        while end + 1 < run_end and vh[start + end + 1] < STOPPED_MPS:
            end += 1  # the dwell belongs to the item
        seq[a + start : a + start + end + 1] = item
        start = start + end + 1
        if start >= t.size - 1:
            # the last targets are at the touchdown (a descent step a metre above the
            # ground): the item reached last takes the landing
            seq[a + start : b] = item
            break
    return seq
