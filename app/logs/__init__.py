"""Flight-log adapters: PX4 ULog, ArduPilot DataFlash and the record CSV into a
:class:`app.core.record.FlightRecord` (see :func:`app.logs.load_flight_log`)."""

from app.logs.csv_record import read_record_csv, write_record_csv
from app.logs.errors import LogError

__all__ = ["LogError", "read_record_csv", "write_record_csv"]
