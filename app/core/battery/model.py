"""Battery description shared by the estimator, the margin and the profiles.

Units: resistances in ohm, capacitances in farad, capacity in ampere-hours, SoC in [0, 1].
Current is positive when the battery discharges.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from app.core.fuzzy import TrapezoidTS

SECONDS_PER_HOUR = 3600.0


@dataclass(frozen=True)
class EcmParameters:
    """The 1-RC equivalent circuit of Fig. 4, Eqs. (20)-(23).

    Attributes
    ----------
    r_i_ohm : series (internal) resistance R_i.
    r_d_ohm, c_d_f : the transient pair R_d, C_d.
    c_t_f : charge capacitance C_T = 3600 Q_B eta, Eq. (20), in coulomb per unit SoC.
    """

    r_i_ohm: float
    r_d_ohm: float
    c_d_f: float
    c_t_f: float

    def __post_init__(self) -> None:
        for name in ("r_i_ohm", "r_d_ohm", "c_d_f", "c_t_f"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")

    @property
    def tau_s(self) -> float:
        """Time constant R_d C_d of the transient pair."""
        return self.r_d_ohm * self.c_d_f

    @property
    def usable_capacity_ah(self) -> float:
        """Q_B eta = C_T / 3600, Eq. (20)."""
        return self.c_t_f / SECONDS_PER_HOUR


@dataclass(frozen=True, eq=False)
class BatteryModel:
    """A battery (cell or pack) as the estimator sees it.

    ``ocv_of_soc`` is the forward model V_oc(SoC) (the paper's Table 3);
    ``soc_of_ocv`` its inverse SoC(V_oc) (Table 4), used by Eq. (36).
    ``fit_stats`` holds identification statistics when the model was fitted from a test
    (``rmse_v``, ``max_abs_error_v``, ...), else is empty.
    """

    name: str
    capacity_ah: float
    nominal_voltage_v: float
    ecm: EcmParameters
    ocv_of_soc: TrapezoidTS
    soc_of_ocv: TrapezoidTS
    cells_series: int = 1
    cells_parallel: int = 1
    fit_stats: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("capacity_ah", "nominal_voltage_v"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0 and math.isfinite(value)):
                raise ValueError(f"battery {name} must be positive and finite, got {value!r}")
        for name in ("cells_series", "cells_parallel"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"battery {name} must be an integer >= 1, got {value!r}")

    @property
    def energy_total_j(self) -> float:
        """E_T = Q_B V_b,nom, Eq. (38), in joules."""
        return self.capacity_ah * self.nominal_voltage_v * SECONDS_PER_HOUR

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "capacity_ah": self.capacity_ah,
            "nominal_voltage_v": self.nominal_voltage_v,
            "cells_series": self.cells_series,
            "cells_parallel": self.cells_parallel,
            "ecm": asdict(self.ecm),
            "ocv_of_soc": self.ocv_of_soc.to_dict(),
            "soc_of_ocv": self.soc_of_ocv.to_dict(),
            "fit_stats": dict(self.fit_stats),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BatteryModel:
        return cls(
            name=str(data["name"]),
            capacity_ah=float(data["capacity_ah"]),
            nominal_voltage_v=float(data["nominal_voltage_v"]),
            cells_series=int(data.get("cells_series", 1)),
            cells_parallel=int(data.get("cells_parallel", 1)),
            ecm=EcmParameters(**{k: float(v) for k, v in data["ecm"].items()}),
            ocv_of_soc=TrapezoidTS.from_dict(data["ocv_of_soc"]),
            soc_of_ocv=TrapezoidTS.from_dict(data["soc_of_ocv"]),
            fit_stats=dict(data.get("fit_stats", {})),
        )
