"""The 1-RC equivalent circuit of Section 3.3.1 and its discrete form, Eqs. (20)-(24).

State ``x = [SoC, V_d]``; current ``I_b`` is positive when the battery discharges.

* Eq. (21): ``SoC(t) = SoC(t0) - (1 / C_T) int I_b dt`` (Coulomb counting).
* Eq. (22): ``dV_d/dt = I_b / C_d - V_d / (R_d C_d)``.
* Eq. (23): ``V_b = V_oc(SoC) - R_i I_b - V_d``.

Discretisation. The paper discretises Eqs. (21)-(22) with Euler's method, Eq. (24):
``A = [[1, 0], [0, 1 - dt / tau]]``, ``B = [-dt / C_T, dt / C_d]`` with ``tau = R_d C_d``.
That is only accurate for ``dt << tau`` and unstable for ``dt > 2 tau``, which lab logs
(60 s samples during rests) and slow telemetry violate. The default here is the exact
zero-order-hold solution of the same equations, ``A_22 = exp(-dt / tau)``,
``B_2 = R_d (1 - exp(-dt / tau))``, which equals Eq. (24) to first order in ``dt / tau``;
``method="euler"`` gives Eq. (24) literally.

Input hold. Over the interval ``(t[k-1], t[k]]`` the current is held constant. The paper
uses the earlier sample, ``u[k-1] = I_b[k-1]`` (``hold="previous"``). Battery cyclers
(the ORNL files) log each sample at the end of the interval it summarises, so the
current of sample ``k`` is the one that flowed before it (``hold="next"``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.battery.model import SECONDS_PER_HOUR, BatteryModel, EcmParameters

FloatArray = NDArray[np.float64]
Hold = Literal["previous", "next"]
Method = Literal["exact", "euler"]

# exp(-600) ~ 1e-261: below this the decay is complete and the log-domain recursion
# stays far from float64 overflow (exp(709)).
_MAX_LOG_DECAY = 600.0
_CHUNK_LOG_DECAY = 500.0


@dataclass(frozen=True, eq=False)
class DiscreteEcm:
    """State-space matrices of Eq. (24) for one sampling interval.

    Attributes
    ----------
    A : ndarray, shape (2, 2)
    B : ndarray, shape (2,)
        ``x[k] = A x[k-1] + B u``, ``x = [SoC, V_d]``, ``u`` the held current in A.
    dt_s : float
    """

    A: FloatArray
    B: FloatArray
    dt_s: float


def _decay_and_gain(
    ecm: EcmParameters, dt_s: FloatArray, method: Method
) -> tuple[FloatArray, FloatArray]:
    """Per-interval ``A_22`` and ``B_2`` (vectorised over ``dt_s``)."""
    if method == "exact":
        a = np.exp(-np.minimum(dt_s / ecm.tau_s, _MAX_LOG_DECAY))
        return a, ecm.r_d_ohm * (1.0 - a)
    if method == "euler":
        return 1.0 - dt_s / ecm.tau_s, dt_s / ecm.c_d_f
    raise ValueError(f"method must be 'exact' or 'euler', got {method!r}")


def discretise(ecm: EcmParameters, dt_s: float, *, method: Method = "exact") -> DiscreteEcm:
    """Discrete 1-RC model for one step of ``dt_s`` seconds, Eq. (24).

    Parameters
    ----------
    ecm : EcmParameters
    dt_s : float
        Sampling interval, >= 0.
    method : {"exact", "euler"}
        ``"exact"``: zero-order-hold solution of Eqs. (21)-(22) (default);
        ``"euler"``: Eq. (24) as printed.

    Returns
    -------
    DiscreteEcm
    """
    if not np.isfinite(dt_s) or dt_s < 0:
        raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
    a, b = _decay_and_gain(ecm, np.asarray(float(dt_s)), method)
    return DiscreteEcm(
        A=np.array([[1.0, 0.0], [0.0, float(a)]]),
        B=np.array([-float(dt_s) / ecm.c_t_f, float(b)]),
        dt_s=float(dt_s),
    )


def linear_recursion(a: ArrayLike, f: ArrayLike, x0: ArrayLike) -> FloatArray:
    """Solve ``x[k] = a[k] x[k-1] + f[k]`` for k >= 1 with ``x[0] = x0``, vectorised.

    Along the last axis; the rows of 2-D inputs are independent recursions, ``x0`` one per
    row (the margins' instances). Uses ``scipy.signal.lfilter`` when ``a`` is constant.
    Otherwise, for positive ``a`` (the exact discretisation), it works in the log domain:
    ``x[k] = e^{l_k} (x[s-1] + sum_{j=s..k} f_j e^{-l_j})`` with ``l_k = sum log a``
    over a chunk that starts at ``s``; chunks end before the accumulated decay of the
    fastest-decaying row exceeds ``e^-500`` so nothing overflows, and the state is carried
    between chunks. Negative ``a`` (Euler with ``dt > tau``, an unstable discretisation)
    falls back to a loop over k.

    Parameters
    ----------
    a, f : array_like, shape (N,) or (K, N)
        ``a[..., 0]`` and ``f[..., 0]`` are ignored.
    x0 : float or array_like, shape (K,)

    Returns
    -------
    ndarray, the shape of ``a``
    """
    av = np.asarray(a, dtype=float)
    fv = np.asarray(f, dtype=float)
    lead, n = av.shape[:-1], av.shape[-1]
    x = np.empty(av.shape)
    if n == 0:
        return x
    start_x = np.broadcast_to(np.asarray(x0, dtype=float), lead)
    x[..., 0] = start_x
    if n == 1:
        return x
    a1, f1 = av[..., 1:], fv[..., 1:]
    if np.all(a1 == a1.flat[0]):
        # imported here: scipy.signal pulls in 530 modules (stats, optimize, sparse), about
        # 80 % of `flightmargin evaluate`'s start-up, for this one call
        from scipy.signal import lfilter

        c = float(a1.flat[0])
        out, _ = lfilter([1.0], [1.0, -c], f1, axis=-1, zi=(c * start_x)[..., None])
        x[..., 1:] = out
        return x
    if np.any(a1 <= 0):
        for k in range(1, n):  # recursive by nature; only reached for unstable Euler steps
            x[..., k] = av[..., k] * x[..., k - 1] + fv[..., k]
        return x
    decay = -np.log(a1)
    g = np.cumsum(decay, axis=-1)  # each row's total decay up to each sample
    # no row decays faster over any span than the per-sample maximum summed over it
    g_max = np.cumsum(decay.reshape(-1, n - 1).max(axis=0))
    start, prev = 0, np.array(start_x, dtype=float)
    while start < n - 1:
        base_max = g_max[start - 1] if start > 0 else 0.0
        stop = int(np.searchsorted(g_max, base_max + _CHUNK_LOG_DECAY, side="right"))
        stop = max(stop, start + 1)
        base = g[..., start - 1 : start] if start > 0 else np.zeros((*lead, 1))
        lk = -(g[..., start:stop] - base)
        seg = np.exp(lk) * (prev[..., None] + np.cumsum(f1[..., start:stop] * np.exp(-lk), axis=-1))
        x[..., 1 + start : 1 + stop] = seg
        prev = seg[..., -1]
        start = stop
    return x


def _intervals(
    time_s: ArrayLike, current_a: ArrayLike, hold: Hold
) -> tuple[FloatArray, FloatArray, FloatArray]:
    t = np.asarray(time_s, dtype=float).ravel()
    i = np.asarray(current_a, dtype=float).ravel()
    if t.shape != i.shape:
        raise ValueError(f"time_s has {t.size} samples but current_a has {i.size}")
    if t.size == 0:
        raise ValueError("empty time series")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(i))):
        raise ValueError("time_s and current_a must be finite")
    dt = np.diff(t)
    if np.any(dt < 0):
        k = int(np.flatnonzero(dt < 0)[0]) + 1
        raise ValueError(f"time_s decreases at sample {k} ({t[k - 1]} -> {t[k]})")
    if hold == "previous":
        u = i[:-1]
    elif hold == "next":
        u = i[1:]
    else:
        raise ValueError(f"hold must be 'previous' or 'next', got {hold!r}")
    return t, dt, u


def coulomb_count(
    time_s: ArrayLike,
    current_a: ArrayLike,
    soc0: float,
    capacity_ah: float,
    *,
    hold: Hold = "previous",
) -> FloatArray:
    """State of charge by Coulomb counting, Eq. (21).

    ``SoC[k] = SoC0 - (1 / C_T) sum_{j<=k} u_j dt_j`` with ``C_T = 3600 capacity_ah``
    (Eq. (20); pass ``Q_B * eta`` as ``capacity_ah`` to include the efficiency).
    Exact for a current that is constant over each interval.

    Parameters
    ----------
    time_s, current_a : array_like, shape (N,)
        Discharge current positive.
    soc0 : float
        SoC at ``time_s[0]``.
    capacity_ah : float
    hold : {"previous", "next"}
        Which sample's current flows over each interval (module docstring).

    Returns
    -------
    ndarray, shape (N,)
        Not clipped: values outside [0, 1] mean the capacity or ``soc0`` is wrong.
    """
    if not capacity_ah > 0:
        raise ValueError(f"capacity_ah must be positive, got {capacity_ah!r}")
    _, dt, u = _intervals(time_s, current_a, hold)
    soc = np.empty(dt.size + 1)
    soc[0] = soc0
    soc[1:] = soc0 - np.cumsum(u * dt) / (SECONDS_PER_HOUR * capacity_ah)
    return soc


@dataclass(frozen=True, eq=False)
class EcmTrace:
    """Result of :func:`simulate_ecm`.

    Attributes
    ----------
    soc : ndarray, shape (N,)
    v_d_v : ndarray, shape (N,)
        Voltage on the R_d C_d pair.
    voltage_v : ndarray, shape (N,)
        Terminal voltage, Eq. (23).
    """

    soc: FloatArray
    v_d_v: FloatArray
    voltage_v: FloatArray


def simulate_ecm_parameters(
    ecm: EcmParameters,
    ocv_of_soc: Callable[[FloatArray], ArrayLike],
    time_s: ArrayLike,
    current_a: ArrayLike,
    soc0: float,
    v_d0: float = 0.0,
    *,
    hold: Hold = "previous",
    method: Method = "exact",
    resistance_scale: Callable[[FloatArray], ArrayLike] | None = None,
) -> EcmTrace:
    """:func:`simulate_ecm` for bare parameters and any callable ``ocv_of_soc``.

    Used by the identification, which evaluates trial parameters and an interpolated
    OCV curve before a :class:`BatteryModel` exists. ``resistance_scale(soc)``, when given,
    multiplies R_i and R_d (:class:`app.core.battery.model.ResistanceScale`): R_d at the SoC
    an interval starts from, R_i at each sample's.
    """
    t, dt, u = _intervals(time_s, current_a, hold)
    i = np.asarray(current_a, dtype=float).ravel()
    soc = np.empty(t.size)
    soc[0] = soc0
    soc[1:] = soc0 - np.cumsum(u * dt) / ecm.c_t_f  # Eq. (21)
    g = np.ones(t.size) if resistance_scale is None else np.asarray(resistance_scale(soc), float)
    a, b = _decay_and_gain(ecm, dt, method)
    f = np.concatenate([[0.0], b * u * g[:-1]])
    v_d = linear_recursion(np.concatenate([[1.0], a]), f, v_d0)  # Eq. (22) discretised
    ocv = np.asarray(ocv_of_soc(soc), dtype=float)
    voltage = ocv - ecm.r_i_ohm * g * i - v_d  # Eq. (23)
    return EcmTrace(soc=soc, v_d_v=v_d, voltage_v=voltage)


def simulate_ecm(
    battery: BatteryModel,
    time_s: ArrayLike,
    current_a: ArrayLike,
    soc0: float,
    v_d0: float = 0.0,
    *,
    hold: Hold = "previous",
    method: Method = "exact",
) -> EcmTrace:
    """Simulate the 1-RC battery, Eqs. (21)-(24), vectorised.

    SoC is a cumulative sum (Eq. (21)); ``V_d`` the linear recursion of the discretised
    Eq. (22) (:func:`linear_recursion`); the terminal voltage is Eq. (23) with the fuzzy
    ``battery.ocv_of_soc`` and the current of the same sample in the ``R_i`` drop.

    Parameters
    ----------
    battery : BatteryModel
    time_s, current_a : array_like, shape (N,)
        Non-decreasing times (irregular sampling is fine); discharge current positive.
    soc0, v_d0 : float
        State at ``time_s[0]``.
    hold : {"previous", "next"}
        ``"previous"`` is Eq. (24)'s ``u[k-1] = I_b[k-1]``; ``"next"`` suits logs that
        record each sample at the end of its interval.
    method : {"exact", "euler"}
        Discretisation of Eq. (22), see :func:`discretise`.

    Returns
    -------
    EcmTrace
    """
    return simulate_ecm_parameters(
        battery.ecm, battery.ocv_of_soc, time_s, current_a, soc0, v_d0, hold=hold,
        method=method, resistance_scale=battery.resistance_scale,
    )  # fmt: skip
