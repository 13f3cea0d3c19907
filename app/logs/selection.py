"""``LOG@START:END``: a log argument restricted to a time window (CLI helper).

``flight.log@0:60`` is the first 60 s of the record of ``flight.log`` (seconds on the
record clock, as ``import-log`` prints them); ``flight.log@60:`` is the rest. A file
whose own name contains ``@`` is taken as it is.
"""

from __future__ import annotations

import re
from pathlib import Path

from app.core.record import FlightRecord
from app.logs.errors import LogError
from app.logs.loader import load_flight_log
from app.logs.training import slice_record

_WINDOW = re.compile(r"^(?P<path>.+)@(?P<start>[0-9.]*):(?P<end>[0-9.]*)$")


def parse_log_argument(arg: str) -> tuple[str, float | None, float | None]:
    """``(path, start_s, end_s)``; ``None`` where the window is open."""
    m = _WINDOW.match(arg)
    if m is None or Path(arg).exists():
        return arg, None, None
    try:
        start = float(m["start"]) if m["start"] else None
        end = float(m["end"]) if m["end"] else None
    except ValueError:
        raise LogError(f"{arg}: bad time window (expected LOG@START:END in seconds)") from None
    if start is not None and end is not None and not end > start:
        raise LogError(f"{arg}: the window end must be after its start")
    return m["path"], start, end


def load_log_argument(arg: str, *, require_current: bool = True) -> FlightRecord:
    """Load ``LOG`` or ``LOG@START:END`` (see the module docstring)."""
    path, start, end = parse_log_argument(arg)
    record = load_flight_log(path, require_current=require_current)
    if start is None and end is None:
        return record
    lo = 0.0 if start is None else start
    hi = float("inf") if end is None else end
    try:
        return slice_record(record, lo, hi)
    except ValueError as exc:
        raise LogError(f"{arg}: {exc} (the record lasts {record.duration_s:.1f} s)") from None
