"""Battery description shared by the estimator, the margin and the profiles.

Units: resistances in ohm, capacitances in farad, capacity in ampere-hours, SoC in [0, 1].
Current is positive when the battery discharges.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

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


@dataclass(frozen=True)
class ResistanceScale:
    """R_i and R_d as functions of SoC: factors on the resistances of :class:`EcmParameters`.

    Beyond the paper, whose circuit has constant resistances (Eqs. (21)-(23)): a lithium
    cell's resistance rises toward empty, by half or more below 10 % (its ohmic step in a
    pulse test, :func:`app.core.battery.identify.resistance_scale_from_steps`), and that
    is where a margin ending at V_b,s is decided. The factor is interpolated linearly in
    SoC between the points and held beyond the ends; the same factor multiplies R_i and
    R_d (the time constant ``R_d C_d`` stays fixed).

    Attributes
    ----------
    soc : tuple of float
        Strictly increasing SoC points, at least two.
    factor : tuple of float
        Positive factors at those points (1 where the test's median resistance is).
    """

    soc: tuple[float, ...]
    factor: tuple[float, ...]
    _soc: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _factor: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        soc = np.asarray(self.soc, dtype=float)
        fac = np.asarray(self.factor, dtype=float)
        if soc.ndim != 1 or soc.size < 2 or fac.shape != soc.shape:
            raise ValueError("a resistance scale needs at least two (soc, factor) points")
        if not (np.all(np.isfinite(soc)) and np.all(np.diff(soc) > 0)):
            raise ValueError("resistance scale: soc points must be finite and increasing")
        if not (np.all(np.isfinite(fac)) and np.all(fac > 0)):
            raise ValueError("resistance scale: factors must be positive and finite")
        # the arrays, once: the filter evaluates the table at every sample
        object.__setattr__(self, "_soc", soc)
        object.__setattr__(self, "_factor", fac)

    def __call__(self, soc: ArrayLike) -> NDArray[np.float64]:
        """The factor at ``soc`` (any shape), held constant beyond the table."""
        return np.interp(np.asarray(soc, dtype=float), self._soc, self._factor)

    def factor_and_slope(self, soc: float) -> tuple[float, float]:
        """The factor at one ``soc`` and its slope d/dSoC (0 beyond the table's ends)."""
        xs, fs = self._soc, self._factor
        j = int(np.searchsorted(xs, soc, side="right"))
        if j == 0 or j == xs.size:
            return float(fs[0] if j == 0 else fs[-1]), 0.0
        slope = (fs[j] - fs[j - 1]) / (xs[j] - xs[j - 1])
        return float(fs[j - 1] + (soc - xs[j - 1]) * slope), float(slope)

    def to_dict(self) -> dict[str, Any]:
        return {"soc": [float(x) for x in self.soc], "factor": [float(x) for x in self.factor]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ResistanceScale:
        return cls(
            soc=tuple(float(x) for x in data["soc"]),
            factor=tuple(float(x) for x in data["factor"]),
        )


@dataclass(frozen=True, eq=False)
class BatteryModel:
    """A battery (cell or pack) as the estimator sees it.

    ``ocv_of_soc`` is the forward model V_oc(SoC) (the paper's Table 3);
    ``soc_of_ocv`` its inverse SoC(V_oc) (Table 4), used by Eq. (36).
    ``fit_stats`` holds identification statistics when the model was fitted from a test
    (``rmse_v``, ``max_abs_error_v``, ...), else is empty. ``resistance_scale``, when
    given, makes R_i and R_d functions of SoC (:class:`ResistanceScale`); without it they
    are constant, as in the paper.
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
    resistance_scale: ResistanceScale | None = None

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

    def resistance_factor(self, soc: ArrayLike) -> NDArray[np.float64]:
        """The factor on R_i and R_d at ``soc`` (ones without a resistance scale)."""
        if self.resistance_scale is None:
            return np.ones_like(np.asarray(soc, dtype=float))
        return self.resistance_scale(soc)

    def to_dict(self) -> dict[str, Any]:
        out = {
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
        if self.resistance_scale is not None:
            out["resistance_scale"] = self.resistance_scale.to_dict()
        return out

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
            resistance_scale=(
                None
                if data.get("resistance_scale") is None
                else ResistanceScale.from_dict(data["resistance_scale"])
            ),
        )
