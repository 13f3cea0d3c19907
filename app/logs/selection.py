"""``LOG@START:END``: a log argument restricted to a time window (CLI helper).

``flight.log@0:60`` is the first 60 s of the record of ``flight.log`` (seconds on the
record clock, as ``import-log`` prints them); ``flight.log@60:`` is the rest. A file
whose own name contains ``@`` is taken as it is. When the part before the last ``@``
is an existing file, whatever follows must be a window: ``flight.log@-5:10`` or
``flight.log@abc`` is an error about the window, not a missing file.
"""

from __future__ import annotations

import re
from pathlib import Path

from app.core.record import FlightRecord
from app.logs.errors import LogError
from app.logs.loader import load_flight_log
from app.logs.training import slice_record

_WINDOW = re.compile(r"^(?P<path>.+)@(?P<start>[0-9.]*):(?P<end>[0-9.]*)$")


def _bad_window(path: str, window: str) -> LogError:
    return LogError(f"{path}: bad time window '{window}': use LOG@START:END in seconds, START >= 0")


def parse_log_argument(arg: str) -> tuple[str, float | None, float | None]:
    """``(path, start_s, end_s)``; ``None`` where the window is open.

    Raises
    ------
    LogError
        The part before the last ``@`` is a file but the window after it does not parse,
        or the window ends before it starts.
    """
    if Path(arg).exists():
        return arg, None, None
    m = _WINDOW.match(arg)
    if m is None:
        head, at, window = arg.rpartition("@")
        if at and Path(head).is_file():
            raise _bad_window(head, window)
        return arg, None, None
    try:
        start = float(m["start"]) if m["start"] else None
        end = float(m["end"]) if m["end"] else None
    except ValueError:
        raise _bad_window(m["path"], f"{m['start']}:{m['end']}") from None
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
