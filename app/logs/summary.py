"""What a flight record contains, in numbers with units (for ``import-log`` and reports)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.core.record import FlightRecord, WindSummary, wind_summary


@dataclass(frozen=True)
class ColumnRange:
    """Finite minimum and maximum of one column (NaN when it has no value)."""

    name: str
    unit: str
    minimum: float
    maximum: float
    measured_samples: int


@dataclass(frozen=True)
class RecordSummary:
    """Duration, airborne time, ranges, raw sample rates and warnings of a record."""

    source: str
    samples: int
    rate_hz: float
    duration_s: float
    airborne_s: float
    ranges: tuple[ColumnRange, ...]
    sample_rates_hz: tuple[tuple[str, float], ...]
    warnings: tuple[str, ...]
    wind: WindSummary | None = None

    def range_of(self, name: str) -> ColumnRange:
        return next(r for r in self.ranges if r.name == name)


UNITS = {
    "voltage_v": "V",
    "current_a": "A",
    "power_w": "W",
    "v_h_mps": "m/s",
    "v_v_mps": "m/s",
    "alt_m": "m",
    "thrust": "(0..1)",
}


def summarize(record: FlightRecord) -> RecordSummary:
    """Summary of ``record``; airborne time counts samples with ``in_air == 1``."""
    t = record["time_s"]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    ranges = []
    for name, unit in UNITS.items():
        v = record[name]
        fin = np.isfinite(v)
        lo = float(np.min(v[fin])) if fin.any() else float("nan")
        hi = float(np.max(v[fin])) if fin.any() else float("nan")
        ranges.append(ColumnRange(name, unit, lo, hi, int(np.count_nonzero(record.valid[name]))))
    rates = record.metadata.get("sample_rates_hz", {})
    return RecordSummary(
        source=record.source,
        samples=len(record),
        rate_hz=1.0 / dt if dt > 0 else 0.0,
        duration_s=record.duration_s,
        airborne_s=float(np.count_nonzero(record["in_air"] == 1) * dt),
        ranges=tuple(ranges),
        sample_rates_hz=tuple((k, float(v)) for k, v in rates.items()),
        warnings=record.warnings,
        wind=wind_summary(record),
    )


def format_summary(s: RecordSummary) -> str:
    """Human-readable lines, every number with its unit."""
    lines = [
        f"source:        {s.source}",
        f"samples:       {s.samples} on a {s.rate_hz:.1f} Hz clock",
        f"duration:      {s.duration_s:.1f} s",
        f"airborne:      {s.airborne_s:.1f} s",
    ]
    for r in s.ranges:
        if np.isnan(r.minimum):
            lines.append(f"{r.name + ':':<14} no data")
        else:
            lines.append(
                f"{r.name + ':':<14} {r.minimum:.2f} .. {r.maximum:.2f} {r.unit} "
                f"({r.measured_samples} measured samples)"
            )
    if s.wind is not None:
        w = s.wind
        lines.append(
            f"{'wind:':<14} {w.mean_speed_mps:.1f} m/s from {w.from_deg:.0f} deg (mean in the "
            f"air, the autopilot's estimate), up to {w.max_speed_mps:.1f} m/s"
        )
    else:
        lines.append(f"{'wind:':<14} not in the log")
    if s.sample_rates_hz:
        lines.append("raw sample rates:")
        lines.extend(f"  {k:<12} {v:.1f} Hz" for k, v in s.sample_rates_hz)
    lines.append(f"warnings:      {len(s.warnings)}")
    lines.extend(f"  - {w}" for w in s.warnings)
    return "\n".join(lines)
