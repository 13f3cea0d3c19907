"""Regenerate the flight path of a QGroundControl StructureScan, which the ``.plan`` does not store.

A StructureScan ComplexItem keeps only its inputs (structure polygon, layers, altitudes,
camera distance); QGroundControl builds the mission items when it uploads the mission.
This module rebuilds those items the way QGroundControl does, so that the mission can be
evaluated. The behaviour follows QGroundControl's source (read in ``mavlink/qgroundcontrol``,
``src/MissionManager/StructureScanComplexItem.cc``: ``appendMissionItems``,
``_rebuildFlightPolygon``, ``_recalcLayerInfo``, ``lastSequenceNumber``; and
``src/MissionManager/QGCMapPolygon.cc``: ``offset``, ``nedPolygon``; ``src/QGCGeo.cc``:
``convertGeoToNed``), summarised here:

Flight polygon (``_rebuildFlightPolygon`` + ``QGCMapPolygon::offset``)
    The structure polygon is projected on a local tangent plane at its vertex 0 (azimuthal
    equidistant projection on a sphere of radius 6 371 000 m, ``convertGeoToNed``). Each
    edge is moved sideways by ``CameraCalc.DistanceToSurface`` = d, and flight vertex k is
    the intersection of the moved edges k-1 and k. That point lies on the bisector of the
    two edge normals, at d / sin(alpha / 2) from structure vertex k (alpha the interior
    angle): P_k = S_k + d (n_{k-1} + n_k) / (1 + n_{k-1} . n_k), with n the unit outward
    normals. Flight vertex k therefore belongs to structure vertex k, and every flight edge
    is parallel to its structure edge at distance d.

Layers (``appendMissionItems``, ``_recalcLayerInfo``), format version 3
    The layer spacing is ``CameraCalc.AdjustedFootprintFrontal`` = F. With
    ``StartFromTop`` the first layer is at ``StructureHeight`` - F/2 and each next one F
    lower; otherwise the first is at ``ScanBottomAlt`` + F/2 and each next one F higher.
    ``StructureHeight`` is the altitude of the structure's top (QGC's layer count is
    ceil((StructureHeight - ScanBottomAlt) / F), at least 1), and all altitudes are above
    home (``MAV_FRAME_GLOBAL_RELATIVE_ALT``; ``DistanceToSurfaceRelative`` does not change
    the items QGC writes).

Items (``appendMissionItems``, ``lastSequenceNumber``), format version 3
    entrance waypoint at flight vertex 0 and ``EntranceAltitude``; DO_SET_ROI_WPNEXT_OFFSET
    (camera pitched by ``GimbalPitch``, yawed 90 deg toward the structure); then for each
    layer: waypoints at flight vertices 0, 1, ..., n-1 and vertex 0 again (the loop closed,
    n + 1 waypoints), a DO_SET_CAM_TRIGG_DIST start (``AdjustedFootprintSide``) after the
    first of them and a stop after the last; DO_SET_ROI_NONE; exit waypoint at flight
    vertex 0 and ``EntranceAltitude``. That is layers x (n + 3) + 4 items, of which
    layers x (n + 1) + 2 are waypoints. Waypoints have no hold, acceptance radius 0 (the
    vehicle default) and yaw unchanged.

Version 2 (older QGroundControl, ``"Altitude"`` and ``"altitudeRelative"`` keys)
    Layers always go bottom up, layer k at ``Altitude`` + F/2 + k F; there is no entrance
    or exit waypoint; the waypoints are relative to home when ``altitudeRelative`` is true
    and above mean sea level otherwise. Item order: DO_SET_ROI_WPNEXT_OFFSET, per layer
    (vertex 0, trigger start, vertices 1..n-1, vertex 0, trigger stop), DO_SET_ROI_NONE.
    Other versions are refused.

Assumptions where the file cannot say what QGroundControl would do
    * The entry vertex is 0: QGC lets the user rotate it (``rotateEntryPoint``) but does not
      save it, so a reloaded plan starts at vertex 0 as well.
    * The stored ``Layers`` is used. If it disagrees with ceil((StructureHeight -
      ScanBottomAlt) / F) (version 3), the path is still built with the stored count and a
      warning says so: QGC recomputes the count when it loads the heights.
    * QGC moves each edge to its *left* in the east-north plane, which is outward for the
      clockwise polygons its editor draws and inward for a counter-clockwise one. Here the
      offset is always outward (the camera keeps its distance from the structure's
      surface) and a counter-clockwise polygon gets a warning.
    * Where two adjacent edges are collinear QGC's line intersection fails and it keeps the
      polygon un-offset; here the vertex moves by d along the common normal (the limit of
      the formula above).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.core.mission import commands as cmd
from app.core.mission.model import MissionItem

QGC_EARTH_RADIUS_M = 6_371_000.0
"""Sphere radius of QGroundControl's ``convertGeoToNed`` / ``convertNedToGeo``."""

MAX_GENERATED_ITEMS = 200_000
"""Largest StructureScan expansion accepted (layers x vertices); beyond it the item is refused."""

DO_SET_ROI_WPNEXT_OFFSET = 196
DO_SET_ROI_NONE = 197
DO_SET_CAM_TRIGG_DIST = 206

_NAN = math.nan


class StructureScanError(ValueError):
    """A StructureScan whose inputs cannot give a path; ``field`` names the offending key."""

    def __init__(self, message: str, field: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True, eq=False)
class StructureScanPath:
    """The regenerated StructureScan.

    Attributes
    ----------
    version : int
        The item's format version (2 or 3).
    structure_ne_m : ndarray, shape (n, 2)
        Structure polygon, north and east in m on the tangent plane at its vertex 0.
    flight_ne_m : ndarray, shape (n, 2)
        Flight polygon (structure offset outward by the camera distance), same plane.
    flight_lat_deg, flight_lon_deg : ndarray, shape (n,)
        Flight polygon vertices, WGS-84 degrees.
    layer_alt_m : ndarray, shape (layers,)
        Layer altitudes in flight order, in the waypoints' frame (above home, or AMSL for a
        version 2 item with ``altitudeRelative`` false).
    entrance_alt_m : float or None
        Entrance and exit waypoint altitude (version 3), None for version 2.
    distance_to_surface_m : float
        The offset d.
    clockwise : bool
        Winding of the structure polygon as stored (seen from above, north up).
    items : tuple of MissionItem
        The mission items QGroundControl would upload, in order.
    warnings : tuple of str
        What was assumed or noticed.
    """

    version: int
    structure_ne_m: NDArray[np.float64]
    flight_ne_m: NDArray[np.float64]
    flight_lat_deg: NDArray[np.float64]
    flight_lon_deg: NDArray[np.float64]
    layer_alt_m: NDArray[np.float64]
    entrance_alt_m: float | None
    distance_to_surface_m: float
    clockwise: bool
    items: tuple[MissionItem, ...]
    warnings: tuple[str, ...]

    @property
    def n_waypoints(self) -> int:
        return sum(1 for it in self.items if it.command == cmd.NAV_WAYPOINT)


# ----------------------------------------------------------------------------- geometry


def geo_to_ne_m(
    lat_deg: NDArray[np.float64],
    lon_deg: NDArray[np.float64],
    origin_lat_deg: float,
    origin_lon_deg: float,
) -> NDArray[np.float64]:
    """Azimuthal equidistant projection as QGroundControl's ``convertGeoToNed``.

    Parameters
    ----------
    lat_deg, lon_deg : ndarray, shape (n,)
    origin_lat_deg, origin_lon_deg : float
        Tangent point.

    Returns
    -------
    ndarray, shape (n, 2)
        North and east in m.
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    dlon = np.radians(np.asarray(lon_deg, dtype=float)) - math.radians(origin_lon_deg)
    lat0 = math.radians(origin_lat_deg)
    cos_c = math.sin(lat0) * np.sin(lat) + math.cos(lat0) * np.cos(lat) * np.cos(dlon)
    c = np.arccos(np.clip(cos_c, -1.0, 1.0))
    sin_c = np.sin(c)
    # k = c / sin c tends to 1 at the origin, where QGC short-circuits too
    k = np.where(c < 1e-12, 1.0, c / np.where(sin_c == 0.0, 1.0, sin_c))
    north = k * (math.cos(lat0) * np.sin(lat) - math.sin(lat0) * np.cos(lat) * np.cos(dlon))
    east = k * np.cos(lat) * np.sin(dlon)
    return np.column_stack([north, east]) * QGC_EARTH_RADIUS_M


def ne_m_to_geo(
    ne_m: NDArray[np.float64], origin_lat_deg: float, origin_lon_deg: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse of :func:`geo_to_ne_m` (QGroundControl's ``convertNedToGeo``).

    Parameters
    ----------
    ne_m : ndarray, shape (n, 2)
        North and east in m.

    Returns
    -------
    lat_deg, lon_deg : ndarray, shape (n,)
    """
    x = np.asarray(ne_m, dtype=float)[:, 0] / QGC_EARTH_RADIUS_M
    y = np.asarray(ne_m, dtype=float)[:, 1] / QGC_EARTH_RADIUS_M
    lat0, lon0 = math.radians(origin_lat_deg), math.radians(origin_lon_deg)
    c = np.hypot(x, y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    safe_c = np.where(c == 0.0, 1.0, c)
    lat = np.where(
        c == 0.0,
        lat0,
        np.arcsin(np.clip(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / safe_c, -1, 1)),
    )
    lon = np.where(
        c == 0.0,
        lon0,
        lon0 + np.arctan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c),
    )
    return np.degrees(lat), (np.degrees(lon) + 180.0) % 360.0 - 180.0


def signed_area_m2(ne_m: NDArray[np.float64]) -> float:
    """Shoelace area in the east-north plane: negative for a clockwise polygon (seen from above).

    Parameters
    ----------
    ne_m : ndarray, shape (n, 2)
        North and east in m.
    """
    east, north = ne_m[:, 1], ne_m[:, 0]
    return 0.5 * float(np.sum(east * np.roll(north, -1) - np.roll(east, -1) * north))


def offset_polygon(ne_m: NDArray[np.float64], distance_m: float) -> NDArray[np.float64]:
    """Move every edge of a polygon outward by ``distance_m``; vertices at the new corners.

    P_k = S_k + d (n_{k-1} + n_k) / (1 + n_{k-1} . n_k), the intersection of the moved
    edges k-1 and k (QGroundControl's ``QGCMapPolygon::offset``), for either winding.

    Parameters
    ----------
    ne_m : ndarray, shape (n, 2)
        Polygon vertices, north and east in m, n >= 3, no repeated closing vertex.
    distance_m : float
        Offset d > 0.

    Returns
    -------
    ndarray, shape (n, 2)
        Offset polygon; vertex k belongs to input vertex k.

    Raises
    ------
    ValueError
        A zero-length edge, or an edge that doubles back on the previous one.
    """
    p = np.asarray(ne_m, dtype=float)
    edge = np.roll(p, -1, axis=0) - p  # edge k runs from vertex k to k+1
    length = np.hypot(edge[:, 0], edge[:, 1])
    if np.any(length < 1e-6):
        k = int(np.argmax(length < 1e-6))
        raise ValueError(f"vertices {k} and {(k + 1) % len(p)} coincide (zero-length edge)")
    t = edge / length[:, None]
    # outward = left of the direction of travel for a clockwise polygon (east-north plane)
    side = 1.0 if signed_area_m2(p) < 0 else -1.0
    # left of (tn, te) in the east-north plane is (north=te, east=-tn)
    normal = side * np.column_stack([t[:, 1], -t[:, 0]])
    prev = np.roll(normal, 1, axis=0)
    denom = 1.0 + np.sum(prev * normal, axis=1)
    if np.any(denom < 1e-9):
        k = int(np.argmax(denom < 1e-9))
        raise ValueError(f"the polygon doubles back on itself at vertex {k}")
    return p + distance_m * (prev + normal) / denom[:, None]


# ----------------------------------------------------------------------------- inputs


def _number(obj: Mapping[str, Any], key: str, field: str, *, default: float | None = None) -> float:
    if key not in obj or obj[key] is None:
        if default is not None:
            return default
        raise StructureScanError(f"'{key}' is missing", field)
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StructureScanError(f"expected a number, got {value!r}", field)
    f = float(value)
    if not math.isfinite(f):
        raise StructureScanError(f"{value!r} is not a finite number", field)
    return f


def _polygon(item: Mapping[str, Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    poly = item.get("polygon")
    if poly is None:
        raise StructureScanError("the structure polygon is missing", "polygon")
    if not isinstance(poly, list):
        raise StructureScanError("expected a list of [latitude, longitude]", "polygon")
    if len(poly) < 3:
        raise StructureScanError(
            f"the structure polygon has {len(poly)} vertices; at least 3 are needed", "polygon"
        )
    lat = np.empty(len(poly))
    lon = np.empty(len(poly))
    for k, v in enumerate(poly):
        f = f"polygon[{k}]"
        if not isinstance(v, list) or len(v) < 2:
            raise StructureScanError("expected [latitude, longitude]", f)
        for j, (name, limit) in enumerate((("latitude", 90.0), ("longitude", 180.0))):
            x = v[j]
            if isinstance(x, bool) or not isinstance(x, int | float):
                raise StructureScanError(f"{name} {x!r} is not a number", f"{f}[{j}]")
            if not (math.isfinite(x) and abs(x) <= limit):
                raise StructureScanError(
                    f"{name} {x!r} is not a finite value within +/-{limit:g} deg", f"{f}[{j}]"
                )
        lat[k], lon[k] = float(v[0]), float(v[1])
    return lat, lon


def _layers(item: Mapping[str, Any]) -> int:
    n = _number(item, "Layers", "Layers")
    if n != int(n) or n < 1:
        raise StructureScanError(f"Layers must be a positive whole number, got {n:g}", "Layers")
    return int(n)


# ----------------------------------------------------------------------------- items


def _waypoint(seq: int, lat: float, lon: float, alt: float, frame: int) -> MissionItem:
    return MissionItem(seq, cmd.NAV_WAYPOINT, frame, (0.0, 0.0, 0.0, _NAN), lat, lon, alt)


def _command(seq: int, command: int, params: tuple[float, float, float, float]) -> MissionItem:
    return MissionItem(seq, command, cmd.FRAME_MISSION, params, 0.0, 0.0, 0.0)


def structure_scan_path(item: Mapping[str, Any], *, first_seq: int) -> StructureScanPath:
    """Rebuild a StructureScan ComplexItem's mission items as QGroundControl would.

    Parameters
    ----------
    item : mapping
        The ComplexItem's JSON object (``"complexItemType": "StructureScan"``).
    first_seq : int
        Sequence number (``source_index``) of the first generated item; the others follow.

    Returns
    -------
    StructureScanPath

    Raises
    ------
    StructureScanError
        Unsupported version, missing or malformed polygon (fewer than 3 vertices, NaN,
        out-of-range or coincident vertices), non-positive layers, camera distance or layer
        spacing, a layer below home, or an expansion beyond :data:`MAX_GENERATED_ITEMS`.
    """
    version_raw = item.get("version")
    version = _number(item, "version", "version")
    if version not in (2.0, 3.0):
        raise StructureScanError(
            f"StructureScan format version {version_raw!r} is not supported (versions 2 and 3 are)",
            "version",
        )
    camera = item.get("CameraCalc")
    if not isinstance(camera, Mapping):
        raise StructureScanError("'CameraCalc' is missing or not an object", "CameraCalc")
    distance = _number(camera, "DistanceToSurface", "CameraCalc.DistanceToSurface")
    if distance <= 0:
        raise StructureScanError(
            f"the camera distance to the structure must be positive, got {distance:g} m",
            "CameraCalc.DistanceToSurface",
        )
    spacing = _number(camera, "AdjustedFootprintFrontal", "CameraCalc.AdjustedFootprintFrontal")
    if spacing <= 0:
        raise StructureScanError(
            f"the layer spacing must be positive, got {spacing:g} m",
            "CameraCalc.AdjustedFootprintFrontal",
        )
    trigger = _number(
        camera, "AdjustedFootprintSide", "CameraCalc.AdjustedFootprintSide", default=0.0
    )
    layers = _layers(item)
    lat, lon = _polygon(item)
    n = len(lat)
    if layers * (n + 3) + 4 > MAX_GENERATED_ITEMS:
        raise StructureScanError(
            f"{layers} layers x {n} vertices expand to more than {MAX_GENERATED_ITEMS} items",
            "Layers",
        )
    # GimbalPitch goes into ROI_WPNEXT_OFFSET's param5 in QGC: checked, but no effect on the path
    _number(item, "GimbalPitch", "GimbalPitch", default=0.0)
    warn: list[str] = []

    if version == 3.0:
        top = _number(item, "StructureHeight", "StructureHeight")
        bottom = _number(item, "ScanBottomAlt", "ScanBottomAlt")
        entrance_alt = _number(item, "EntranceAltitude", "EntranceAltitude")
        entrance: float | None = entrance_alt
        from_top = item.get("StartFromTop", False)
        if not isinstance(from_top, bool):
            raise StructureScanError(f"expected true or false, got {from_top!r}", "StartFromTop")
        qgc_layers = max(math.ceil(max(top - bottom, 0.0) / spacing), 1)
        if qgc_layers != layers:
            warn.append(
                f"Layers = {layers} but (StructureHeight - ScanBottomAlt) / layer spacing gives "
                f"{qgc_layers}; the stored {layers} is used (QGroundControl may recompute it)"
            )
        k = np.arange(layers, dtype=float)
        layer_alt = (
            top - spacing / 2 - k * spacing if from_top else bottom + spacing / 2 + k * spacing
        )
        frame = cmd.FRAME_GLOBAL_RELATIVE_ALT
        lowest = min(float(layer_alt.min()), entrance_alt)
        if lowest < 0:
            raise StructureScanError(
                f"a StructureScan altitude of {lowest:.1f} m is below home (ScanBottomAlt "
                f"{bottom:g}, StructureHeight {top:g}, EntranceAltitude {entrance:g}, layer "
                f"spacing {spacing:g} m)",
                "ScanBottomAlt" if layer_alt.min() == lowest else "EntranceAltitude",
            )
    else:
        base = _number(item, "Altitude", "Altitude")
        relative = item.get("altitudeRelative", True)
        if not isinstance(relative, bool):
            raise StructureScanError(
                f"expected true or false, got {relative!r}", "altitudeRelative"
            )
        entrance = None
        layer_alt = base + spacing / 2 + np.arange(layers, dtype=float) * spacing
        frame = cmd.FRAME_GLOBAL_RELATIVE_ALT if relative else cmd.FRAME_GLOBAL
        if relative and layer_alt.min() < 0:
            raise StructureScanError(
                f"the lowest layer, at {layer_alt.min():.1f} m, is below home", "Altitude"
            )

    structure = geo_to_ne_m(lat, lon, float(lat[0]), float(lon[0]))
    clockwise = signed_area_m2(structure) < 0
    if abs(signed_area_m2(structure)) < 1e-3:
        raise StructureScanError("the structure polygon has no area", "polygon")
    try:
        flight = offset_polygon(structure, distance)
    except ValueError as exc:
        raise StructureScanError(f"cannot offset the structure polygon: {exc}", "polygon") from exc
    if not clockwise:
        warn.append(
            "the structure polygon is counter-clockwise: it is offset outward here, but "
            "QGroundControl offsets to the left of each edge (outward only for a clockwise "
            "polygon); check the path in QGroundControl"
        )
    flat, flon = ne_m_to_geo(flight, float(lat[0]), float(lon[0]))

    seq = first_seq
    out: list[MissionItem] = []

    def emit(it_: MissionItem) -> None:
        nonlocal seq
        out.append(it_)
        seq += 1

    # the entry vertex is 0, and each layer closes its loop back to it
    loop = [*range(n), 0]
    if entrance is not None:
        emit(_waypoint(seq, float(flat[0]), float(flon[0]), entrance, frame))
    emit(_command(seq, DO_SET_ROI_WPNEXT_OFFSET, (0.0, 0.0, 0.0, 0.0)))
    for alt in layer_alt:  # loops over layers (a few), vertices within
        for j, v in enumerate(loop):
            emit(_waypoint(seq, float(flat[v]), float(flon[v]), float(alt), frame))
            if j == 0:
                emit(_command(seq, DO_SET_CAM_TRIGG_DIST, (trigger, 0.0, 1.0, 0.0)))
        emit(_command(seq, DO_SET_CAM_TRIGG_DIST, (0.0, 0.0, 0.0, 0.0)))
    emit(_command(seq, DO_SET_ROI_NONE, (0.0, 0.0, 0.0, 0.0)))
    if entrance is not None:
        emit(_waypoint(seq, float(flat[0]), float(flon[0]), entrance, frame))

    return StructureScanPath(
        version=int(version),
        structure_ne_m=structure,
        flight_ne_m=flight,
        flight_lat_deg=flat,
        flight_lon_deg=flon,
        layer_alt_m=np.asarray(layer_alt, dtype=float),
        entrance_alt_m=entrance,
        distance_to_surface_m=distance,
        clockwise=clockwise,
        items=tuple(out),
        warnings=tuple(warn),
    )


def structure_scan_items(item: Mapping[str, Any], *, first_seq: int) -> list[MissionItem]:
    """The mission items of :func:`structure_scan_path` only."""
    return list(structure_scan_path(item, first_seq=first_seq).items)
