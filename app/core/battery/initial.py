"""The initial state of charge from a rested or lightly loaded voltage, with its uncertainty.

Eq. (23) at a sample taken at rest or at a low, steady current gives the open-circuit
voltage ``V_oc = V_b + R_i I_b + V_d``. The polarisation ``V_d`` is unknown when the
estimate starts (it lies between 0, just after a rest, and ``R_d I``, its steady state),
so the estimate takes its middle, ``V_oc = V_b + (R_i + R_d / 2) I``, and the fuzzy
SoC(OCV) model (Section 3.3.1, Table 4's role) maps it to a SoC. With no load this is
the paper's rested OCV; under load it is ``V + R_i I`` plus half the polarisation.

Uncertainty (first-order propagation through the OCV curve). The OCV is known to

    sigma_ocv^2 = sigma_V^2 + (R_i sigma_I)^2 + (sigma_Ri I)^2 + (R_d I / sqrt(12))^2
                  + sigma_model^2

(sensor noise, current noise through R_i, a relative error of R_i, the polarisation
uniform on ``[0, R_d I]``, and the model's own OCV error), and a voltage error ``dV``
moves the SoC by ``dV / (dV_oc/dSoC)``, so ``sigma_SoC = sigma_ocv / slope``. The slope is
taken from the forward model OCV(SoC) by a central difference over +-0.02 of SoC (the
fuzzy consequent slope ignores the membership derivative and is wrong between rules).
Where the OCV is flat the same voltage error is a large SoC error: that is what makes the
filter start cautious there. ``sigma_SoC`` is capped at 0.5 (nothing is known).

Where the first-order propagation fails - a flat spot or a dip of the curve (the paper's
Table 3 at SoC 0.375-0.41, where the central slope is about 0 and ``sigma_SoC`` would be
the cap) - the doubt is the spread of SoC over the voltages within one ``sigma_ocv``: half
the SoC interval between the points where the increasing table of the model
(:class:`app.core.battery.ocv.MonotoneOcv`) reaches ``ocv -+ sigma_ocv``. That secant is
used whenever the central slope is below half of it.

``sigma_model``: a model fitted to this pack has its fit RMSE (``fit_stats["rmse_v"]``, and
the worst validation RMSE when there is one); a model that was not fitted to this pack (the
paper's published tables) is given :data:`UNFITTED_OCV_STD_V_PER_CELL` per series cell.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.core.battery.model import BatteryModel
from app.core.battery.ocv import MonotoneOcv

UNFITTED_OCV_STD_V_PER_CELL = 0.03
"""OCV error of a model not fitted to this pack, V per series cell (1 sigma). LiPo rest-
voltage charts from different makers disagree by 20-50 mV per cell between 20 % and 90 %
(the paper's Table 3 and the simulator's chart differ by up to 0.1 V per 3S pack)."""
UNFITTED_R_I_REL_STD = 0.3
"""Relative error of R_i for a model not fitted to this pack (ageing raises it by 50 %)."""
FITTED_R_I_REL_STD = 0.1
"""Relative error of R_i for a model fitted to this pack, in the initial SoC (as before)."""
FITTED_R_I_REL_STD_FLOOR = 0.03
"""The least R_i doubt of a fitted model in flight (:func:`r_i_rel_std`)."""


def r_i_rel_std(battery: BatteryModel) -> float:
    """Relative doubt of ``battery``'s R_i for the filter: 30 % for a model not fitted to the
    pack; for a fitted one the fit's own relative standard error
    (``fit_stats["relative_std"]["r_i_ohm"]``), at least 3 %. A pack that aged since its test
    is seen by the resistance estimated in flight (:mod:`app.core.battery.health`), which
    then sets the doubt."""
    if not is_fitted(battery):
        return UNFITTED_R_I_REL_STD
    stats = battery.fit_stats or {}
    cell = stats.get("cell_fit_stats")
    for src in (stats, cell if isinstance(cell, dict) else {}):
        rel = src.get("relative_std")
        x = rel.get("r_i_ohm") if isinstance(rel, dict) else None
        if isinstance(x, int | float) and math.isfinite(x):
            return max(float(x), FITTED_R_I_REL_STD_FLOOR)
    return FITTED_R_I_REL_STD_FLOOR


SLOPE_STEP_SOC = 0.02
MAX_SOC_STD = 0.5


def model_ocv_std_v(battery: BatteryModel) -> float:
    """``sigma_model``: the OCV error to expect of ``battery`` on a pack, V (1 sigma)."""
    stats = battery.fit_stats or {}
    fit = stats.get("rmse_v")
    if isinstance(fit, int | float) and math.isfinite(fit) and is_fitted(battery):
        val = stats.get("validation", {})
        worst = val.get("worst_rmse_v", val.get("rmse_v")) if isinstance(val, dict) else None
        if isinstance(worst, int | float) and math.isfinite(worst):
            return float(max(fit, worst))
        return float(fit)
    return UNFITTED_OCV_STD_V_PER_CELL * battery.cells_series


def is_fitted(battery: BatteryModel) -> bool:
    """Whether ``battery`` was identified from a test (``identify_battery``'s statistics).

    A pack scaled from a tested cell (``fit-battery --series N``,
    :func:`app.core.battery.pack.scale_to_pack`) keeps the cell's statistics under
    ``cell_fit_stats``: it is fitted too (before issue 18 it was taken for the paper's
    tables, and the user was told to run ``fit-battery`` on a pack that had been fitted).
    """
    stats = battery.fit_stats or {}
    cell = stats.get("cell_fit_stats")
    return "capacity_source" in stats or (isinstance(cell, dict) and "capacity_source" in cell)


def step_resistance_ratio(battery: BatteryModel) -> float:
    """Median ohmic step resistance of the battery's test over its fitted ``R_i`` (1 if unknown).

    A 1-RC fit of a pack puts part of the fast polarisation into ``R_i``, so the step
    resistance seen in flight (:mod:`app.core.battery.health`) is below ``R_i`` on the very
    pack that was tested (0.84 on the simulator's pack); this is the reference it is judged
    against.
    """
    stats = battery.fit_stats or {}
    cell = stats.get("cell_fit_stats")
    for src in (stats, cell if isinstance(cell, dict) else {}):
        x = src.get("step_resistance_ratio")
        if isinstance(x, int | float) and math.isfinite(x) and x > 0:
            return float(x)
    return 1.0


def ocv_slope_v(battery: BatteryModel, soc: float) -> float:
    """``dV_oc/dSoC`` of the forward model at ``soc``, central difference, V per unit SoC."""
    lo = min(max(soc - SLOPE_STEP_SOC, 0.0), 1.0 - 2 * SLOPE_STEP_SOC)
    hi = lo + 2 * SLOPE_STEP_SOC
    v = np.asarray(battery.ocv_of_soc(np.array([lo, hi])), dtype=float)
    return float((v[1] - v[0]) / (hi - lo))


@dataclass(frozen=True)
class InitialSoc:
    """Result of :func:`initial_soc`.

    Attributes
    ----------
    soc : float
        In [0, 1].
    soc_std : float
        One sigma, ``sigma_ocv / slope`` (module docstring), at most 0.5.
    ocv_v : float
        The OCV estimate the SoC was read at.
    ocv_std_v : float
    slope_v : float
        ``dV_oc/dSoC`` there, V per unit SoC.
    v_d_v, v_d_std_v : float
        The polarisation assumed (``R_d I / 2``) and its standard deviation.
    """

    soc: float
    soc_std: float
    ocv_v: float
    ocv_std_v: float
    slope_v: float
    v_d_v: float
    v_d_std_v: float

    @property
    def covariance(self) -> np.ndarray:
        """Initial EKF covariance ``P_0 = diag(sigma_SoC^2, sigma_Vd^2)``, shape (2, 2)."""
        return np.diag([self.soc_std**2, max(self.v_d_std_v, 1e-4) ** 2])


def initial_soc(
    battery: BatteryModel,
    voltage_v: float,
    current_a: float,
    *,
    voltage_std_v: float = 0.01,
    current_std_a: float = 0.05,
) -> InitialSoc:
    """SoC from one rested or lightly loaded sample (module docstring).

    Parameters
    ----------
    battery : BatteryModel
    voltage_v, current_a : float
        The sample (discharge current positive).
    voltage_std_v, current_std_a : float
        Sensor noise (1 sigma).

    Raises
    ------
    ValueError
        Non-finite or non-positive voltage, non-finite current.
    """
    if not (math.isfinite(voltage_v) and voltage_v > 0 and math.isfinite(current_a)):
        raise ValueError(
            f"initial SoC needs a finite voltage > 0 and a finite current, got "
            f"{voltage_v!r} V, {current_a!r} A"
        )
    ecm = battery.ecm
    i = float(current_a)
    v_d = 0.5 * ecm.r_d_ohm * i
    ocv = float(voltage_v) + ecm.r_i_ohm * i + v_d
    r_rel = FITTED_R_I_REL_STD if is_fitted(battery) else UNFITTED_R_I_REL_STD
    v_d_std = abs(ecm.r_d_ohm * i) / math.sqrt(12.0)
    ocv_std = math.sqrt(
        voltage_std_v**2
        + (ecm.r_i_ohm * current_std_a) ** 2
        + (r_rel * ecm.r_i_ohm * i) ** 2
        + v_d_std**2
        + model_ocv_std_v(battery) ** 2
    )
    soc = float(np.clip(battery.soc_of_ocv(ocv), 0.0, 1.0))
    slope = ocv_slope_v(battery, soc)
    table = MonotoneOcv.from_model(battery.ocv_of_soc)
    spread = 0.5 * (table.soc_at(ocv + ocv_std) - table.soc_at(ocv - ocv_std))
    secant = ocv_std / spread if spread > 0 else math.inf
    if slope > 0 and (spread <= 0 or slope >= 0.5 * secant):  # spread 0: beyond the table
        soc_std = min(ocv_std / slope, MAX_SOC_STD)
    else:  # a flat spot or a dip: the first order does not hold (module docstring)
        soc_std = min(spread, MAX_SOC_STD) if spread > 0 else MAX_SOC_STD
    return InitialSoc(
        soc=soc,
        soc_std=float(soc_std),
        ocv_v=ocv,
        ocv_std_v=float(ocv_std),
        slope_v=slope,
        v_d_v=v_d,
        v_d_std_v=v_d_std,
    )


def initial_soc_at(
    battery: BatteryModel,
    time_s: ArrayLike,
    voltage_v: ArrayLike,
    current_a: ArrayLike,
    *,
    at_index: int,
    lookback_s: float = 60.0,
    voltage_std_v: float = 0.01,
    current_std_a: float = 0.05,
) -> InitialSoc:
    """The SoC at sample ``at_index`` (a take-off) from the most lightly loaded sample before it.

    Among the finite samples from ``lookback_s`` before ``at_index`` up to it, the one with
    the smallest ``|I|`` (on the ground, armed or not) gives :func:`initial_soc`; the charge
    drawn from there to ``at_index`` (trapezoid, Eq. (21)) is subtracted. A take-off
    current is 10-25 times the idle current, and ``R_i I`` of a model not fitted to the pack
    is uncertain by a third of itself: reading the OCV before take-off is what makes the
    start right. When no sample before ``at_index`` is finite, ``at_index`` itself is used.

    Parameters
    ----------
    time_s, voltage_v, current_a : array_like, shape (N,)
        NaN marks a sample without a battery measurement.
    at_index : int
    lookback_s : float

    Raises
    ------
    ValueError
        No finite battery sample up to ``at_index``.
    """
    t = np.asarray(time_s, dtype=float).ravel()
    v = np.asarray(voltage_v, dtype=float).ravel()
    i = np.asarray(current_a, dtype=float).ravel()
    if not 0 <= at_index < t.size:
        raise ValueError(f"at_index {at_index} is outside the {t.size} samples")
    window = np.arange(at_index + 1)
    ok = np.isfinite(v[window]) & np.isfinite(i[window]) & (v[window] > 0)
    ok &= t[window] >= t[at_index] - lookback_s
    if not ok.any():
        raise ValueError("no battery sample with a finite voltage and current to start from")
    candidates = window[ok]
    k = int(candidates[np.argmin(np.abs(i[candidates]))])
    start = initial_soc(
        battery, float(v[k]), float(i[k]), voltage_std_v=voltage_std_v, current_std_a=current_std_a
    )
    seg = slice(k, at_index + 1)
    ts, cur = t[seg], i[seg]
    cur = np.interp(ts, ts[np.isfinite(cur)], cur[np.isfinite(cur)])
    drawn_c = float(np.sum(0.5 * (cur[1:] + cur[:-1]) * np.diff(ts)))
    return dataclasses.replace(
        start, soc=float(np.clip(start.soc - drawn_c / battery.ecm.c_t_f, 0.0, 1.0))
    )
