"""Truth battery: a series LiPo pack, each cell a 2-RC equivalent circuit.

Richer than the estimator's 1-RC model on purpose (so accuracy figures are not
circular): two RC pairs with different time constants, resistances that rise toward
empty, a realistic LiPo OCV curve, per-cell state (so one weak cell can be injected),
and the current found from the *electrical power demand* through the quadratic

    P = V_b I,  V_b = E - R_0 I,  E = sum_cells(OCV - v_1 - v_2)
    =>  I = (E - sqrt(E^2 - 4 R_0 P)) / (2 R_0),

which has no real root when the pack cannot deliver P (then the flight ends).

OCV curve: the widely published RC-LiPo rest-voltage chart (4.20 V full, 3.84 V at 50 %,
3.69 V at 10 %, 3.27 V empty), monotone PCHIP interpolation. It agrees with the paper's
Table 3 pack OCV within 0.05 V at SoC 0.1-0.3 (11.07/11.19/11.31 V vs 11.12/11.20/11.32 V).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import PchipInterpolator

from app.sim.vehicle import TruthBatteryParams

FloatArray = NDArray[np.float64]

LIPO_OCV_SOC = np.array(
    [0.00, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50,
     0.55, 0.60, 0.65, 0.70, 0.75, 0.80, 0.85, 0.90, 0.95, 1.00]
)  # fmt: skip
LIPO_OCV_CELL_V = np.array(
    [3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
     3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20]
)  # fmt: skip

_TABLE_N = 2000
_OCV_TABLE = PchipInterpolator(LIPO_OCV_SOC, LIPO_OCV_CELL_V)(np.linspace(0.0, 1.0, _TABLE_N + 1))
_OCV_LIST: list[float] = [float(x) for x in _OCV_TABLE]


def cell_ocv_v(soc: ArrayLike) -> FloatArray:
    """Open-circuit voltage of one cell, V, for state of charge in [0, 1] (clipped).

    Parameters
    ----------
    soc : array_like, shape (N,)

    Returns
    -------
    ndarray, shape (N,)
    """
    s = np.clip(np.asarray(soc, dtype=float), 0.0, 1.0)
    return np.asarray(np.interp(s, np.linspace(0.0, 1.0, _TABLE_N + 1), _OCV_TABLE), dtype=float)


def _ocv_scalar(soc: float) -> float:
    # Pure-Python table lookup: the battery integrator is a per-step recursion, and
    # numpy's per-call overhead on scalars would dominate it.
    if soc <= 0.0:
        return _OCV_LIST[0]
    if soc >= 1.0:
        return _OCV_LIST[-1]
    x = soc * _TABLE_N
    i = int(x)
    f = x - i
    return _OCV_LIST[i] + f * (_OCV_LIST[i + 1] - _OCV_LIST[i])


@dataclass(frozen=True)
class BatteryState:
    """State of every cell (tuples of length cells_series)."""

    soc: tuple[float, ...]
    v1_v: tuple[float, ...]
    v2_v: tuple[float, ...]
    consumed_ah: float = 0.0


@dataclass(frozen=True, eq=False)
class BatteryStep:
    """Result of integrating the pack over N steps (arrays of shape (N,)).

    ``cell_voltage_v`` has shape (N, cells). ``ok[k]`` is False from the first step the
    pack could not deliver the demanded power (then the values are held).
    """

    current_a: FloatArray
    voltage_v: FloatArray
    ocv_v: FloatArray
    soc: FloatArray
    cell_voltage_v: FloatArray
    ok: NDArray[np.bool_]


class TruthBattery:
    """A series pack of 2-RC cells integrated step by step.

    Parameters
    ----------
    params : TruthBatteryParams
    soc0 : float
        Initial state of charge of every cell (rested: RC voltages zero).
    """

    def __init__(self, params: TruthBatteryParams, soc0: float = 1.0) -> None:
        if not 0.0 <= soc0 <= 1.0:
            raise ValueError(f"initial state of charge must be in [0, 1], got {soc0}")
        self.params = params
        n = params.cells_series
        self.state = BatteryState(soc=(soc0,) * n, v1_v=(0.0,) * n, v2_v=(0.0,) * n)
        self.resistance_factor: list[float] = [1.0] * n

    def set_cell_resistance_factor(self, cell: int, factor: float) -> None:
        """Multiply one cell's resistances (a weak or damaged cell)."""
        if not 0 <= cell < self.params.cells_series or factor <= 0:
            raise ValueError(f"bad cell {cell} or resistance factor {factor}")
        self.resistance_factor[cell] = float(factor)

    def copy(self) -> TruthBattery:
        other = TruthBattery(self.params)
        other.state = replace(self.state)
        other.resistance_factor = list(self.resistance_factor)
        return other

    @property
    def soc(self) -> float:
        return sum(self.state.soc) / len(self.state.soc)

    def ocv_v(self) -> float:
        return sum(_ocv_scalar(s) for s in self.state.soc)

    def rest_voltage_v(self) -> float:
        """Terminal voltage at zero current (OCV minus polarisation)."""
        st = self.state
        return sum(_ocv_scalar(s) - a - b for s, a, b in zip(st.soc, st.v1_v, st.v2_v, strict=True))

    def step(self, power_w: ArrayLike, dt_s: float) -> BatteryStep:
        """Draw ``power_w[k]`` for ``dt_s`` each step; state advances in place.

        Parameters
        ----------
        power_w : array_like, shape (N,)
            Electrical power demanded at the terminals.
        dt_s : float

        Returns
        -------
        BatteryStep
            Terminal values at each step (current during the step, voltage with it).
        """
        p_list = [float(x) for x in np.asarray(power_w, dtype=float).ravel()]
        n = len(p_list)
        prm = self.params
        cells = prm.cells_series
        q_as = prm.capacity_ah * 3600.0
        e1 = math.exp(-dt_s / prm.tau1_s)
        e2 = math.exp(-dt_s / prm.tau2_s)
        soc = list(self.state.soc)
        v1 = list(self.state.v1_v)
        v2 = list(self.state.v2_v)
        rf = self.resistance_factor
        rise, scale = prm.low_soc_rise, prm.low_soc_scale
        consumed = self.state.consumed_ah
        cur = np.empty(n)
        vb = np.empty(n)
        ocv = np.empty(n)
        socm = np.empty(n)
        cellv = np.empty((n, cells))
        ok = np.ones(n, dtype=bool)
        failed = False
        i_a = 0.0
        for k in range(n):
            if not failed:
                shape = [
                    (1.0 + rise * math.exp(-max(s, 0.0) / scale)) * f
                    for s, f in zip(soc, rf, strict=True)
                ]
                ocvs = [_ocv_scalar(s) for s in soc]
                e = sum(ocvs) - sum(v1) - sum(v2)
                r0 = prm.r0_ohm * sum(shape)
                p = p_list[k]
                disc = e * e - 4.0 * r0 * p
                if disc < 0.0 or e <= 0.0:
                    failed = True
                else:
                    i_a = (e - math.sqrt(disc)) / (2.0 * r0) if p != 0.0 else 0.0
                    for c in range(cells):
                        cellv[k, c] = ocvs[c] - v1[c] - v2[c] - i_a * prm.r0_ohm * shape[c]
                        v1[c] = v1[c] * e1 + prm.r1_ohm * shape[c] * (1.0 - e1) * i_a
                        v2[c] = v2[c] * e2 + prm.r2_ohm * shape[c] * (1.0 - e2) * i_a
                        soc[c] -= i_a * dt_s / q_as
                    consumed += i_a * dt_s / 3600.0
                    cur[k] = i_a
                    vb[k] = e - r0 * i_a
                    ocv[k] = sum(ocvs)
                    socm[k] = sum(soc) / cells
            if failed:
                ok[k] = False
                if k == 0:
                    cur[k], vb[k], ocv[k], socm[k] = 0.0, 0.0, self.ocv_v(), self.soc
                    cellv[k, :] = 0.0
                else:
                    cur[k], vb[k], ocv[k], socm[k] = cur[k - 1], vb[k - 1], ocv[k - 1], socm[k - 1]
                    cellv[k, :] = cellv[k - 1, :]
        self.state = BatteryState(
            soc=tuple(soc), v1_v=tuple(v1), v2_v=tuple(v2), consumed_ah=consumed
        )
        return BatteryStep(
            current_a=cur, voltage_v=vb, ocv_v=ocv, soc=socm, cell_voltage_v=cellv, ok=ok
        )
