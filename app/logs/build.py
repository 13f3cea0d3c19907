"""Assemble a :class:`FlightRecord` from an importer's raw signals (see ``resample``).

Derived columns and fallbacks, the same for every log format:

* ``power_w = voltage_v * current_a``; valid where both are.
* Columns of :data:`app.core.record.OPTIONAL_COLUMNS` (ground velocity components, wind)
  are kept when the importer found them, and left out otherwise.
* ``mission_seq`` is -1 where unknown (no mission message yet, or no mission at all).
* ``armed``: when the log has no arming state at an instant but the vehicle is in the air,
  it is armed (1) there.
* ``in_air``: when the log has no landing/take-off information at all, a heuristic is used
  and a warning says so: airborne while armed (or arming unknown) and the thrust command
  is above :data:`AIRBORNE_THRUST` (a multirotor does not leave the ground on idle thrust);
  without thrust, while the horizontal speed exceeds 1 m/s or the vertical 0.5 m/s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.core.record import COLUMNS, OPTIONAL_COLUMNS, FlightRecord
from app.logs.errors import LogError
from app.logs.resample import DEFAULT_RATE_HZ, RawSignal, clock, resample

AIRBORNE_THRUST = 0.2
SPAN_KEYS = ("voltage_v", "current_a", "v_h_mps", "v_v_mps")


def build_record(
    signals: dict[str, RawSignal],
    *,
    source: str,
    warnings: list[str],
    metadata: dict[str, Any],
    rate_hz: float = DEFAULT_RATE_HZ,
    require_current: bool = True,
) -> FlightRecord:
    """Resample ``signals`` (keys: names of COLUMNS) onto one clock and fill the rest.

    Raises
    ------
    LogError
        When no flight-defining signal has samples, or (``require_current``) when the log
        has no battery current.
    """
    spans = [signals[k].time_s for k in SPAN_KEYS if k in signals and signals[k].time_s.size]
    if not spans:
        raise LogError(f"{source}: no battery or velocity samples found: nothing to import")
    t0 = min(float(s[0]) for s in spans)
    t1 = max(float(s[-1]) for s in spans)
    if not t1 > t0:
        raise LogError(f"{source}: the log covers no time (one instant only)")
    grid = clock(t0, t1, rate_hz)
    n = grid.size
    data: dict[str, Any] = {"time_s": grid - t0}
    valid: dict[str, Any] = {"time_s": np.ones(n, dtype=bool)}
    for name in COLUMNS[1:]:
        if name in signals:
            data[name], valid[name] = resample(signals[name], grid)
        else:
            data[name], valid[name] = np.full(n, np.nan), np.zeros(n, dtype=bool)
    for name in OPTIONAL_COLUMNS:
        if name in signals and signals[name].time_s.size:
            data[name], valid[name] = resample(signals[name], grid)

    if not np.any(np.isfinite(data["current_a"])):
        where = metadata.get("origins", {}).get("current_a")
        msg = (
            f"{source}: the log has no battery current (no valid current samples"
            f"{' in ' + where if where else ''}), so energy cannot be measured"
        )
        if require_current:
            raise LogError(msg)
        warnings.append(msg)
    data["power_w"] = data["voltage_v"] * data["current_a"]
    valid["power_w"] = valid["voltage_v"] & valid["current_a"]

    if "in_air" not in signals:
        armed = data["armed"]
        thrust = data["thrust"]
        ok_arm = ~(armed == 0)  # armed or unknown
        if np.any(np.isfinite(thrust)):
            air = ok_arm & (thrust > AIRBORNE_THRUST)
            rule = f"armed and thrust > {AIRBORNE_THRUST}"
        else:
            air = ok_arm & ((data["v_h_mps"] > 1.0) | (np.abs(data["v_v_mps"]) > 0.5))
            rule = "armed and moving (> 1 m/s horizontal or > 0.5 m/s vertical)"
        data["in_air"] = air.astype(float)
        valid["in_air"] = np.zeros(n, dtype=bool)
        warnings.append(f"{source}: no landing/take-off information; in-air estimated as {rule}")
    unknown_arm = np.isnan(data["armed"]) & (data["in_air"] == 1)
    data["armed"] = np.where(unknown_arm, 1.0, data["armed"])

    seq = data["mission_seq"]
    valid["mission_seq"] = valid["mission_seq"] & np.isfinite(seq)
    data["mission_seq"] = np.where(np.isfinite(seq), seq, -1.0)

    meta = dict(metadata)
    meta["rate_hz"] = rate_hz
    meta["log_time_offset_s"] = t0
    meta["sample_rates_hz"] = {
        k: round(s.rate_hz, 3)
        for k, s in signals.items()
        if s.time_s.size > 1 and s.kind == "linear"  # events have no sample rate
    }
    return FlightRecord(
        data=data, valid=valid, source=source, warnings=tuple(warnings), metadata=meta
    )
