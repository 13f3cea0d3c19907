"""Put raw, irregular log signals onto the record's one uniform clock.

Rules (the same for every importer):

* The clock runs at :data:`DEFAULT_RATE_HZ` (10 Hz, the paper's 0.1 s sample period) from
  the first to the last sample of the signals that define the flight (battery and
  velocity); ``time_s`` starts at 0 there. ``metadata["log_time_offset_s"]`` says where
  that is on the log's own clock.
* Continuous signals (``kind="linear"``) are linearly interpolated between raw samples;
  across a gap longer than ``max_gap_s`` (default: 3 raw periods, at least 0.5 s, at most
  10 s) and outside the raw span they are NaN, never extrapolated.
* Discrete states (``kind="hold"``: armed, in-air, mission sequence, modes) hold their last
  value up to the end of the record and are NaN before their first message; an event
  within half a clock period after an instant already counts at that instant.
* The mask ``valid[name]`` is True where a raw sample lies within half a clock period of
  the clock instant, i.e. where the value was measured rather than interpolated or held.
  A 2 Hz battery signal on a 10 Hz clock therefore has about one valid sample in five.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

DEFAULT_RATE_HZ = 10.0


@dataclass(frozen=True, eq=False)
class RawSignal:
    """One raw signal from a log: sample times (log clock, s) and values, shape (K,)."""

    time_s: FloatArray
    values: FloatArray
    kind: str = "linear"  # or "hold"
    origin: str = ""  # where it came from, e.g. "battery_status[0].voltage_v"

    @classmethod
    def of(cls, time_s: ArrayLike, values: ArrayLike, kind: str = "linear", origin: str = ""):
        t = np.asarray(time_s, dtype=float).ravel()
        y = np.asarray(values, dtype=float).ravel()
        keep = np.isfinite(t) & np.isfinite(y)
        t, y = t[keep], y[keep]
        order = np.argsort(t, kind="stable")
        t, y = t[order], y[order]
        # duplicate stamps (several messages in one tick): keep the last value
        if t.size > 1:
            last = np.concatenate([t[1:] != t[:-1], [True]])
            t, y = t[last], y[last]
        return cls(time_s=t, values=y, kind=kind, origin=origin)

    @property
    def rate_hz(self) -> float:
        """Mean raw sample rate over the signal's span (0 for fewer than two samples)."""
        if self.time_s.size < 2:
            return 0.0
        span = self.time_s[-1] - self.time_s[0]
        return float((self.time_s.size - 1) / span) if span > 0 else 0.0


def clock(t_start_s: float, t_end_s: float, rate_hz: float = DEFAULT_RATE_HZ) -> FloatArray:
    """Uniform instants from ``t_start_s`` to ``t_end_s`` (inclusive when on the grid)."""
    n = int(np.floor((t_end_s - t_start_s) * rate_hz + 1e-9)) + 1
    return t_start_s + np.arange(max(n, 1)) / rate_hz


def resample(
    signal: RawSignal, grid_s: FloatArray, *, max_gap_s: float | None = None
) -> tuple[FloatArray, BoolArray]:
    """Values and validity of ``signal`` on ``grid_s`` (shape (N,)), per the module rules."""
    t, y = signal.time_s, signal.values
    n = grid_s.size
    if t.size == 0:
        return np.full(n, np.nan), np.zeros(n, dtype=bool)
    dt_grid = (grid_s[1] - grid_s[0]) if n > 1 else 1.0
    # a raw sample is "at" a clock instant when it is the nearest one and within dt/2
    idx = np.clip(np.searchsorted(t, grid_s), 1, max(t.size - 1, 1))
    left = t[np.maximum(idx - 1, 0)]
    right = t[np.minimum(idx, t.size - 1)]
    nearest = np.minimum(np.abs(grid_s - left), np.abs(grid_s - right))
    valid = nearest <= 0.5 * dt_grid + 1e-9

    if signal.kind == "hold":
        # an event within half a period after an instant already counts there
        k = np.searchsorted(t, grid_s + 0.5 * dt_grid, side="right") - 1
        out = np.where(k >= 0, y[np.maximum(k, 0)], np.nan)
        return out, valid

    if t.size == 1:
        out = np.where(valid, y[0], np.nan)
        return out, valid
    if max_gap_s is None:
        period = float(np.median(np.diff(t)))
        max_gap_s = float(np.clip(3.0 * period, 0.5, 10.0))
    out = np.interp(grid_s, t, y)
    inside = (grid_s >= t[0] - 0.5 * dt_grid) & (grid_s <= t[-1] + 0.5 * dt_grid)
    gap = (right - left) > max_gap_s
    bad = ~inside | (gap & ~valid)
    out = np.where(bad, np.nan, out)
    return out, valid & ~np.isnan(out)
