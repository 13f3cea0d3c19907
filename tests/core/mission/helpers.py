"""Test helpers: build missions from local north/east offsets, an independent haversine."""

from __future__ import annotations

import math
from collections.abc import Sequence

HOME_LAT, HOME_LON, HOME_ALT = 47.397742, 8.545594, 488.0
R_M = 6_371_008.8


def offset(north_m: float, east_m: float) -> tuple[float, float]:
    """Lat/lon of a point north/east of home (small offsets, spherical Earth)."""
    lat = HOME_LAT + math.degrees(north_m / R_M)
    lon = HOME_LON + math.degrees(east_m / (R_M * math.cos(math.radians(HOME_LAT))))
    return lat, lon


def haversine(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Great-circle distance, written out independently of the app's implementation."""
    f1, f2 = math.radians(lat1), math.radians(lat2)
    a = (
        math.sin((f2 - f1) / 2) ** 2
        + math.cos(f1) * math.cos(f2) * math.sin(math.radians(lon2 - lon1) / 2) ** 2
    )
    return 2 * R_M * math.asin(math.sqrt(a))


def wpl(rows: Sequence[Sequence[float]]) -> str:
    """QGC WPL text with a home row; rows are (command, frame, p1, p2, p3, p4, lat, lon, alt)."""
    lines = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{HOME_LAT}\t{HOME_LON}\t{HOME_ALT}\t1"]
    for k, (c, fr, p1, p2, p3, p4, lat, lon, alt) in enumerate(rows, start=1):
        lines.append(f"{k}\t0\t{int(fr)}\t{int(c)}\t{p1}\t{p2}\t{p3}\t{p4}\t{lat}\t{lon}\t{alt}\t1")
    return "\n".join(lines) + "\n"
