"""Battery identification from a pulse-discharge (HPPC-like) test, Section 3.3.1 / Experiment 1.

The paper characterises its battery with constant-current discharges separated by
15-minute relaxations (Section 4.1, Fig. 11). :func:`identify_battery` does the same
for any such test:

1. Rests are runs with ``|I| < rest_current_a`` lasting at least ``min_rest_s``
   (:func:`find_rests`). The trace starts at the relaxed end of the rest at full charge
   that the pulses follow (:func:`pulse_test_window`), taken as ``soc_start`` (1.0), and
   ends before the next recharge: cyclers often run a preconditioning discharge and
   charge before the test, and a recharge after it; those samples are dropped.
2. The relaxed end of every rest is an OCV point; its SoC comes from Coulomb counting,
   Eq. (21), from the start.
3. R_i, R_d and C_d are fitted by ``scipy.optimize.least_squares`` on the terminal
   voltage of the whole trace, Eqs. (21)-(24), with OCV(SoC) a monotone cubic (PCHIP)
   interpolant of the rest points. Below the lowest rest point, where the test ends in a
   discharge to the cut-off, ``n_tail_knots`` OCV knots are fitted as well.
4. The fuzzy OCV(SoC) and SoC(OCV) models are fitted to the interpolated curve
   (:func:`app.core.battery.ocv.fit_ocv_models`), and the statistics are those of the
   final :class:`BatteryModel` (fuzzy OCV) over the trace.

C_T and Q_B. The voltage constrains OCV as a function of the charge removed; C_T only
sets the scale of the SoC axis, so it is not identifiable from voltage alone (any C_T
fits equally well with rescaled OCV points). The SoC axis is therefore fixed by
definition: SoC = ``soc_start`` at the first rest and 0 at the end of the test (the
discharge cut-off), so ``Q_B`` is the net charge removed between them, ``eta = 1`` and
``C_T = 3600 Q_B`` (Eq. (20)). Pass ``capacity_ah`` to impose another capacity.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import PchipInterpolator
from scipy.optimize import least_squares

from app.core.battery.ecm import Hold, coulomb_count, simulate_ecm, simulate_ecm_parameters
from app.core.battery.model import (
    SECONDS_PER_HOUR,
    BatteryModel,
    EcmParameters,
    ResistanceScale,
)
from app.core.battery.ocv import fit_ocv_models

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class RestPeriods:
    """Rest runs found by :func:`find_rests`.

    Attributes
    ----------
    start_index, end_index : ndarray of int, shape (K,)
        First and last (relaxed) sample of each rest, inclusive.
    duration_s : ndarray, shape (K,)
    """

    start_index: IntArray
    end_index: IntArray
    duration_s: FloatArray

    @property
    def count(self) -> int:
        return int(self.start_index.size)


def find_rests(
    time_s: ArrayLike,
    current_a: ArrayLike,
    *,
    rest_current_a: float = 0.05,
    min_rest_s: float = 600.0,
) -> RestPeriods:
    """Runs of samples with ``|I| < rest_current_a`` lasting at least ``min_rest_s``.

    Parameters
    ----------
    time_s, current_a : array_like, shape (N,)
    rest_current_a : float
        Cyclers log a few mA during rests; the default suits cells of a few Ah and more.
    min_rest_s : float
        Duration from the first to the last sample of the run.

    Returns
    -------
    RestPeriods
    """
    t = np.asarray(time_s, dtype=float).ravel()
    rest = np.abs(np.asarray(current_a, dtype=float).ravel()) < rest_current_a
    edges = np.diff(np.concatenate([[0], rest.astype(np.int8), [0]]))
    start = np.flatnonzero(edges == 1)
    end = np.flatnonzero(edges == -1) - 1
    duration = t[end] - t[start]
    ok = duration >= min_rest_s
    return RestPeriods(
        start_index=start[ok].astype(np.int64),
        end_index=end[ok].astype(np.int64),
        duration_s=duration[ok],
    )


FULL_REST_TOLERANCE = 0.01
"""A rest is "at full charge" when its relaxed voltage is within this fraction of the
highest relaxed rest voltage of the file (1 %: 42 mV for a 4.2 V cell; the 1 h rests of
the ORNL HPPC files are 10 % of charge, 90 mV, apart near full)."""


MIN_RECHARGE_S = 300.0


def _charge_runs(current_a: FloatArray, rest_current_a: float) -> tuple[IntArray, IntArray]:
    """First and one-past-last index of each run of charging samples (``I < -threshold``)."""
    charging = current_a < -rest_current_a
    edges = np.diff(np.concatenate([[0], charging.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def _recharge_start(
    t: FloatArray, i: FloatArray, start: int, rest_current_a: float, *, hold: Hold = "next"
) -> int:
    """Index of the first recharge after ``start``, else ``len(t)``.

    A recharge is a charging run of at least :data:`MIN_RECHARGE_S` that puts back at
    least half of the net charge removed since ``start``. The charge pulses of an HPPC test
    last 10 s (and may put back 75 % of the discharge pulse before them, USABC).
    """
    q = np.concatenate([[0.0], np.cumsum((i[1:] if hold == "next" else i[:-1]) * np.diff(t))])
    begins, ends = _charge_runs(i, rest_current_a)
    for b, e in zip(begins, ends, strict=True):
        if b <= start:
            continue
        if t[min(e, t.size - 1)] - t[b - 1] < MIN_RECHARGE_S:
            continue
        removed = q[b - 1] - q[start]
        put_back = q[b - 1] - q[min(e, t.size - 1)]
        if removed <= 0 or put_back >= 0.5 * removed:
            return int(b)
    return int(t.size)


@dataclass(frozen=True)
class PulseTestWindow:
    """Where the pulse test is in a cycler file (:func:`pulse_test_window`).

    Attributes
    ----------
    start_index : int
        Relaxed end of the rest at full charge.
    stop_index : int
        One past the last sample before the next recharge (or the end of the file).
    n_rests : int
        Rests of ``min_rest_s`` inside the window, the full-charge one included.
    dropped_before_s, dropped_after_s : float
        Duration of the file left out before and after the window.
    """

    start_index: int
    stop_index: int
    n_rests: int
    dropped_before_s: float
    dropped_after_s: float


def pulse_test_window(
    time_s: ArrayLike,
    current_a: ArrayLike,
    voltage_v: ArrayLike,
    *,
    rest_current_a: float = 0.05,
    min_rest_s: float = 600.0,
    min_rests: int = 3,
) -> PulseTestWindow:
    """The pulse-discharge test inside a cycler file: from the rest at full charge on.

    Candidates are the rests (:func:`find_rests`) whose relaxed voltage is within
    :data:`FULL_REST_TOLERANCE` of the highest relaxed rest voltage; the first one that
    is followed by at least ``min_rests - 1`` more rests before the next recharge
    (:func:`_recharge_start`) starts the test. A preconditioning discharge to the cut-off
    and the charge before it are thereby skipped (the ORNL 10 degC file), and a test that
    starts at full charge (the ORNL 25 degC file, the simulated test) starts at its first
    rest as before.

    Raises
    ------
    ValueError
        No rest at all, or no rest at full charge followed by a pulse sequence; the
        message gives the rest voltages found.
    """
    t, i, v = _check_trace(time_s, current_a, voltage_v)
    rests = find_rests(t, i, rest_current_a=rest_current_a, min_rest_s=min_rest_s)
    if rests.count == 0:
        raise ValueError(
            f"found no rest of at least {min_rest_s:g} s with |I| < {rest_current_a:g} A; "
            "the identification needs a pulse-discharge test with relaxations"
        )
    v_rest = v[rests.end_index]
    v_full = float(np.max(v_rest))
    full = np.flatnonzero(v_rest >= v_full * (1.0 - FULL_REST_TOLERANCE))
    for k in full:
        start = int(rests.end_index[k])
        stop = _recharge_start(t, i, start, rest_current_a)
        inside = int(np.count_nonzero((rests.end_index >= start) & (rests.end_index < stop)))
        if inside >= min_rests:
            return PulseTestWindow(
                start_index=start,
                stop_index=stop,
                n_rests=inside,
                dropped_before_s=float(t[start] - t[0]),
                dropped_after_s=float(t[-1] - t[stop - 1]),
            )
    shown = ", ".join(f"{x:.3f}" for x in v_rest[:12]) + (" ..." if v_rest.size > 12 else "")
    raise ValueError(
        f"found {rests.count} rest(s) of at least {min_rest_s:g} s (relaxed at {shown} V) "
        f"but none at full charge (within {100 * FULL_REST_TOLERANCE:g} % of {v_full:.3f} V) "
        f"is followed by {min_rests - 1} more rests before the next recharge; the "
        "identification needs a pulse-discharge test (discharges with relaxations) that "
        "starts fully charged"
    )


@dataclass(frozen=True, eq=False)
class BatteryIdentification:
    """Result of :func:`identify_battery`: the model plus what is needed to plot it.

    Attributes
    ----------
    battery : BatteryModel
        ``fit_stats`` holds ``rmse_v``, ``max_abs_error_v`` (final model over the
        trace), ``n_rest_points``, ``n_samples``, the fitted parameters, the
        least-squares cost and status, and the OCV model's own errors.
    time_s, current_a, voltage_v : ndarray, shape (N,)
        The trace used (from the full-charge rest's relaxed end to before any recharge).
    model_voltage_v, soc : ndarray, shape (N,)
        The final model's terminal voltage and SoC along the trace.
    rest_time_s, rest_soc, rest_ocv_v : ndarray, shape (K,)
        OCV points (relaxed rest ends), SoC decreasing in test order.
    ocv_curve_soc, ocv_curve_v : ndarray, shape (M,)
        The interpolated OCV curve (with fitted tail knots) the fuzzy model was fitted to.
    start_index : int
        Index in the caller's arrays of the trace's first sample.
    """

    battery: BatteryModel
    time_s: FloatArray
    current_a: FloatArray
    voltage_v: FloatArray
    model_voltage_v: FloatArray
    soc: FloatArray
    rest_time_s: FloatArray
    rest_soc: FloatArray
    rest_ocv_v: FloatArray
    ocv_curve_soc: FloatArray
    ocv_curve_v: FloatArray
    start_index: int

    @property
    def residual_v(self) -> FloatArray:
        """Model minus measured terminal voltage, shape (N,)."""
        return self.model_voltage_v - self.voltage_v


def _check_trace(
    time_s: ArrayLike, current_a: ArrayLike, voltage_v: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    t = np.asarray(time_s, dtype=float).ravel()
    i = np.asarray(current_a, dtype=float).ravel()
    v = np.asarray(voltage_v, dtype=float).ravel()
    if not (t.size == i.size == v.size):
        raise ValueError(
            f"time_s, current_a and voltage_v have {t.size}, {i.size}, {v.size} samples: "
            "they must agree"
        )
    for name, arr in (("time_s", t), ("current_a", i), ("voltage_v", v)):
        if not np.all(np.isfinite(arr)):
            k = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ValueError(f"{name} is not finite at sample {k}")
    if np.any(np.diff(t) < 0):
        k = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        raise ValueError(f"time_s decreases at sample {k}")
    return t, i, v


def _step_resistances(
    t: FloatArray, i: FloatArray, v: FloatArray
) -> tuple[NDArray[np.intp], FloatArray]:
    """``-dV/dI`` over every current step sampled within a second, and the sample before it.

    A step is a change of more than a tenth of the test's largest current; within a second
    the polarisation has hardly moved, so the ratio is the ohmic resistance.
    """
    di, dv, dt = np.diff(i), np.diff(v), np.diff(t)
    step = np.flatnonzero((np.abs(di) > 0.1 * max(float(np.max(np.abs(i))), 1e-9)) & (dt <= 1.0))
    return step, -dv[step] / di[step]


def _initial_r_i(t: FloatArray, i: FloatArray, v: FloatArray) -> float:
    """Median ``-dV/dI`` over current steps sampled within a second: R_i's first guess."""
    _, r = _step_resistances(t, i, v)
    r = r[r > 0]
    if r.size:
        return float(np.median(r))
    return float(max(np.ptp(v), 0.01) / (10.0 * max(float(np.max(np.abs(i))), 1e-3)))


def resistance_scale_from_steps(
    time_s: FloatArray, current_a: FloatArray, voltage_v: FloatArray, soc: FloatArray,
    *, bin_soc: float = 0.05, min_levels: int = 3,
) -> ResistanceScale | None:  # fmt: skip
    """The SoC dependence of the resistance, from the test's own current steps.

    Every step of the current sampled within a second (a pulse or a discharge starting or
    ending) gives the ohmic resistance ``-dV/dI`` at its SoC. Their median per SoC bin of
    ``bin_soc``, over the median of all of them, is the factor on R_i and R_d
    (:class:`ResistanceScale`). None with fewer than ``min_levels`` bins, or when the steps
    do not give positive resistances.
    """
    step, r = _step_resistances(time_s, current_a, voltage_v)
    at = soc[step]  # the SoC where the step happened (a step's charge is negligible)
    keep = (r > 0) & np.isfinite(r) & np.isfinite(at)
    r, at = r[keep], at[keep]
    if r.size == 0:
        return None
    level = np.round(at / bin_soc) * bin_soc
    levels = np.unique(level)
    if levels.size < min_levels:
        return None
    median_r = np.array([np.median(r[level == x]) for x in levels])
    factor = np.clip(median_r / float(np.median(r)), 0.25, 10.0)
    return ResistanceScale(
        soc=tuple(round(float(x), 6) + 0.0 for x in levels),  # + 0.0: no -0.0 in the file
        factor=tuple(float(x) for x in factor),
    )


def identify_battery(
    time_s: ArrayLike,
    current_a: ArrayLike,
    voltage_v: ArrayLike,
    *,
    n_rules: int = 8,
    rest_current_a: float = 0.05,
    min_rest_s: float = 600.0,
    soc_start: float = 1.0,
    capacity_ah: float | None = None,
    n_tail_knots: int = 2,
    hold: Hold = "next",
    name: str = "fitted-cell",
) -> BatteryIdentification:
    """Identify the 1-RC model, Eqs. (20)-(24), and fuzzy OCV models from a pulse test.

    See the module docstring for the method. Every sample of the trace is used (a
    13,000-sample HPPC fits in well under a second: the simulation is vectorised).

    Parameters
    ----------
    time_s, current_a, voltage_v : array_like, shape (N,)
        Discharge current positive.
    n_rules : int
        Rules of each fuzzy OCV model.
    rest_current_a, min_rest_s : float
        Rest detection, :func:`find_rests`.
    soc_start : float
        SoC at the relaxed end of the first rest.
    capacity_ah : float, optional
        Q_B; by default the net charge removed from the first rest to the end.
    n_tail_knots : int
        OCV knots fitted below the lowest rest point (0 to extrapolate the PCHIP).
    hold : {"next", "previous"}
        Current hold convention, :mod:`app.core.battery.ecm`; cyclers log "next".
    name : str

    Returns
    -------
    BatteryIdentification

    Raises
    ------
    ValueError
        Too few rests, no net discharge, or a fit that fails; the message says which.
    """
    started = _time.perf_counter()
    t_all, i_all, v_all = _check_trace(time_s, current_a, voltage_v)
    window = pulse_test_window(
        t_all, i_all, v_all, rest_current_a=rest_current_a, min_rest_s=min_rest_s
    )
    k0, k1 = window.start_index, window.stop_index
    t, i, v = t_all[k0:k1], i_all[k0:k1], v_all[k0:k1]
    rests = find_rests(t, i, rest_current_a=rest_current_a, min_rest_s=min_rest_s)
    # The window starts at the relaxed end of its first rest: that sample is a rest point.
    rests = RestPeriods(
        start_index=np.concatenate([[0], rests.start_index[rests.end_index > 0]]),
        end_index=np.concatenate([[0], rests.end_index[rests.end_index > 0]]),
        duration_s=np.concatenate([[0.0], rests.duration_s[rests.end_index > 0]]),
    )
    removed_ah = -(coulomb_count(t, i, 0.0, 1.0, hold=hold))  # Ah removed since k0
    if capacity_ah is None:
        if not removed_ah[-1] > 0:
            raise ValueError(
                "the test removes no net charge after its first rest: cannot set the capacity"
            )
        capacity = float(removed_ah[-1] / soc_start)
        capacity_source = "net charge removed from the first rest to the end of the test"
    else:
        if not capacity_ah > 0:
            raise ValueError(f"capacity_ah must be positive, got {capacity_ah!r}")
        capacity = float(capacity_ah)
        capacity_source = "given"
    c_t = SECONDS_PER_HOUR * capacity
    soc = soc_start - removed_ah / capacity

    idx = rests.end_index
    r_soc, r_ocv, r_time = soc[idx], v[idx], t[idx]
    order = np.argsort(r_soc, kind="stable")
    k_soc, k_ocv = r_soc[order], r_ocv[order]
    distinct = np.concatenate([np.diff(k_soc) > 1e-4, [True]])  # keep the later of twins
    k_soc, k_ocv = k_soc[distinct], k_ocv[distinct]
    if k_soc.size < 3:
        raise ValueError("fewer than 3 rests at distinct SoC: cannot draw the OCV curve")

    soc_low = float(min(soc.min(), 0.0))
    n_tail = n_tail_knots if soc_low < k_soc[0] - 0.005 else 0
    tail_soc = np.linspace(soc_low, k_soc[0], n_tail + 1)[:-1]
    slope0 = (k_ocv[1] - k_ocv[0]) / (k_soc[1] - k_soc[0])
    v_floor = float(min(v.min(), k_ocv.min()) - 1.0)
    tail0 = np.clip(k_ocv[0] + slope0 * (tail_soc - k_soc[0]), v_floor + 1e-3, k_ocv[0] - 1e-6)

    def ocv_curve(tail: FloatArray) -> PchipInterpolator:
        return PchipInterpolator(
            np.concatenate([tail_soc, k_soc]), np.concatenate([tail, k_ocv]), extrapolate=True
        )

    def unpack(p: FloatArray) -> tuple[EcmParameters, FloatArray]:
        r_i, r_d, tau = np.exp(p[:3])
        return EcmParameters(float(r_i), float(r_d), float(tau / r_d), c_t), p[3:]

    # The resistance's SoC table scales the fitted R_i, R_d (1 at the test's median step).
    # It is not in the fit itself: below the lowest rests the OCV is an extrapolated tail, and
    # with the table in, least squares traded R_d and tau against that tail (simulated packs:
    # 8.7 -> 12.8 mV RMSE, tau 210 -> 296 s, margins 7.5 -> 13 % off at p90).
    scale = resistance_scale_from_steps(t, i, v, soc)

    def residual(p: FloatArray) -> FloatArray:
        ecm, tail = unpack(p)
        trace = simulate_ecm_parameters(ecm, ocv_curve(tail), t, i, soc_start, 0.0, hold=hold)
        return trace.voltage_v - v

    r_i0 = _initial_r_i(t, i, v)
    duration = max(float(t[-1] - t[0]), 10.0)
    p0 = np.concatenate([np.log([r_i0, r_i0, min(60.0, duration / 10)]), tail0])
    lower = np.concatenate([np.log([1e-6, 1e-6, 0.1]), np.full(n_tail, v_floor)])
    upper = np.concatenate([np.log([10.0, 10.0, duration]), np.full(n_tail, k_ocv[0])])
    fit = least_squares(residual, np.clip(p0, lower + 1e-9, upper - 1e-9), bounds=(lower, upper))
    if not fit.success:
        raise ValueError(f"the least-squares fit did not converge: {fit.message}")
    ecm, tail = unpack(fit.x)

    curve_soc = np.linspace(soc_low, max(1.0, float(k_soc[-1])), 1001)
    curve = ocv_curve(tail)
    curve_v = curve(curve_soc)
    ocv_fit = fit_ocv_models(curve_soc, curve_v, n_rules)
    grid = np.linspace(0.0, 1.0, 1001)
    nominal_v = float(np.mean(ocv_fit.ocv_of_soc(grid)))  # E_T = Q_B * mean OCV, Eq. (38)

    dof = max(fit.fun.size - fit.x.size, 1)
    jtj = fit.jac.T @ fit.jac
    cov = np.linalg.pinv(jtj) * (2.0 * fit.cost / dof)
    rel_std = np.sqrt(np.clip(np.diag(cov)[:3], 0.0, None))  # log-parameters: relative std

    provisional = BatteryModel(
        name=name,
        capacity_ah=capacity,
        nominal_voltage_v=nominal_v,
        ecm=ecm,
        ocv_of_soc=ocv_fit.ocv_of_soc,
        soc_of_ocv=ocv_fit.soc_of_ocv,
        resistance_scale=scale,
    )
    final = simulate_ecm(provisional, t, i, soc_start, 0.0, hold=hold)
    err = final.voltage_v - v
    stats: dict[str, Any] = {
        "method": "HPPC rests + scipy least_squares on terminal voltage, 1-RC (Eqs. 20-24)",
        "rmse_v": float(np.sqrt(np.mean(err**2))),
        "max_abs_error_v": float(np.max(np.abs(err))),
        "mean_error_v": float(np.mean(err)),
        "n_samples": int(t.size),
        "duration_s": float(t[-1] - t[0]),
        "test_start_time_s": float(t[0]),
        "dropped_before_s": window.dropped_before_s,
        "dropped_after_s": window.dropped_after_s,
        "n_rest_points": int(k_soc.size),
        "rest_soc": [float(x) for x in k_soc],
        "rest_ocv_v": [float(x) for x in k_ocv],
        "tail_soc": [float(x) for x in tail_soc],
        "tail_ocv_v": [float(x) for x in tail],
        "r_i_ohm": ecm.r_i_ohm,
        "r_d_ohm": ecm.r_d_ohm,
        "c_d_f": ecm.c_d_f,
        "c_t_f": ecm.c_t_f,
        "tau_s": ecm.tau_s,
        "relative_std": {
            "r_i_ohm": float(rel_std[0]),
            "r_d_ohm": float(rel_std[1]),
            "tau_s": float(rel_std[2]),
        },
        "capacity_ah": capacity,
        "capacity_source": capacity_source,
        "eta": 1.0,
        "soc_start": float(soc_start),
        "interpolated_ocv_rmse_v": float(np.sqrt(np.mean(fit.fun**2))),
        "cost": float(fit.cost),
        "nfev": int(fit.nfev),
        "optimality": float(fit.optimality),
        "status": int(fit.status),
        "message": str(fit.message),
        "ocv_rules": int(n_rules),
        "ocv_fuzzy_rmse_v": ocv_fit.rmse_v,
        "ocv_fuzzy_max_abs_error_v": ocv_fit.max_abs_error_v,
        "ocv_monotone": ocv_fit.monotone,
        "round_trip_max_abs_soc": ocv_fit.round_trip_max_abs_soc,
        "hold": hold,
        "discretisation": "exact zero-order hold",
        "fit_time_s": float(_time.perf_counter() - started),
        # the median ohmic step over R_i: what a step seen in flight is compared with
        "step_resistance_ratio": float(r_i0 / ecm.r_i_ohm),
    }
    if scale is not None:
        stats["resistance_scale_method"] = (
            "ohmic step -dV/dI of every current step sampled within 1 s, median per 5 % of "
            "SoC over the median of all steps"
        )
    battery = BatteryModel(
        name=name,
        capacity_ah=capacity,
        nominal_voltage_v=nominal_v,
        ecm=ecm,
        ocv_of_soc=ocv_fit.ocv_of_soc,
        soc_of_ocv=ocv_fit.soc_of_ocv,
        fit_stats=stats,
        resistance_scale=scale,
    )
    return BatteryIdentification(
        battery=battery,
        time_s=t,
        current_a=i,
        voltage_v=v,
        model_voltage_v=final.voltage_v,
        soc=final.soc,
        rest_time_s=r_time,
        rest_soc=r_soc,
        rest_ocv_v=r_ocv,
        ocv_curve_soc=curve_soc,
        ocv_curve_v=curve_v,
        start_index=k0,
    )


@dataclass(frozen=True, eq=False)
class BatteryValidation:
    """Result of :func:`validate_battery`.

    Attributes
    ----------
    rmse_v, max_abs_error_v : float
        Terminal-voltage error of the model over the trace.
    soc0 : float
        Initial SoC used.
    time_s, voltage_v, model_voltage_v, soc : ndarray, shape (N,)
    """

    rmse_v: float
    max_abs_error_v: float
    soc0: float
    time_s: FloatArray
    voltage_v: FloatArray
    model_voltage_v: FloatArray
    soc: FloatArray

    @property
    def n_samples(self) -> int:
        return int(self.time_s.size)

    def to_stats(self) -> dict[str, Any]:
        return {
            "rmse_v": self.rmse_v,
            "max_abs_error_v": self.max_abs_error_v,
            "soc0": self.soc0,
            "n_samples": self.n_samples,
            "duration_s": float(self.time_s[-1] - self.time_s[0]),
        }


def validate_battery(
    battery: BatteryModel,
    time_s: ArrayLike,
    current_a: ArrayLike,
    voltage_v: ArrayLike,
    *,
    soc0: float | None = None,
    hold: Hold = "next",
) -> BatteryValidation:
    """Simulate ``battery`` on a measured trace and compare terminal voltages, Eq. (23).

    Parameters
    ----------
    battery : BatteryModel
    time_s, current_a, voltage_v : array_like, shape (N,)
    soc0 : float, optional
        Default: ``battery.soc_of_ocv(voltage_v[0])`` clipped to [0, 1], which assumes
        the trace starts relaxed (see :func:`discharge_window`).
    hold : {"next", "previous"}
    """
    t, i, v = _check_trace(time_s, current_a, voltage_v)
    s0 = float(np.clip(battery.soc_of_ocv(v[0]), 0.0, 1.0)) if soc0 is None else float(soc0)
    trace = simulate_ecm(battery, t, i, s0, 0.0, hold=hold)
    err = trace.voltage_v - v
    return BatteryValidation(
        rmse_v=float(np.sqrt(np.mean(err**2))),
        max_abs_error_v=float(np.max(np.abs(err))),
        soc0=s0,
        time_s=t,
        voltage_v=v,
        model_voltage_v=trace.voltage_v,
        soc=trace.soc,
    )


def discharge_window(
    time_s: ArrayLike,
    current_a: ArrayLike,
    *,
    rest_current_a: float = 0.05,
    min_rest_s: float = 300.0,
) -> slice:
    """The first discharge of a test, from a relaxed start to the end of its recovery.

    Starts at the last sample of the rest just before the first discharge sample
    (``I > rest_current_a``), which must last ``min_rest_s``; ends at the last sample of
    the rest that follows the discharge (or at the end of the data).

    Returns
    -------
    slice
        Into the caller's arrays.

    Raises
    ------
    ValueError
        No discharge, or no rest of ``min_rest_s`` right before it.
    """
    t = np.asarray(time_s, dtype=float).ravel()
    i = np.asarray(current_a, dtype=float).ravel()
    rest = np.abs(i) < rest_current_a
    dis = np.flatnonzero(i > rest_current_a)
    if dis.size == 0:
        raise ValueError("the test has no discharge")
    first = int(dis[0])
    if first == 0 or not rest[first - 1]:
        raise ValueError("the first discharge does not follow a rest")
    begin = first - 1
    while begin > 0 and rest[begin - 1]:
        begin -= 1
    if t[first - 1] - t[begin] < min_rest_s:
        raise ValueError(
            f"the rest before the first discharge lasts {t[first - 1] - t[begin]:g} s, "
            f"less than {min_rest_s:g} s: the start is not relaxed"
        )
    after = np.flatnonzero(rest[first:])
    if after.size == 0:
        return slice(first - 1, t.size)
    stop = first + int(after[0])
    busy = np.flatnonzero(~rest[stop:])
    end = t.size if busy.size == 0 else stop + int(busy[0])
    return slice(first - 1, end)


@dataclass(frozen=True, eq=False)
class DischargeCheck:
    """One discharge of a validation file (:func:`validate_discharges`).

    Attributes
    ----------
    number : int
        1 for the file's first discharge, in file order.
    start_time_s, duration_s : float
        Of the discharge itself (current flowing).
    window : slice or None
        Samples validated on: the relaxed end of the rest before the discharge to the end
        of the rest after it; ``None`` when skipped.
    validation : BatteryValidation or None
    skipped_reason : str or None
        Why this discharge was not validated on (it does not start from a relaxed full charge).
    """

    number: int
    start_time_s: float
    duration_s: float
    window: slice | None
    validation: BatteryValidation | None
    skipped_reason: str | None

    def to_stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "discharge": self.number,
            "start_time_s": self.start_time_s,
            "discharge_duration_s": self.duration_s,
        }
        if self.validation is not None:
            out.update(self.validation.to_stats())
        else:
            out["skipped"] = self.skipped_reason
        return out


def validate_discharges(
    battery: BatteryModel,
    time_s: ArrayLike,
    current_a: ArrayLike,
    voltage_v: ArrayLike,
    *,
    rest_current_a: float = 0.05,
    min_rest_s: float = 300.0,
    min_discharge_s: float = 60.0,
    hold: Hold = "next",
) -> tuple[DischargeCheck, ...]:
    """Validate ``battery`` on every discharge of a test that starts at full charge.

    A discharge is a run of ``I > rest_current_a`` lasting at least ``min_discharge_s``.
    It is validated on (:func:`validate_battery`, SoC_0 from the relaxed voltage) when it
    follows a rest of at least ``min_rest_s`` whose relaxed voltage is within
    :data:`FULL_REST_TOLERANCE` of the file's highest relaxed rest voltage, over the
    window from that rest's last sample to the end of the rest after the discharge (the
    recovery belongs to the test). Every other discharge is reported with the reason it
    was skipped (the file starts in the middle of it, the rest before it is too short,
    it does not start from full charge).

    Returns
    -------
    tuple of DischargeCheck
        One per discharge, in file order.

    Raises
    ------
    ValueError
        No discharge at all, or none that starts at full charge (the reasons are listed).
    """
    t, i, v = _check_trace(time_s, current_a, voltage_v)
    rest = np.abs(i) < rest_current_a
    dis = i > rest_current_a
    edges = np.diff(np.concatenate([[0], dis.astype(np.int8), [0]]))
    begins, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    long_enough = t[ends - 1] - t[np.maximum(begins - 1, 0)] >= min_discharge_s
    begins, ends = begins[long_enough], ends[long_enough]
    if begins.size == 0:
        raise ValueError(f"the test has no discharge of at least {min_discharge_s:g} s")
    rests = find_rests(t, i, rest_current_a=rest_current_a, min_rest_s=min_rest_s)
    v_full = float(np.max(v[rests.end_index])) if rests.count else float("nan")
    checks: list[DischargeCheck] = []
    for n, (b, e) in enumerate(zip(begins, ends, strict=True), start=1):
        start_time = float(t[b - 1] if b > 0 else t[b])
        duration = float(t[e - 1] - start_time)
        reason: str | None = None
        if b == 0 or not rest[b - 1]:
            reason = (
                "no rest before it: the file starts in the middle of this discharge"
                if b == 0
                else "it does not follow a rest"
            )
        else:
            r0 = b - 1
            while r0 > 0 and rest[r0 - 1]:
                r0 -= 1
            rest_s = float(t[b - 1] - t[r0])
            if rest_s < min_rest_s:
                reason = (
                    f"the rest before it lasts {rest_s:g} s, less than {min_rest_s:g} s: "
                    "the start is not relaxed"
                )
            elif not v[b - 1] >= v_full * (1.0 - FULL_REST_TOLERANCE):
                reason = (
                    f"it starts from a rest at {v[b - 1]:.3f} V, not at full charge "
                    f"({v_full:.3f} V, the file's highest relaxed voltage)"
                )
        if reason is not None:
            checks.append(DischargeCheck(n, start_time, duration, None, None, reason))
            continue
        after = np.flatnonzero(~rest[e:])
        stop = t.size if after.size == 0 else e + int(after[0])
        window = slice(b - 1, stop)
        val = validate_battery(battery, t[window], i[window], v[window], hold=hold)
        checks.append(DischargeCheck(n, start_time, duration, window, val, None))
    if not any(c.validation is not None for c in checks):
        listed = "; ".join(f"discharge {c.number}: {c.skipped_reason}" for c in checks)
        raise ValueError(f"no discharge starts from a relaxed full charge ({listed})")
    return tuple(checks)
