"""Flight-log adapters: PX4 ULog, ArduPilot DataFlash and the record CSV into a
:class:`app.core.record.FlightRecord` (see :func:`app.logs.load_flight_log`)."""

from app.logs.csv_record import read_record_csv, write_record_csv
from app.logs.errors import LogError
from app.logs.loader import detect_format, load_flight_log

__all__ = ["LogError", "detect_format", "load_flight_log", "read_record_csv", "write_record_csv"]
