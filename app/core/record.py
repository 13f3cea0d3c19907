"""The normalised flight record: what every log importer and the simulator produce.

All columns share one clock ``time_s`` (seconds from the start of the record), sampled
uniformly by the importers. ``valid`` says, per column, which samples were measured near
that instant rather than filled by interpolation or hold. Velocities follow the project's
NED convention: ``v_v_mps`` is positive downward.

CSV form (see ``app.logs.csv_record``): one header line with exactly the names in
:data:`COLUMNS` (extra columns after them), then one row per sample; a column named
``valid_<name>`` (0/1) carries the mask of ``<name>``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

COLUMNS: tuple[str, ...] = (
    "time_s",
    "v_v_mps",  # NED, positive down
    "v_h_mps",  # horizontal ground speed, >= 0
    "voltage_v",
    "current_a",  # positive while discharging
    "power_w",  # voltage_v * current_a
    "thrust",  # collective thrust command delta_T, 0..1
    "alt_m",  # altitude above home, positive up
    "lat_deg",
    "lon_deg",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "armed",  # 0/1
    "in_air",  # 0/1
    "mission_seq",  # current mission item, -1 when unknown
)
"""Standard columns, in CSV order."""

OPTIONAL_COLUMNS: tuple[str, ...] = (
    "v_n_mps",  # ground velocity, north (NED)
    "v_e_mps",  # ground velocity, east
    "wind_n_mps",  # the autopilot's wind estimate: velocity of the air, north
    "wind_e_mps",  # and east (air moving east has wind_e_mps > 0)
    "airspeed_mps",  # measured airspeed (an anemometer or pitot on the vehicle), >= 0
)
"""Columns an importer adds when the log has them (absent otherwise, never NaN-filled):
the ground velocity's components, the wind and a measured airspeed, so that a record says
in what wind it was flown (:func:`wind_summary`)."""


@dataclass(frozen=True, eq=False)
class FlightRecord:
    """A flight on one clock.

    Attributes
    ----------
    data : dict of str to ndarray, shape (N,) each
        Every name of :data:`COLUMNS`, plus any extra columns (for example the simulator's
        truth: ``true_soc``, ``true_ocv_v``, ``true_power_w``). Missing quantities are NaN.
    valid : dict of str to bool ndarray, shape (N,)
        Which samples of each column are real measurements.
    source : str
        Where it came from (file name, "sim").
    warnings : tuple of str
        What the importer noticed and recovered from.
    metadata : dict
        Free-form facts (autopilot, firmware, which battery instance, sample rates).
    """

    data: dict[str, FloatArray]
    valid: dict[str, NDArray[np.bool_]]
    source: str = ""
    warnings: tuple[str, ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [c for c in COLUMNS if c not in self.data]
        if missing:
            raise ValueError(f"flight record lacks columns: {', '.join(missing)}")
        n = len(self.data["time_s"])
        bad = [k for k, v in self.data.items() if len(v) != n]
        if bad:
            raise ValueError(f"columns {bad} do not have {n} samples like time_s")

    def __len__(self) -> int:
        return len(self.data["time_s"])

    def __getitem__(self, name: str) -> FloatArray:
        return self.data[name]

    @property
    def duration_s(self) -> float:
        t = self.data["time_s"]
        return float(t[-1] - t[0]) if len(t) > 1 else 0.0


@dataclass(frozen=True)
class WindSummary:
    """The wind a record was flown in, from its ``wind_n_mps``/``wind_e_mps`` columns.

    Attributes
    ----------
    mean_speed_mps : speed of the mean wind vector over the airborne samples.
    from_deg : where that mean wind blows FROM, degrees clockwise from north (meteorological).
    max_speed_mps : the largest estimated wind speed in the air.
    samples : airborne samples with a wind estimate.
    """

    mean_speed_mps: float
    from_deg: float
    max_speed_mps: float
    samples: int


def wind_summary(record: FlightRecord) -> WindSummary | None:
    """The airborne wind of ``record``; None without a wind estimate in the air."""
    if "wind_n_mps" not in record.data or "wind_e_mps" not in record.data:
        return None
    w_n, w_e = record["wind_n_mps"], record["wind_e_mps"]
    keep = (record["in_air"] == 1) & np.isfinite(w_n) & np.isfinite(w_e)
    if not keep.any():
        return None
    mean_n, mean_e = float(np.mean(w_n[keep])), float(np.mean(w_e[keep]))
    # the air moves toward (mean_n, mean_e): it comes from the opposite direction
    from_deg = float(np.degrees(np.arctan2(-mean_e, -mean_n)) % 360.0)
    return WindSummary(
        mean_speed_mps=float(np.hypot(mean_n, mean_e)),
        from_deg=from_deg,
        max_speed_mps=float(np.max(np.hypot(w_n[keep], w_e[keep]))),
        samples=int(np.count_nonzero(keep)),
    )
