"""What frontend/js/format.js prints, in Python: the tests compare page text to API numbers."""

from __future__ import annotations

import math

DASH = "—"


def js_round(x: float) -> int:
    """``Math.round``: halves go up (Python's ``round`` goes to even)."""
    return math.floor(x + 0.5)


def mmss(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return DASH
    sign = "-" if seconds < 0 else ""
    s = js_round(abs(seconds))
    h, s = divmod(s, 3600)
    m, s = divmod(s, 60)
    return f"{sign}{h}:{m:02d}:{s:02d}" if h else f"{sign}{m:02d}:{s:02d}"


def pct(fraction: float | None, digits: int = 1) -> str:
    if fraction is None or not math.isfinite(fraction):
        return DASH
    return f"{fraction * 100:.{digits}f} %"


def kj(joules: float | None, digits: int = 2) -> str:
    if joules is None or not math.isfinite(joules):
        return DASH
    return f"{joules / 1000:.{digits}f} kJ"
