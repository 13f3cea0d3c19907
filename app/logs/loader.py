"""One entry point for every supported flight log: :func:`load_flight_log`.

Dispatch is on content first (a ULog starts with the magic ``ULog\\x01\\x12\\x35``; a
binary DataFlash log with the message header ``0xA3 0x95``; a text DataFlash log contains
``FMT, `` lines; a record CSV's header starts with ``time_s,``; a DJI Matrice 100 flight CSV
of the CMU delivery data set with ``time,wind_speed,wind_angle,battery_voltage,...``), the
extension only breaking ties, so a renamed file still loads. A gzipped file (magic
``1f 8b``) is looked into; only the M100 CSV is read gzipped (as the data set publishes it).
"""

from __future__ import annotations

from pathlib import Path

from app.core.record import FlightRecord
from app.logs.checks import check_record
from app.logs.csv_record import read_record_csv
from app.logs.errors import LogError
from app.logs.m100_csv import GZIP_MAGIC, is_m100_header, load_m100_csv, read_text

ULOG_MAGIC = b"ULog\x01\x12\x35"


def detect_format(path: str | Path) -> str:
    """``"ulog"``, ``"dataflash-bin"``, ``"dataflash-text"``, ``"csv"`` or ``"m100-csv"``.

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
    if head[:2] == GZIP_MAGIC:
        text = read_text(p)
        first = next((ln for ln in text.splitlines() if ln.strip()), "")
        if is_m100_header(first):
            return "m100-csv"
        raise LogError(
            f"{p}: a gzipped file that is not a DJI Matrice 100 flight CSV (only that format "
            "is read gzipped; gunzip other logs first)"
        )
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head[:2] == b"\xa3\x95":
        return "dataflash-bin"
    text = head.decode("utf-8", errors="replace").removeprefix("\ufeff")
    first = next((ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")), "")
    if first.replace(" ", "").startswith("time_s,"):
        return "csv"
    if is_m100_header(first):
        return "m100-csv"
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


def load_flight_log(
    path: str | Path, *, require_current: bool = True, payload_kg: float | None = None
) -> FlightRecord:
    """Read a PX4 ULog, an ArduPilot DataFlash log (.bin/.log), a record CSV or an M100 CSV.

    Parameters
    ----------
    path : str or Path
    require_current : bool
        A log without battery current cannot give energy; by default that is an error
        saying so. ``False`` imports it anyway with a warning (for inspection).
    payload_kg : float, optional
        The payload carried (kg), stored as ``metadata["payload_kg"]``; it replaces what the
        log or the M100 ``parameters.csv`` says (with a warning when they differ).

    Returns
    -------
    FlightRecord
        On the 10 Hz clock of :mod:`app.logs.resample`, with masks and warnings.

    Raises
    ------
    LogError
        Whatever is wrong with the file, naming it.
    """
    if payload_kg is not None and not (0.0 <= payload_kg <= MAX_PAYLOAD_KG):
        raise LogError(f"{path}: payload {payload_kg:g} kg is outside 0..{MAX_PAYLOAD_KG:g} kg")
    return with_payload(_load(path, require_current), payload_kg)


MAX_PAYLOAD_KG = 1000.0


def with_payload(record: FlightRecord, payload_kg: float | None) -> FlightRecord:
    """``record`` with ``metadata["payload_kg"]`` set to ``payload_kg`` (unchanged if None)."""
    if payload_kg is None:
        return record
    meta = dict(record.metadata)
    warnings = list(record.warnings)
    known = meta.get("payload_kg")
    if known is not None and abs(float(known) - payload_kg) > 1e-9:
        warnings.append(
            f"{record.source}: payload {payload_kg:g} kg given replaces the log's "
            f"{float(known):g} kg"
        )
    meta["payload_kg"] = float(payload_kg)
    meta["payload_source"] = "given"
    return FlightRecord(
        data=record.data, valid=record.valid, source=record.source,
        warnings=tuple(warnings), metadata=meta,
    )  # fmt: skip


def _load(path: str | Path, require_current: bool) -> FlightRecord:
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
    if kind == "m100-csv":
        return check_record(load_m100_csv(p, require_current=require_current))
    record = read_record_csv(p)
    if require_current and not (record["current_a"] == record["current_a"]).any():
        raise LogError(f"{p}: the record has no battery current, so energy cannot be measured")
    return check_record(record)
