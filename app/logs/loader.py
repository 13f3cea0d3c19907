"""One entry point for every supported flight log: :func:`load_flight_log`.

Dispatch is on content first (a ULog starts with the magic ``ULog\\x01\\x12\\x35``; a
binary DataFlash log with the message header ``0xA3 0x95``; a text DataFlash log contains
``FMT, `` lines; a record CSV's header starts with ``time_s,``), the extension only
breaking ties, so a renamed file still loads.
"""

from __future__ import annotations

from pathlib import Path

from app.core.record import FlightRecord
from app.logs.checks import check_record
from app.logs.csv_record import read_record_csv
from app.logs.errors import LogError

ULOG_MAGIC = b"ULog\x01\x12\x35"


def detect_format(path: str | Path) -> str:
    """``"ulog"``, ``"dataflash-bin"``, ``"dataflash-text"`` or ``"csv"``.

    Raises
    ------
    LogError
        Missing, empty or unrecognised file.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(65536)
    except FileNotFoundError:
        raise LogError(f"{p}: no such file") from None
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if not head:
        raise LogError(f"{p}: empty file")
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head[:2] == b"\xa3\x95":
        return "dataflash-bin"
    text = head.decode("utf-8", errors="replace").removeprefix("\ufeff")
    first = next((ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")), "")
    if first.replace(" ", "").startswith("time_s,"):
        return "csv"
    if "FMT, " in text or "\nFMT," in text:
        return "dataflash-text"
    ext = p.suffix.lower()
    hint = {
        ".ulg": "a PX4 ULog, but the ULog header is missing",
        ".bin": "a binary DataFlash log, but no DataFlash message header was found",
        ".log": "a text DataFlash log, but it has no FMT lines",
        ".csv": "a flight record CSV, but its header does not start with time_s",
    }.get(ext, "not a ULog, DataFlash log or flight record CSV")
    raise LogError(f"{p}: unrecognised flight log ({hint})")


def load_flight_log(path: str | Path, *, require_current: bool = True) -> FlightRecord:
    """Read a PX4 ULog, an ArduPilot DataFlash log (.bin/.log) or a record CSV.

    Parameters
    ----------
    path : str or Path
    require_current : bool
        A log without battery current cannot give energy; by default that is an error
        saying so. ``False`` imports it anyway with a warning (for inspection).

    Returns
    -------
    FlightRecord
        On the 10 Hz clock of :mod:`app.logs.resample`, with masks and warnings.

    Raises
    ------
    LogError
        Whatever is wrong with the file, naming it.
    """
    kind = detect_format(path)
    p = str(path)
    if kind == "ulog":
        from app.logs.ulog import load_ulog

        return check_record(load_ulog(p, require_current=require_current))
    if kind in ("dataflash-bin", "dataflash-text"):
        from app.logs.dataflash import load_dataflash

        return check_record(
            load_dataflash(p, binary=kind == "dataflash-bin", require_current=require_current)
        )
    record = read_record_csv(p)
    if require_current and not (record["current_a"] == record["current_a"]).any():
        raise LogError(f"{p}: the record has no battery current, so energy cannot be measured")
    return check_record(record)
