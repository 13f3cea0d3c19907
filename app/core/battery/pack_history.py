"""A physical pack's capacity and resistance across its flights, and its health.

Beyond the paper, which takes the battery of Section 3.3 as tested, once: a pack ages with
every cycle (less capacity, more resistance), and its profile, fitted when it was new, then
gives an optimistic E_T (Eq. (38)) and a too-high V_b on the circuit (Eqs. (20)-(23)).

* :func:`estimate_flight` re-estimates the pack from one recorded flight with the in-flight
  estimators of :mod:`app.core.battery.health` (coulomb count against the OCV path for the
  capacity, voltage response to the current steps for the resistance), fed by the EKF of
  Algorithm 1 as :class:`app.core.online.OnlineEstimator` feeds them. The statistical
  standard errors of one flight do not show the model's own bias (a 1-RC circuit read on a
  2-RC pack: :mod:`app.core.battery.health`), so each estimate's doubt is the root sum of
  squares of its standard error and a stated systematic part (``SYSTEMATIC_*_REL``,
  measured on the simulator: ``tests/live/test_pack_ageing.py``). The capacity is fitted
  on the whole flight on the circuit (:func:`fit_circuit`), not read through the filter:
  the in-flight line of :mod:`app.core.battery.health` counts with the profile's capacity
  and took the resistance's growth for capacity (on 108 s flights of a pack ageing 1 % and
  2 % per flight it read 1.25 rising to 1.92 of the nominal while the truth fell to 0.83; the
  circuit fit read 1.30 falling to 1.06 on them, and 1.06 falling to 0.85 on 3-minute ones).
* :func:`combine_flights` gives the pack's current estimate: a weighted least-squares line
  over the cycles (the ageing is close to linear over tens of cycles), evaluated at the last
  cycle, with its doubt from the fit and the systematic part (which averaging does not
  remove: it is the same on every flight).
* :func:`pack_batteries` turns the estimate into the batteries the margin is computed with
  (central, pessimistic, optimistic): never better than the profile's pack.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.core.battery.ekf import UNFITTED_MODEL_ERROR_TIME_S, SocEkf, robust_noise
from app.core.battery.health import DETERMINED_STD, PackHealth
from app.core.battery.initial import UNFITTED_R_I_REL_STD, initial_soc
from app.core.battery.model import BatteryModel
from app.core.battery.ocv import MonotoneOcv

SYSTEMATIC_CAPACITY_REL = 0.08
"""The capacity's systematic doubt (relative, 1 sigma): the 1-RC read of a 2-RC pack (the
simulator's fitted pack reads 3-6 % high on 3-minute flights, :data:`MIN_CHARGE_FRACTION`)."""
SYSTEMATIC_RESISTANCE_REL = 0.07
"""The step resistance's systematic doubt (relative, 1 sigma): the simulator's fitted pack
reads 5-7 % below its true resistance (the steps see R_0 and part of the fast RC pair)."""
MIN_CHARGE_FRACTION = 0.2
"""A flight gives a capacity only if it drew this share of Q_B: on shorter ones the charge
against the OCV path is too short a line (measured on the simulator's fitted 3S pack: a
108 s flight that drew 13 % read the capacity 28 % high, 182 s flights that drew ~23 % read
it 3-6 % high, 252 s flights within 1 %; ``tests/live/test_pack_ageing.py``)."""
BAND_K = 1.96
"""The pack's estimate moves the t_m band by +/- 1.96 sigma (as every other source)."""
MIN_CAPACITY_FRACTION = 0.8
"""Default health threshold: a pack below 80 % of its nominal capacity is flagged."""
MAX_RESISTANCE_RATIO = 1.5
"""Default health threshold: a pack above 1.5 times its model's resistance is flagged."""


@dataclass(frozen=True)
class FlightPackEstimate:
    """One flight's estimate of the pack (absolute: Ah and ohm, R_i of the pack).

    ``*_std_*`` is one sigma, the statistical and the systematic part together. The
    resistance is NaN where the flight did not determine it; the capacity only where there
    was no line to fit (``capacity_determined``: its doubt is below
    :data:`app.core.battery.health.DETERMINED_STD` in this one flight).
    """

    capacity_ah: float
    capacity_std_ah: float
    capacity_determined: bool
    resistance_ohm: float
    resistance_std_ohm: float
    resistance_determined: bool
    n_samples: int


def estimate_flight(
    battery: BatteryModel,
    time_s: ArrayLike,
    current_a: ArrayLike,
    voltage_v: ArrayLike,
    valid: ArrayLike | None = None,
) -> FlightPackEstimate:
    """The pack's capacity and resistance from one flight's battery samples.

    ``battery`` is the model the pack is read through (its profile, or the pack's current
    estimate as flown); the start is the first valid sample (rested, before take-off) read
    through SoC(OCV) (:func:`app.core.battery.initial.initial_soc`), the EKF of Algorithm 1
    follows the SoC and V_d, and :class:`app.core.battery.health.PackHealth` reads the
    capacity (Eq. (21) against the OCV path) and the step resistance.
    """
    t = np.asarray(time_s, dtype=float)
    i = np.asarray(current_a, dtype=float)
    v = np.asarray(voltage_v, dtype=float)
    ok = np.isfinite(t) & np.isfinite(i) & np.isfinite(v) & (v > 0)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        return FlightPackEstimate(
            math.nan, math.nan, False, math.nan, math.nan, False, int(idx.size)
        )
    noise = robust_noise(battery)
    k0 = int(idx[0])
    start = initial_soc(battery, float(v[k0]), float(i[k0]))
    ekf = SocEkf(battery, noise, soc0=start.soc, p0=start.covariance, v_d0=start.v_d_v)
    health = PackHealth(
        battery,
        soc0=start.soc,
        soc0_std=math.sqrt(max(float(start.covariance[0, 0]), 0.0)),
        model_voltage_std_v=max(noise.model_voltage_std_v, noise.voltage_std_v),
        resistance_rel_std=noise.resistance_rel_std or UNFITTED_R_I_REL_STD,
        error_time_s=noise.model_error_time_s or UNFITTED_MODEL_ERROR_TIME_S,
    )
    last_t: float | None = None
    held = float(i[k0])
    for k in idx:
        tk, ik, vk = float(t[k]), float(i[k]), float(v[k])
        dt = 0.0 if last_t is None else max(tk - last_t, 0.0)
        # Eq. (24): the state moves with the current of the previous sample (as online)
        s = ekf.step(ik, vk, dt, input_current_a=held)
        health.update(tk, ik, vk, soc=s.soc, v_d_v=s.v_d_v, v_d_var=float(ekf.covariance[1, 1]))
        last_t, held = tk, ik
    e = health.estimate
    q0, r0 = battery.capacity_ah, battery.ecm.r_i_ohm
    fit = fit_circuit(
        battery, t[idx], i[idx], v[idx], soc0=start.soc,
        soc0_std=math.sqrt(max(float(start.covariance[0, 0]), 0.0)),
    )  # fmt: skip
    if fit is not None:
        cap = q0 * fit.capacity_factor
        cap_std = math.hypot(q0 * fit.capacity_factor_std, SYSTEMATIC_CAPACITY_REL * cap)
        cap_determined = fit.capacity_factor_std <= DETERMINED_STD
    else:
        cap, cap_std, cap_determined = math.nan, math.nan, False
    res = r0 * e.resistance_factor
    res_std = math.hypot(r0 * e.resistance_factor_std, SYSTEMATIC_RESISTANCE_REL * res)
    return FlightPackEstimate(
        # an undetermined capacity (more than DETERMINED_STD of doubt) still counts: the
        # flights together determine it (combine_flights weighs each by its doubt)
        capacity_ah=cap if math.isfinite(cap) and cap > 0 else math.nan,
        capacity_std_ah=cap_std if math.isfinite(cap) and cap > 0 else math.nan,
        capacity_determined=bool(cap_determined),
        resistance_ohm=res if e.resistance_determined else math.nan,
        resistance_std_ohm=res_std if e.resistance_determined else math.nan,
        resistance_determined=bool(e.resistance_determined),
        n_samples=int(idx.size),
    )


@dataclass(frozen=True)
class CircuitFit:
    """The flight's voltage fitted on the battery circuit: ``Q = capacity_factor Q_B`` and
    ``R_i, R_d`` times ``resistance_factor`` (one sigma each), from SoC ``soc0``."""

    capacity_factor: float
    capacity_factor_std: float
    resistance_factor: float
    resistance_factor_std: float
    soc0: float
    rmse_v: float


def fit_circuit(
    battery: BatteryModel,
    time_s: np.ndarray,
    current_a: np.ndarray,
    voltage_v: np.ndarray,
    *,
    soc0: float,
    soc0_std: float,
) -> CircuitFit | None:
    """Capacity and resistance factors from the whole flight on the circuit (Eqs. (20)-(23)).

    After the flight every sample is known, so the capacity is not read sample by sample
    through the filter (whose SoC counts with the profile's capacity): the terminal voltage
    ``V = V_oc(SoC0 - q / (k_Q Q_B)) - k_R (R_i g(SoC) I + V_d)`` (``q`` the charge counted,
    Eq. (21); ``V_d`` the RC pair of Eq. (22) with its time constant kept) is fitted in
    ``(SoC0, k_Q, k_R)`` by least squares, ``SoC0`` held to the rested start by its prior.
    The charge drawn against the OCV path gives ``k_Q``, the voltage's response to the
    current ``k_R``: fitted together, a resistance error is not read as capacity. The
    doubts are the fit's covariance with the residuals' scatter, on the effective number of
    independent residuals (their lag-one autocorrelation, AR(1)). ``None`` if it fails.
    """
    from scipy.optimize import least_squares

    n = time_s.size
    if n < 20:
        return None
    dt = np.diff(time_s, prepend=time_s[0])
    dt = np.clip(dt, 0.0, None)
    held = np.concatenate([[current_a[0]], current_a[:-1]])  # Eq. (24): u[k-1]
    q_ah = np.cumsum(held * dt) / 3600.0
    if q_ah[-1] < MIN_CHARGE_FRACTION * battery.capacity_ah:
        return None
    e = battery.ecm
    tau = e.r_d_ohm * e.c_d_f
    vd_unit = np.empty(n)  # V_d with R_d of the model, exact for a held current
    x = 0.0
    decay = np.exp(-dt / tau)
    drive = e.r_d_ohm * (1.0 - decay) * held
    for k in range(n):
        x = decay[k] * x + drive[k]
        vd_unit[k] = x
    table = np.asarray(MonotoneOcv.from_model(battery.ocv_of_soc).ocv_v)
    grid = np.linspace(0.0, 1.0, table.size)
    q0 = battery.capacity_ah
    sigma_v = 0.01 * battery.cells_series

    def model(p: np.ndarray) -> np.ndarray:
        s0, kq, kr = p
        soc = s0 - q_ah / (kq * q0)
        g = battery.resistance_factor(np.clip(soc, 0.0, 1.0))
        ocv = np.interp(soc, grid, table)
        sag = kr * (e.r_i_ohm * g * current_a + g * vd_unit)
        return np.asarray(ocv - sag, dtype=float)

    prior_std = max(soc0_std, 1e-3)

    def resid(p: np.ndarray) -> np.ndarray:
        return np.concatenate([(model(p) - voltage_v) / sigma_v, [(p[0] - soc0) / prior_std]])

    try:
        with np.errstate(all="ignore"):
            sol = least_squares(
                resid, np.array([soc0, 1.0, 1.0]),
                bounds=([0.0, 0.2, 0.2], [1.2, 3.0, 5.0]), x_scale=[0.05, 0.1, 0.1],
            )  # fmt: skip
    except (ValueError, np.linalg.LinAlgError):
        return None
    r = sol.fun[:-1]
    if not np.all(np.isfinite(r)):
        return None
    j = sol.jac
    try:
        cov = np.linalg.inv(j.T @ j)
    except np.linalg.LinAlgError:
        return None
    chi2 = float(np.sum(r**2)) / max(n - 3, 1)
    rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if n > 3 else 0.0
    rho = min(max(rho, 0.0), 0.999) if math.isfinite(rho) else 0.999
    inflate = max(chi2, 1.0) * (1.0 + rho) / (1.0 - rho)
    cov = cov * inflate
    s0, kq, kr = (float(v) for v in sol.x)
    return CircuitFit(
        capacity_factor=kq,
        capacity_factor_std=math.sqrt(max(cov[1, 1], 0.0)),
        resistance_factor=kr,
        resistance_factor_std=math.sqrt(max(cov[2, 2], 0.0)),
        soc0=s0,
        rmse_v=float(np.sqrt(np.mean((r * sigma_v) ** 2))),
    )


@dataclass(frozen=True)
class TrendEstimate:
    """A quantity's current value from its flights: ``value +/- std`` at ``cycle``."""

    value: float
    std: float
    slope_per_cycle: float
    n_flights: int


def fit_trend(
    cycles: ArrayLike, values: ArrayLike, stds: ArrayLike, *, systematic_rel: float
) -> TrendEstimate | None:
    """Weighted least-squares line over the cycles, evaluated at the last one.

    The per-flight doubts hold a systematic part (``systematic_rel`` of the value) that
    every flight shares: the line is weighted by the doubt without it (its statistical
    part), and the systematic part is added back to the result, not averaged away. With
    fewer than three flights (or one cycle) the weighted mean. The line's doubt is widened
    by the scatter about it when the scatter is larger than the weights allow (reduced
    chi-square above 1). ``None`` without a finite value.
    """
    c = np.asarray(cycles, dtype=float)
    y = np.asarray(values, dtype=float)
    s = np.asarray(stds, dtype=float)
    ok = np.isfinite(c) & np.isfinite(y) & np.isfinite(s) & (s > 0)
    c, y, s = c[ok], y[ok], s[ok]
    if y.size == 0:
        return None
    stat = np.sqrt(np.maximum(s**2 - (systematic_rel * y) ** 2, (0.01 * s) ** 2))
    w = 1.0 / stat**2
    at = float(np.max(c))
    if y.size < 3 or np.ptp(c) == 0:
        mean = float(np.sum(w * y) / np.sum(w))
        var = 1.0 / float(np.sum(w))
        if y.size > 1:
            chi2 = float(np.sum(w * (y - mean) ** 2)) / (y.size - 1)
            var *= max(1.0, chi2)
        slope = 0.0
        value = mean
    else:
        x = c - at
        a = np.column_stack([np.ones_like(x), x])
        cov = np.linalg.inv(a.T @ (w[:, None] * a))
        beta = cov @ (a.T @ (w * y))
        resid = y - a @ beta
        chi2 = float(np.sum(w * resid**2)) / (y.size - 2)
        cov = cov * max(1.0, chi2)
        value, slope = float(beta[0]), float(beta[1])
        var = float(cov[0, 0])
    std = math.sqrt(var + (systematic_rel * value) ** 2)
    return TrendEstimate(value=value, std=std, slope_per_cycle=slope, n_flights=int(y.size))


@dataclass(frozen=True)
class HealthThresholds:
    """A pack is flagged below ``min_capacity_fraction`` of its nominal capacity or above
    ``max_resistance_ratio`` times its battery model's R_i (both at the central estimate)."""

    min_capacity_fraction: float = MIN_CAPACITY_FRACTION
    max_resistance_ratio: float = MAX_RESISTANCE_RATIO


@dataclass(frozen=True)
class PackState:
    """A pack's current estimate (``None``: not determined by any flight yet).

    ``capacity_fraction`` is the capacity over the pack's nominal one, ``resistance_ratio``
    the resistance over its battery model's R_i; ``health_flag`` and ``health_reasons`` say
    whether and why it is below the thresholds.
    """

    nominal_capacity_ah: float
    nominal_resistance_ohm: float
    capacity: TrendEstimate | None
    resistance: TrendEstimate | None
    health_flag: bool
    health_reasons: tuple[str, ...]
    thresholds: HealthThresholds

    @property
    def capacity_fraction(self) -> float | None:
        c = self.capacity
        return None if c is None else c.value / self.nominal_capacity_ah

    @property
    def resistance_ratio(self) -> float | None:
        r = self.resistance
        return None if r is None else r.value / self.nominal_resistance_ohm


def combine_flights(
    cycles: ArrayLike,
    flights: list[FlightPackEstimate],
    *,
    nominal_capacity_ah: float,
    nominal_resistance_ohm: float,
    thresholds: HealthThresholds | None = None,
) -> PackState:
    """The pack's current capacity and resistance over its flights, and its health flag."""
    th = thresholds or HealthThresholds()
    cyc = np.asarray(cycles, dtype=float)
    cap = fit_trend(
        cyc, [f.capacity_ah for f in flights], [f.capacity_std_ah for f in flights],
        systematic_rel=SYSTEMATIC_CAPACITY_REL,
    )  # fmt: skip
    res = fit_trend(
        cyc, [f.resistance_ohm for f in flights], [f.resistance_std_ohm for f in flights],
        systematic_rel=SYSTEMATIC_RESISTANCE_REL,
    )  # fmt: skip
    reasons: list[str] = []
    if cap is not None and cap.value < th.min_capacity_fraction * nominal_capacity_ah:
        reasons.append(
            f"capacity {cap.value:.2f} Ah is {100 * cap.value / nominal_capacity_ah:.0f} % of "
            f"the nominal {nominal_capacity_ah:g} Ah (threshold "
            f"{100 * th.min_capacity_fraction:.0f} %)"
        )
    if res is not None and res.value > th.max_resistance_ratio * nominal_resistance_ohm:
        reasons.append(
            f"resistance {1000 * res.value:.1f} mOhm is {res.value / nominal_resistance_ohm:.2f}"
            f" x the model's {1000 * nominal_resistance_ohm:.1f} mOhm (threshold "
            f"{th.max_resistance_ratio:g} x)"
        )
    return PackState(
        nominal_capacity_ah=float(nominal_capacity_ah),
        nominal_resistance_ohm=float(nominal_resistance_ohm),
        capacity=cap,
        resistance=res,
        health_flag=bool(reasons),
        health_reasons=tuple(reasons),
        thresholds=th,
    )


def scaled_battery(
    battery: BatteryModel, capacity_factor: float, resistance_factor: float
) -> BatteryModel:
    """``battery`` with Q_B (and C_T, Eq. (20)) and R_i, R_d scaled (tau kept)."""
    if capacity_factor == 1.0 and resistance_factor == 1.0:
        return battery
    e = battery.ecm
    ecm = dataclasses.replace(
        e,
        r_i_ohm=e.r_i_ohm * resistance_factor,
        r_d_ohm=e.r_d_ohm * resistance_factor,
        c_d_f=e.c_d_f / resistance_factor,
        c_t_f=e.c_t_f * capacity_factor,
    )
    return dataclasses.replace(battery, capacity_ah=battery.capacity_ah * capacity_factor, ecm=ecm)


@dataclass(frozen=True)
class PackBatteries:
    """The batteries the margin is computed with for a pack: central and the two edges of
    its estimate (``BAND_K`` sigma), each never better than the profile's."""

    central: BatteryModel
    pessimistic: BatteryModel
    optimistic: BatteryModel
    capacity_factor: float
    resistance_factor: float


def pack_batteries(battery: BatteryModel, state: PackState) -> PackBatteries:
    """The profile's ``battery`` as the pack's estimate says it is (module docstring).

    Factors are taken against the profile (its capacity, its R_i): a pack measured better
    than its profile is kept at the profile (the decision is at the pessimistic edge), so
    the central figure is never more optimistic than the nominal profile's.
    """
    q0 = battery.capacity_ah
    r0 = battery.ecm.r_i_ohm

    def factors(k: float) -> tuple[float, float]:
        c, r = 1.0, 1.0
        if state.capacity is not None:
            c = min((state.capacity.value + k * state.capacity.std) / q0, 1.0)
        if state.resistance is not None:
            r = max((state.resistance.value - k * state.resistance.std) / r0, 1.0)
        return max(c, 0.05), r

    c0, r_0 = factors(0.0)
    cp, rp = factors(-BAND_K)
    co, ro = factors(BAND_K)
    return PackBatteries(
        central=scaled_battery(battery, c0, r_0),
        pessimistic=scaled_battery(battery, cp, rp),
        optimistic=scaled_battery(battery, co, ro),
        capacity_factor=c0,
        resistance_factor=r_0,
    )


def widen_band(
    central_s: float, band_s: tuple[float, float], pessimistic_s: float, optimistic_s: float
) -> tuple[float, float]:
    """The t_m band with the pack's estimate as one more independent source: its moves
    (the margin on the pessimistic and on the optimistic battery) added in root sum of
    squares to the band's half-widths (as :func:`app.core.mission.evaluate.circuit_margin_band`
    adds its sources)."""
    down = max(central_s - pessimistic_s, central_s - optimistic_s, 0.0)
    up = max(optimistic_s - central_s, pessimistic_s - central_s, 0.0)
    lo = central_s - math.hypot(central_s - band_s[0], down)
    hi = central_s + math.hypot(band_s[1] - central_s, up)
    return lo, hi
