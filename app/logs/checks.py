"""The one validation of a flight record's data: :func:`check_record`.

Every log importer (ULog, DataFlash, record CSV) returns through
:func:`app.logs.loader.load_flight_log`, which calls this, so ``import-log``,
``train-power``, ``replay`` and the API's uploads refuse the same nonsense:

* fewer than :data:`MIN_SAMPLES` samples or less than :data:`MIN_DURATION_S` of record;
* a clock that is not finite, not increasing, longer than :data:`MAX_DURATION_S`, with
  times beyond :data:`MAX_ABS_TIME_S` (a 1e15 s timestamp has a resolution of 0.125 s),
  or a median sample period outside :data:`SAMPLE_PERIOD_RANGE_S`;
* a current that is infinite, or beyond :data:`MAX_CURRENT_A` (1e300 A overflows the
  EKF's variance), or, measured, negative in flight (current is positive while
  discharging: a flipped sign);
* a voltage that is negative or beyond :data:`MAX_VOLTAGE_V`, or, measured, ~0 V beside
  a measured power;
* a measured power that is not voltage x current.

Messages name the file, the column, the time and the value.
"""

from __future__ import annotations

import numpy as np

from app.core.record import FlightRecord
from app.logs.errors import LogError

MIN_SAMPLES = 3
MIN_DURATION_S = 1.0
MAX_DURATION_S = 7 * 24 * 3600.0
MAX_ABS_TIME_S = 1e8
SAMPLE_PERIOD_RANGE_S = (1e-4, 60.0)
MAX_CURRENT_A = 10_000.0
MAX_VOLTAGE_V = 1_500.0
NEGATIVE_CURRENT_A = -2.0
"""In flight, a current below this is a discharge current with the wrong sign."""
NEGATIVE_SHARE = 0.05
POWER_TOLERANCE = (5.0, 0.05)
"""|power - V I| above both 5 W and 5 % is an inconsistent record."""


def _measured(record: FlightRecord, name: str) -> np.ndarray:
    values = np.asarray(record[name], dtype=float)
    mask = record.valid.get(name)
    ok = np.isfinite(values) if mask is None else np.asarray(mask, dtype=bool)
    return ok


def check_record(record: FlightRecord) -> FlightRecord:
    """Refuse a record whose data no flight gives (see the module docstring).

    Returns
    -------
    FlightRecord
        The record itself.

    Raises
    ------
    LogError
    """
    src = record.source or "record"
    t = np.asarray(record["time_s"], dtype=float)
    n = t.size
    if n < MIN_SAMPLES:
        raise LogError(
            f"{src}: only {n} sample{'s' if n != 1 else ''}: a flight record needs at least "
            f"{MIN_SAMPLES} samples over {MIN_DURATION_S:g} s"
        )
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise LogError(f"{src}: time_s is {t[k]} at sample {k}: the clock must be finite")
    if np.max(np.abs(t)) > MAX_ABS_TIME_S:
        k = int(np.argmax(np.abs(t)))
        raise LogError(
            f"{src}: time_s is {t[k]:g} s at sample {k}: a record's clock counts seconds from "
            f"its start (at most {MAX_ABS_TIME_S:g} s); is it in microseconds or epoch time?"
        )
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise LogError(
            f"{src}: time_s does not increase at sample {k + 1} ({t[k]:g} s then {t[k + 1]:g} s)"
        )
    duration = float(t[-1] - t[0])
    if not MIN_DURATION_S <= duration <= MAX_DURATION_S:
        raise LogError(
            f"{src}: the record lasts {duration:g} s; a flight record lasts "
            f"{MIN_DURATION_S:g} s to {MAX_DURATION_S / 86400:g} days"
        )
    period = float(np.median(dt))
    lo, hi = SAMPLE_PERIOD_RANGE_S
    if not lo <= period <= hi:
        raise LogError(
            f"{src}: the median sample period is {period:g} s ({1 / period:.3g} Hz); "
            f"expected {lo:g}-{hi:g} s"
        )

    air = np.asarray(record["in_air"], dtype=float) == 1
    cur = np.asarray(record["current_a"], dtype=float)
    volt = np.asarray(record["voltage_v"], dtype=float)
    power = np.asarray(record["power_w"], dtype=float)
    c_ok = _measured(record, "current_a")
    v_ok = _measured(record, "voltage_v")
    p_ok = _measured(record, "power_w")

    # Whether marked measured or filled in, a value is used downstream: check all of them.
    bad = np.flatnonzero(~np.isnan(cur) & ~(np.abs(cur) <= MAX_CURRENT_A))
    if bad.size:
        k = int(bad[0])
        raise LogError(
            f"{src}: current_a is {cur[k]:g} A at t = {t[k]:.2f} s ({bad.size} samples beyond "
            f"+/-{MAX_CURRENT_A:g} A): not a battery current"
        )
    flying = c_ok & air & np.isfinite(cur)
    if np.any(flying):
        neg = np.flatnonzero(flying & (cur < NEGATIVE_CURRENT_A))
        if neg.size > NEGATIVE_SHARE * np.count_nonzero(flying) or np.median(cur[flying]) < 0:
            k = int(neg[0]) if neg.size else int(np.flatnonzero(flying)[0])
            raise LogError(
                f"{src}: current_a is {cur[k]:g} A at t = {t[k]:.2f} s in flight "
                f"({neg.size} airborne samples below {NEGATIVE_CURRENT_A:g} A): current is "
                "positive while discharging; is the sign flipped?"
            )
    bad = np.flatnonzero(~(np.isnan(volt) | ((volt >= 0) & (volt <= MAX_VOLTAGE_V))))
    if bad.size:
        k = int(bad[0])
        raise LogError(
            f"{src}: voltage_v is {volt[k]:g} V at t = {t[k]:.2f} s ({bad.size} such samples); "
            f"a battery voltage must be > 0 and at most {MAX_VOLTAGE_V:g} V"
        )
    both = v_ok & p_ok & np.isfinite(volt) & np.isfinite(power)
    zero_v = np.flatnonzero(both & (np.abs(volt) < 0.5) & (np.abs(power) > POWER_TOLERANCE[0]))
    if zero_v.size:
        k = int(zero_v[0])
        raise LogError(
            f"{src}: voltage_v is {volt[k]:g} V beside power_w {power[k]:g} W at t = "
            f"{t[k]:.2f} s ({zero_v.size} such samples): power is voltage x current"
        )
    full = both & c_ok & np.isfinite(cur)
    if np.any(full):
        vi = volt * cur
        off = np.abs(power - vi)
        bad = np.flatnonzero(
            full & (off > POWER_TOLERANCE[0]) & (off > POWER_TOLERANCE[1] * np.abs(vi))
        )
        if bad.size:
            k = int(bad[0])
            raise LogError(
                f"{src}: power_w is {power[k]:g} W at t = {t[k]:.2f} s but voltage_v x current_a "
                f"is {vi[k]:g} W ({bad.size} such samples): power is voltage x current"
            )
    return record
