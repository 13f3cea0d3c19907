"""Flight-time margin, Section 3.4: RLS on (delta_T, V_b), Eq. (33), then Eqs. (34)-(39).

The thrust command delta_T rises as the battery voltage sags (Eqs. (31)-(32)). A
recursive least-squares fit of ``V_b = alpha_1 delta_T + alpha_2`` (Eq. (33)) tells
at which terminal voltage the command will reach its admissible maximum; that voltage
bounds the usable charge (Eqs. (34)-(36)), and the energy left beyond the mission,
turned into time at the mean power, is the margin (Eqs. (37)-(39)).

ERRATA 8: Eq. (35) takes P_m / V_b,min as the worst-case current and Eq. (39) treats
energy as linear in SoC through E_T = Q_B V_nom (Eq. (38)). Both are implemented as
written.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.battery.ecm import linear_recursion
from app.core.battery.model import BatteryModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class RlsResult:
    """Result of :func:`rls_fit`.

    Attributes
    ----------
    theta : ndarray, shape (n,)
        Final estimate, ``[alpha_1, alpha_2]`` for Eq. (33).
    covariance : ndarray, shape (n, n)
    history : ndarray, shape (N, n)
        Estimate after each sample.
    """

    theta: FloatArray
    covariance: FloatArray
    history: FloatArray


class RecursiveLeastSquares:
    """Exponentially weighted RLS for ``y = phi . theta`` (used for Eq. (33)).

    Minimises ``sum_k lambda^(N-k) (y_k - phi_k . theta)^2``: with forgetting factor
    ``lambda < 1`` old samples fade with a memory of about ``1 / (1 - lambda)`` samples,
    so the fit follows the slow drift of V_b(delta_T) during a flight.

    Parameters
    ----------
    n_params : int
    forgetting : float in (0, 1]
    initial_covariance : float
        ``P_0 = initial_covariance * I``: large means a weak prior.
    initial_theta : array_like, shape (n_params,), optional
    """

    def __init__(
        self,
        n_params: int = 2,
        *,
        forgetting: float = 0.999,
        initial_covariance: float = 1e4,
        initial_theta: ArrayLike | None = None,
    ) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting factor must be in (0, 1], got {forgetting}")
        self.forgetting = forgetting
        self.theta = (
            np.zeros(n_params)
            if initial_theta is None
            else np.asarray(initial_theta, dtype=float).copy()
        )
        self.covariance = np.eye(n_params) * initial_covariance
        self.n_updates = 0
        self.residual_variance = 0.0

    def update(self, phi: ArrayLike, y: float, *, forgetting: float | None = None) -> FloatArray:
        """One RLS step with regressor ``phi`` and measurement ``y``; returns theta.

        ``forgetting`` overrides the factor for this step (samples at an uneven rate
        forget by the time elapsed, not by their count).
        """
        lam = self.forgetting if forgetting is None else float(forgetting)
        if not 0.0 < lam <= 1.0:
            raise ValueError(f"forgetting factor must be in (0, 1], got {lam}")
        p = np.asarray(phi, dtype=float)
        pp = self.covariance @ p
        denom = lam + p @ pp
        gain = pp / denom
        error = y - p @ self.theta
        self.theta = self.theta + gain * error
        # Weighted variance of the a-posteriori errors (the a-priori ones of the first,
        # prior-dominated updates are huge), with the RLS's memory once it is full.
        posterior = error * lam / denom
        memory = 1.0 / (1.0 - lam) if lam < 1.0 else np.inf
        w = 1.0 / (self.n_updates + 1) if self.n_updates + 1 < memory else 1.0 - lam
        self.residual_variance += w * (posterior * posterior - self.residual_variance)
        cov = (self.covariance - np.outer(gain, pp)) / lam
        self.covariance = 0.5 * (cov + cov.T)  # keep it symmetric against round-off
        self.n_updates += 1
        return self.theta


def rls_prediction_std(rls: RecursiveLeastSquares, phi: ArrayLike) -> float:
    """Standard error of ``phi . theta``: ``sqrt(phi^T P phi * s^2)``.

    ``P`` is the RLS covariance (the inverse of the weighted information matrix) and
    ``s^2`` the weighted variance of the a-posteriori errors, so ``P s^2`` estimates the
    covariance of theta. Used to decide when Eq. (33) is determined well enough to be
    extrapolated to delta_T,max.
    """
    p = np.asarray(phi, dtype=float)
    return float(np.sqrt(max(p @ rls.covariance @ p, 0.0) * rls.residual_variance))


def rls_fit(
    phi: ArrayLike,
    y: ArrayLike,
    *,
    forgetting: float = 0.999,
    initial_covariance: float = 1e4,
) -> RlsResult:
    """Run :class:`RecursiveLeastSquares` over a batch, keeping the estimate history.

    Parameters
    ----------
    phi : array_like, shape (N, n)
        Regressors; for Eq. (33) the rows are ``[delta_T, 1]``.
    y : array_like, shape (N,)
        Measurements; for Eq. (33) the battery voltage V_b in V.
    """
    regressors = np.atleast_2d(np.asarray(phi, dtype=float))
    ys = np.asarray(y, dtype=float).ravel()
    rls = RecursiveLeastSquares(
        regressors.shape[1], forgetting=forgetting, initial_covariance=initial_covariance
    )
    history = np.empty_like(regressors)
    for k in range(ys.size):  # recursive by definition: each step needs the last
        history[k] = rls.update(regressors[k], float(ys[k]))
    return RlsResult(theta=rls.theta.copy(), covariance=rls.covariance.copy(), history=history)


@dataclass(frozen=True)
class MarginSettings:
    """The operator's limits of Section 3.4.

    Attributes
    ----------
    delta_t_max : maximum admissible mean thrust command, 0..1 (paper: 0.78).
    v_b_s_v : minimum voltage at which the battery may be operated, V_b,s (paper: 9.6 V).
    soc_s : minimum SoC the operator accepts, SoC_s (paper: 0.10).
    """

    delta_t_max: float = 0.78
    v_b_s_v: float = 9.6
    soc_s: float = 0.10

    def __post_init__(self) -> None:
        if not 0.0 < self.delta_t_max <= 1.0:
            raise ValueError(f"delta_t_max must be in (0, 1], got {self.delta_t_max}")
        if not self.v_b_s_v > 0:
            raise ValueError(f"v_b_s_v must be positive, got {self.v_b_s_v}")
        if not 0.0 <= self.soc_s < 1.0:
            raise ValueError(f"soc_s must be in [0, 1), got {self.soc_s}")


@dataclass(frozen=True, eq=False)
class MarginResult:
    """Eqs. (34)-(39). Array-valued when the inputs were arrays (one entry per instant).

    Attributes
    ----------
    v_b_delta_v : V_b,delta(delta_T,max) from Eq. (33); NaN when no fit is available.
    v_b_min_v : V_b,min, Eq. (34).
    v_oc_min_v : V_oc,min, Eq. (35).
    soc_min : SoC_min, Eq. (36).
    soc_final : SoC_f expected at mission end, Eq. (37).
    energy_total_j : E_T, Eq. (38).
    feasible : SoC_f >= SoC_min.
    flight_time_margin_s : t_m, Eq. (39); negative when infeasible (the time missing).
    """

    v_b_delta_v: FloatArray
    v_b_min_v: FloatArray
    v_oc_min_v: FloatArray
    soc_min: FloatArray
    soc_final: FloatArray
    energy_total_j: float
    feasible: NDArray[np.bool_]
    flight_time_margin_s: FloatArray


def flight_time_margin(
    *,
    battery: BatteryModel,
    settings: MarginSettings,
    soc0: ArrayLike,
    energy_required_j: ArrayLike,
    mean_power_w: ArrayLike,
    alpha: ArrayLike | None = None,
) -> MarginResult:
    """Minimum admissible SoC, SoC at mission end and flight-time margin, Eqs. (34)-(39).

    Parameters
    ----------
    battery : BatteryModel
        Supplies R_i, R_d, SoC(V_oc) and E_T.
    settings : MarginSettings
        delta_T,max, V_b,s and SoC_s.
    soc0 : array_like
        SoC now (SoC_0 of Eq. (37)).
    energy_required_j : array_like
        E_R still needed, Eq. (17); 0 for a manual flight.
    mean_power_w : array_like
        P_m, the average power, in W (> 0).
    alpha : array_like, shape (2,) or (N, 2), optional
        ``[alpha_1, alpha_2]`` of Eq. (33). Without it V_b,min = V_b,s.

    Notes
    -----
    * Eq. (34): ``V_b,min = max(V_b,s, alpha_1 delta_T,max + alpha_2)``.
    * Eq. (35): ``V_oc,min = V_b,min + P_m / V_b,min (R_i + R_d)``.
    * Eq. (36): ``SoC_min = max(SoC_s, SoC(V_oc,min))``.
    * Eq. (37): ``SoC_f = SoC_0 - E_R / E_T``; Eq. (38): ``E_T = Q_B V_nom``.
    * Eq. (39): ``t_m = (SoC_f - SoC_min) E_T / P_m``; the paper defines it for feasible
      missions only, here it is also returned when negative, as the time that is missing.
    """
    p_m = np.asarray(mean_power_w, dtype=float)
    if np.any(~(p_m > 0)):
        raise ValueError("mean power P_m must be positive")
    s = settings
    soc_now = np.asarray(soc0, dtype=float)
    e_r = np.asarray(energy_required_j, dtype=float)
    if alpha is None:
        v_b_delta = np.full(p_m.shape, np.nan)
    else:
        a = np.asarray(alpha, dtype=float)
        if a.shape[-1:] != (2,):
            raise ValueError(f"alpha must have shape (2,) or (N, 2), got {a.shape}")
        v_b_delta = a[..., 0] * s.delta_t_max + a[..., 1]  # Eq. (33) at delta_T,max
    # Every output has the shape of all inputs broadcast together: one alpha (a profile's
    # prior, shape (2,)) with a band of three powers gives three V_b,min, not one 0-d value.
    shape = np.broadcast_shapes(p_m.shape, soc_now.shape, e_r.shape, np.shape(v_b_delta))
    p_m, soc_now, e_r, v_b_delta = (
        np.broadcast_to(x, shape) for x in (p_m, soc_now, e_r, np.asarray(v_b_delta))
    )
    v_b_min = np.fmax(s.v_b_s_v, v_b_delta)  # Eq. (34); fmax ignores a NaN fit
    r = battery.ecm.r_i_ohm + battery.ecm.r_d_ohm
    v_oc_min = v_b_min + p_m / v_b_min * r  # Eq. (35)
    soc_min = np.maximum(s.soc_s, battery.soc_of_ocv(v_oc_min))  # Eq. (36)
    e_t = battery.energy_total_j  # Eq. (38)
    soc_f = soc_now - e_r / e_t
    t_m = (soc_f - soc_min) * e_t / p_m  # Eq. (39)
    return MarginResult(
        v_b_delta_v=np.array(v_b_delta, dtype=float),
        v_b_min_v=np.array(v_b_min, dtype=float),
        v_oc_min_v=np.array(v_oc_min, dtype=float),
        soc_min=np.array(soc_min, dtype=float),
        soc_final=np.array(soc_f, dtype=float),
        energy_total_j=float(e_t),
        feasible=np.array(soc_f >= soc_min),
        flight_time_margin_s=np.array(t_m, dtype=float),
    )


OCV_TABLE_POINTS = 4001
"""SoC points of the OCV table used when a discharge has more points than twice this."""

CIRCUIT_GRID_POINTS = 400
"""SoC grid points of a circuit discharge (:func:`hover_time_to_limit_s`). With the limit
placed inside its step, 400 points give the time within 1e-4 of a 20 001-point grid
(``tests/core/test_margin.py``), and a live estimate stays cheap."""


_OCV_TABLES: weakref.WeakKeyDictionary[Any, FloatArray] = weakref.WeakKeyDictionary()


def _ocv_on_grid(battery: BatteryModel, soc: FloatArray) -> FloatArray:
    """V_oc(SoC) on a grid of SoCs, through a table of the fuzzy OCV model.

    The model is evaluated once per battery model on OCV_TABLE_POINTS SoCs over [0, 1]
    (kept while the model lives) and interpolated linearly, a step of 1/4000 of SoC: the
    circuit margins are then a few array operations per estimate, not thousands of fuzzy
    evaluations. SoCs outside [0, 1] (a filter reading an unknown pack) use the model.
    """
    model = battery.ocv_of_soc
    if soc.size and (float(soc.min()) < 0.0 or float(soc.max()) > 1.0):
        return np.asarray(model(soc.ravel()), dtype=float).reshape(soc.shape)
    table = _OCV_TABLES.get(model)
    if table is None:
        table = np.asarray(model(np.linspace(0.0, 1.0, OCV_TABLE_POINTS)), dtype=float)
        _OCV_TABLES[model] = table
    grid = np.linspace(0.0, 1.0, OCV_TABLE_POINTS)
    return np.interp(soc, grid, table)


def _discharge_time_curve(
    battery: BatteryModel,
    settings: MarginSettings,
    soc_start: FloatArray,
    power_w: FloatArray,
    v_b_min_v: FloatArray,
    n_grid: int,
    v_d0_v: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """SoC grid, cumulative time and V_d of a constant-power discharge on the 1-RC circuit.

    Rows are instances (1-D inputs of one length K), columns the SoC grid from
    ``soc_start`` down to SoC_s (G = ``n_grid`` points). At each SoC the current solves
    ``P = (V_oc(SoC) - V_d - I R_i) I`` (Eq. (23)); the discharge is alive while the
    terminal voltage stays at or above ``V_b,min`` (Eq. (34)) and ``dt = C_T / I dSoC``
    (Eq. (20)). After the first failure the time stays constant.

    V_d follows Eq. (22) in time, from ``v_d0_v`` (0: a rested pack): over a grid step of
    ``dt`` it moves toward ``I R_d`` by ``1 - exp(-dt / (R_d C_d))``. Holding it at that
    steady state from the start, as the circuit margin did first, sags a pack that has
    just left its rest by the whole ``I R_d`` at once: on packs whose slow polarisation
    takes minutes, a margin ending at V_b,s came out 20-25 % short. The current and V_d
    depend on each other; two passes (the current of the previous V_d, then V_d of that
    current) settle them to well within the grid's own error. With a
    :class:`app.core.battery.model.ResistanceScale`, R_i and R_d are those of each SoC.

    Returns ``(soc, t_cum, v_d)``, each (K, G), ``t_cum[:, 0] = 0``.
    """
    if np.any(~(power_w > 0)):
        raise ValueError("power must be positive")
    ecm = battery.ecm
    lo = settings.soc_s
    frac = np.linspace(1.0, 0.0, n_grid)  # from soc_start down to SoC_s
    span = np.maximum(soc_start - lo, 0.0)
    soc = lo + span[:, None] * frac[None, :]  # (K, G), decreasing along axis 1
    voc = _ocv_on_grid(battery, soc)
    scale = battery.resistance_factor(soc)
    r_i, r_d = ecm.r_i_ohm * scale, ecm.r_d_ohm * scale
    p = power_w[:, None]
    d_soc = span[:, None] / (n_grid - 1)
    v_d0 = np.zeros(soc.shape[0]) if v_d0_v is None else np.asarray(v_d0_v, dtype=float)

    def current_for(emf: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The current of ``P = (emf - I r) I`` (the smaller root) and the discriminant."""
        disc = emf * emf - 4.0 * r * p
        return (emf - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * r), disc

    current, _ = current_for(voc, r_i + r_d)  # the steady state's (V_d = I R_d) to start
    for _ in range(2):
        # (the current is finite everywhere: past the circuit's peak power it is the peak's)
        i_mid = np.maximum(0.5 * (current[:, 1:] + current[:, :-1]), 1e-12)
        decay = np.exp(-ecm.c_t_f * d_soc / (i_mid * ecm.tau_s))  # over dt = C_T dSoC / I
        i_r = current * r_d
        first = np.zeros((soc.shape[0], 1))
        gain = np.concatenate([first, (1.0 - decay) * 0.5 * (i_r[:, 1:] + i_r[:, :-1])], axis=1)
        v_d = linear_recursion(np.concatenate([first + 1.0, decay], axis=1), gain, v_d0)
        current, disc = current_for(voc - v_d, r_i)
    headroom = voc - v_d - current * r_i - v_b_min_v[:, None]  # terminal voltage above V_b,min
    ok = (disc > 0) & (headroom >= 0)
    alive = np.logical_and.accumulate(ok, axis=1)  # the first failure ends the flight
    rate = np.where(alive, ecm.c_t_f / np.where(current > 0, current, np.inf), 0.0)
    both = alive[:, 1:] & alive[:, :-1]
    step = np.where(both, 0.5 * (rate[:, 1:] + rate[:, :-1]), 0.0) * d_soc
    # The limit falls between the last alive grid point and the first dead one: add the
    # part of that step flown before the terminal voltage reaches V_b,min (linear in the
    # headroom; beyond the power the circuit can give, the headroom at its peak,
    # (V_oc - V_d) / 2), so that a coarse grid places the end within a small part of one step.
    n_alive = alive.sum(axis=1)
    cut = (n_alive > 0) & (n_alive < n_grid)
    if np.any(cut):
        rows = np.flatnonzero(cut)
        j = n_alive[rows]  # the first dead point
        h0 = headroom[rows, j - 1]
        peak = 0.5 * (voc[rows, j] - v_d[rows, j]) - v_b_min_v[rows]
        h1 = np.where(disc[rows, j] > 0, headroom[rows, j], peak)
        frac_cut = np.clip(h0 / np.where(h0 > h1, h0 - h1, np.inf), 0.0, 1.0)
        step[rows, j - 1] = rate[rows, j - 1] * frac_cut * d_soc[rows, 0]
    t_cum = np.concatenate([np.zeros((soc.shape[0], 1)), np.cumsum(step, axis=1)], axis=1)
    return soc, t_cum, v_d


def hover_time_to_limit_s(
    *,
    battery: BatteryModel,
    settings: MarginSettings,
    soc_start: ArrayLike,
    power_w: ArrayLike,
    v_b_min_v: ArrayLike,
    v_d0_v: ArrayLike = 0.0,
    n_grid: int = CIRCUIT_GRID_POINTS,
) -> FloatArray:
    """Time to draw ``power_w`` from ``soc_start`` until a limit, from the circuit itself.

    Beyond the paper (ERRATA 8 asks how far Eqs. (35)-(39) are from a direct
    simulation): instead of ``E_T = Q_B V_nom`` (Eq. (38)) and the current
    ``P_m / V_b,min`` (Eq. (35)), the 1-RC circuit (Eqs. (21)-(23)) is discharged at
    constant power, its V_d starting from ``v_d0_v`` (0: rested) and building up over
    ``R_d C_d``. At each SoC the current solves
    ``P = (V_oc(SoC) - V_d - I R_i) I``; the flight goes on while the terminal voltage
    stays at or above ``V_b,min`` (Eq. (34)) and SoC above SoC_s, and the time is
    ``int C_T / I dSoC``. The power should be the power of what is flown in the margin
    (hover, for an extra-hover figure).

    Parameters
    ----------
    soc_start, power_w, v_b_min_v, v_d0_v : array_like, broadcastable
    n_grid : int
        SoC grid points per instance.

    Returns
    -------
    ndarray
        Seconds (0 when already at a limit), shape of the broadcast inputs.
    """
    soc0, p, vmin, vd0 = np.broadcast_arrays(
        np.asarray(soc_start, dtype=float),
        np.asarray(power_w, dtype=float),
        np.asarray(v_b_min_v, dtype=float),
        np.asarray(v_d0_v, dtype=float),
    )
    shape = soc0.shape
    _, t_cum, _ = _discharge_time_curve(
        battery, settings, soc0.ravel(), p.ravel(), vmin.ravel(), n_grid, vd0.ravel()
    )
    t = np.where(soc0.ravel() > settings.soc_s, t_cum[:, -1], 0.0)
    return t.reshape(shape)


@dataclass(frozen=True, eq=False)
class CircuitMarginResult:
    """:func:`circuit_flight_time_margin`; arrays of the broadcast inputs' shape.

    Attributes
    ----------
    soc_final : SoC at mission end, E_R drawn through the circuit at P_m (Eq. (37)'s role).
    energy_available_j : energy the circuit delivers at P_m from SoC_0 to the first limit
        (V_b,min of Eq. (34), SoC_s): Eq. (38)'s E_T (SoC_0 - SoC_min) without the linear
        energy and Eq. (35)'s current.
    feasible : ``E_R <= energy_available_j``: the mission ends within the limits.
    v_d_final_v : V_d (Eq. (22)) the mission leaves at ``soc_final``, from which the hover
        starts; the start's ``v_d0_v`` when E_R <= 0.
    hover_time_s : hover at P_hover from ``soc_final`` to the first limit; 0 if infeasible.
    flight_time_margin_s : t_m (Eq. (39)'s role): ``hover_time_s`` when feasible, else
        ``-(E_R - energy_available_j) / P_m``, the flight time missing (negative).
    """

    soc_final: FloatArray
    energy_available_j: FloatArray
    feasible: NDArray[np.bool_]
    v_d_final_v: FloatArray
    hover_time_s: FloatArray
    flight_time_margin_s: FloatArray


def circuit_flight_time_margin(
    *,
    battery: BatteryModel,
    settings: MarginSettings,
    soc0: ArrayLike,
    energy_required_j: ArrayLike,
    mean_power_w: ArrayLike,
    hover_power_w: ArrayLike,
    v_b_min_v: ArrayLike,
    v_d0_v: ArrayLike = 0.0,
    n_grid: int = CIRCUIT_GRID_POINTS,
) -> CircuitMarginResult:
    """The flight-time margin of Eqs. (37)-(39) with the battery flown on its circuit.

    Beyond the paper (ERRATA 8). Eq. (37) turns the mission's energy into SoC at the
    nominal voltage (``E_T = Q_B V_nom``, Eq. (38)) and Eq. (39) the energy left into time
    at the mission's mean power with the limit of Eq. (35) at the current ``P_m / V_b,min``.
    Energy per unit SoC is ``C_T V_b`` (Eq. (20)), and ``V_b`` falls below V_nom as the pack
    empties and under load (``R_i + R_d``), so Eqs. (37)-(39) are optimistic, most of all
    from a partly charged pack; and the margin is flown as a hover, not at P_m. Here:

    1. the mission: the 1-RC circuit (Eqs. (21)-(23), V_d from ``v_d0_v``: 0 for a rested
       pack, the filter's V_d in flight) is
       discharged at the mission's mean power P_m from SoC_0; the cumulative energy
       ``int C_T V_b dSoC`` down to the first limit (terminal voltage V_b,min of Eq. (34),
       SoC_s) is ``energy_available_j``, and SoC_f is where it equals E_R (Eq. (17));
    2. the margin: a hover at ``hover_power_w`` from SoC_f, and the V_d the mission left
       there, on the same circuit until the first limit (:func:`hover_time_to_limit_s`).

    Parameters
    ----------
    soc0, energy_required_j, mean_power_w, hover_power_w, v_b_min_v, v_d0_v : array_like
        Broadcastable; powers in W (> 0), energy in J, V_b,min and V_d in V (Eq. (34)).
    n_grid : int
        SoC grid points per instance and discharge.
    """
    arrays = np.broadcast_arrays(
        *(np.asarray(x, dtype=float)
          for x in (soc0, energy_required_j, mean_power_w, hover_power_w, v_b_min_v, v_d0_v))
    )  # fmt: skip
    shape = arrays[0].shape
    s0, e_r, p_m, p_h, vmin, vd0 = (a.ravel() for a in arrays)
    soc, t_cum, v_d = _discharge_time_curve(battery, settings, s0, p_m, vmin, n_grid, vd0)
    e_cum = p_m[:, None] * t_cum  # delivered energy, J, non-decreasing along the grid
    e_avail = np.where(s0 > settings.soc_s, e_cum[:, -1], 0.0)
    feasible = e_r <= e_avail
    # SoC where the delivered energy reaches E_R: linear interpolation between grid points.
    rows = np.arange(s0.size)
    j = np.clip(np.sum(e_cum < e_r[:, None], axis=1), 1, n_grid - 1)
    e_a, e_b = e_cum[rows, j - 1], e_cum[rows, j]
    w = np.clip((e_r - e_a) / np.where(e_b > e_a, e_b - e_a, np.inf), 0.0, 1.0)
    soc_in = soc[rows, j - 1] + w * (soc[rows, j] - soc[rows, j - 1])
    soc_in = np.where(e_r <= 0, s0, soc_in)
    v_d_end = np.where(e_r <= 0, vd0, v_d[rows, j - 1] + w * (v_d[rows, j] - v_d[rows, j - 1]))
    # Beyond the limit the SoC is only indicative: the energy missing at E_T's rate.
    alive_end = soc[rows, np.sum(e_cum < e_avail[:, None], axis=1).clip(0, n_grid - 1)]
    soc_out = alive_end - (e_r - e_avail) / battery.energy_total_j
    soc_f = np.where(feasible, soc_in, soc_out)
    hover = np.where(
        feasible & (soc_f > settings.soc_s),
        hover_time_to_limit_s(
            battery=battery,
            settings=settings,
            soc_start=np.where(feasible, soc_f, settings.soc_s),
            power_w=p_h,
            v_b_min_v=vmin,
            v_d0_v=v_d_end,
            n_grid=n_grid,
        ),
        0.0,
    )
    t_m = np.where(feasible, hover, -(e_r - e_avail) / p_m)
    return CircuitMarginResult(
        soc_final=soc_f.reshape(shape),
        energy_available_j=e_avail.reshape(shape),
        feasible=feasible.reshape(shape),
        v_d_final_v=v_d_end.reshape(shape),
        hover_time_s=hover.reshape(shape),
        flight_time_margin_s=t_m.reshape(shape),
    )
