"""Flight records to the power model's training samples (in-flight samples only).

Rule for a sample to be used (all must hold):

1. ``in_air == 1`` and ``armed == 1`` (ground samples excluded);
2. more than :data:`SETTLE_S` (3 s) after the take-off and before the landing of its
   airborne stretch (take-off transients and ground effect excluded);
3. ``current_a`` above :data:`IDLE_FRACTION` (25 %) of the record's median in-air current
   (idle: spinning on the ground, or a pause in logging current), and ``thrust`` below
   :data:`SATURATED_THRUST` when known (a saturated command means the vehicle is not in
   controlled flight, e.g. a motor failure);
4. velocities and power finite. Power between the log's battery samples is linearly
   interpolated onto the record clock (so the 10 Hz samples and the moving average of
   Eq. (15) keep their meaning; the battery log rate bounds what the model can learn).

Each contiguous run of kept samples is one stretch (``flight_id``) so the moving average
never bridges a gap; each record is one flight (``log_id``), the unit that training holds
out to validate on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.core.power_samples import PowerSamples
from app.core.record import FlightRecord

SETTLE_S = 3.0
IDLE_FRACTION = 0.25
SATURATED_THRUST = 0.95
MIN_STRETCH_SAMPLES = 10


@dataclass(frozen=True)
class SampleSelection:
    """How many samples each rule left, per record (for the CLI's report)."""

    source: str
    total: int
    in_air: int
    settled: int
    powered: int
    kept: int


def in_flight_mask(record: FlightRecord) -> tuple[np.ndarray, SampleSelection]:
    """The module's rule as a boolean mask, shape (N,), with the counts per stage."""
    t = record["time_s"]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    air = (record["in_air"] == 1) & (record["armed"] == 1)
    settled = np.zeros_like(air)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], air.astype(int), [0]])))
    settle_n = round(SETTLE_S / dt)
    for start, stop in zip(edges[::2], edges[1::2], strict=True):  # a few stretches
        if stop - start > 2 * settle_n:
            settled[start + settle_n : stop - settle_n] = True
    cur = record["current_a"]
    air_cur = cur[air & np.isfinite(cur)]
    idle_a = IDLE_FRACTION * float(np.median(air_cur)) if air_cur.size else np.inf
    powered = settled & (cur > idle_a)
    thrust = record["thrust"]
    powered &= ~(thrust >= SATURATED_THRUST)  # NaN thrust (unknown) passes
    finite = (
        np.isfinite(record["v_v_mps"]) & np.isfinite(record["v_h_mps"])
        & np.isfinite(record["power_w"])
    )  # fmt: skip
    keep = powered & finite
    sel = SampleSelection(
        source=record.source,
        total=len(record),
        in_air=int(air.sum()),
        settled=int(settled.sum()),
        powered=int(powered.sum()),
        kept=int(keep.sum()),
    )
    return keep, sel


def power_samples(
    records: Sequence[FlightRecord], *, first_flight_id: int = 0
) -> tuple[PowerSamples, list[SampleSelection]]:
    """Concatenate the in-flight samples of ``records`` (same clock rate required).

    Raises
    ------
    ValueError
        Records on different clocks, or no usable sample at all.
    """
    vv, vh, pw, fid, lid, sels = [], [], [], [], [], []
    periods = set()
    next_id = first_flight_id
    for n_rec, rec in enumerate(records):
        keep, sel = in_flight_mask(rec)
        sels.append(sel)
        t = rec["time_s"]
        periods.add(round(float(np.median(np.diff(t))), 6))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            if stop - start < MIN_STRETCH_SAMPLES:
                continue
            sl = slice(start, stop)
            vv.append(rec["v_v_mps"][sl])
            vh.append(rec["v_h_mps"][sl])
            pw.append(rec["power_w"][sl])
            fid.append(np.full(stop - start, next_id))
            lid.append(np.full(stop - start, first_flight_id + n_rec))
            next_id += 1
    if len(periods) > 1:
        raise ValueError(f"records have different sample periods: {sorted(periods)} s")
    if not pw:
        raise ValueError(
            "no in-flight samples with power in "
            + ", ".join(s.source for s in sels)
            + " (see the selection rule in app.logs.training)"
        )
    return (
        PowerSamples(
            v_v_mps=np.concatenate(vv),
            v_h_mps=np.concatenate(vh),
            power_w=np.concatenate(pw),
            flight_id=np.concatenate(fid),
            sample_period_s=periods.pop(),
            log_id=np.concatenate(lid),
        ),
        sels,
    )


def slice_record(record: FlightRecord, t_start_s: float, t_end_s: float) -> FlightRecord:
    """The part of ``record`` with ``t_start_s <= time_s < t_end_s``, clock restarted at 0."""
    t = record["time_s"]
    keep = (t >= t_start_s) & (t < t_end_s)
    if not keep.any():
        raise ValueError(f"no samples between {t_start_s} s and {t_end_s} s")
    data = {k: np.asarray(v)[keep] for k, v in record.data.items()}
    data["time_s"] = data["time_s"] - data["time_s"][0]
    valid = {k: np.asarray(v)[keep] for k, v in record.valid.items()}
    meta = dict(record.metadata)
    meta["slice_s"] = [float(t_start_s), float(t_end_s)]
    return FlightRecord(
        data=data,
        valid=valid,
        source=f"{record.source}[{t_start_s:g}:{t_end_s:g} s]",
        warnings=record.warnings,
        metadata=meta,
    )
