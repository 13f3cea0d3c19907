"""The paper's Tables 5 and 6 and its ECM typed in, and hand evaluations that use no app code.

Figures from /work/shared/reference/paper-hexarotor.json (the paper's Section 4), so that a
test comparing the app with these functions compares it with the paper, not with itself.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

# Table 5, subsystem 1: inputs (v_v, v_h).
C1 = np.array([[0.0069, 4.0424], [-0.0022, 1.2231]])
M1 = 1.4628
THETA1 = np.array([[-19.011, -3.5064, 262.2819], [-17.4258, -1.5127, 258.4393]])
# Table 6, subsystem 2: inputs (v_v, v_h, e_p).
C2 = np.array([[-0.0014, 2.0883, -12.6536], [-0.0072, 1.4581, 50.9937]])
M2 = 1.0338
THETA2 = np.array([[-15.6601, -3.4644, 0.9661, 260.9404], [-16.694, -3.3685, 0.684, 277.0185]])
# ECM of Section 4.1 and the battery of Table 1.
R_I_OHM, R_D_OHM, C_D_F, C_T_F = 0.0416, 0.0096, 1016.0, 14400.0
E_T_J = 4.0 * 11.1 * 3600.0  # Eq. (38): 4 Ah * 11.1 V


def _ts_by_hand(x: np.ndarray, centers: np.ndarray, m: float, theta: np.ndarray) -> float:
    d = np.linalg.norm(x - centers, axis=1)
    u = 1.0 / np.array([np.sum((d[i] / d) ** (2 / (m - 1))) for i in range(d.size)])  # Eq. (5)
    y = theta[:, :-1] @ x + theta[:, -1]
    return float(np.sum(u * y))  # Eq. (2), memberships sum to one


def power_now_by_hand(v_v: float, v_h: float) -> float:
    """Subsystem 1 (Table 5), Eq. (13)."""
    return _ts_by_hand(np.array([v_v, v_h], dtype=float), C1, M1, THETA1)


def power_ahead_by_hand(v_v: float, v_h: float, e_p: float = 0.0) -> float:
    """Subsystem 2 (Table 6), Eq. (16)."""
    return _ts_by_hand(np.array([v_v, v_h, e_p], dtype=float), C2, M2, THETA2)


def hover_time_by_hand(
    ocv_of_soc: Callable[[ArrayLike], ArrayLike],
    *,
    soc_start: float,
    power_w: float,
    v_b_min_v: float,
    soc_s: float,
    n: int = 400_001,
) -> float:
    """``int C_T / I dSoC`` at constant power on the 1-RC circuit at steady state.

    At each SoC the current solves ``P = (V_oc - I R) I`` with ``R = R_i + R_d``; the
    integral runs down from ``soc_start`` while ``V_b = V_oc - I R >= v_b_min_v`` and
    ``SoC >= soc_s``, on a fine grid (trapezoid).
    """
    r = R_I_OHM + R_D_OHM
    s = np.linspace(soc_s, soc_start, n)
    voc = np.asarray(ocv_of_soc(s), dtype=float)
    i = (voc - np.sqrt(voc**2 - 4 * r * power_w)) / (2 * r)
    ok = voc - i * r >= v_b_min_v
    # the flight stops at the first SoC (coming down from soc_start) where V_b < V_b,min
    bad = np.flatnonzero(~ok)
    first = int(bad[-1]) + 1 if bad.size else 0
    return float(np.trapezoid(C_T_F / i[first:], s[first:]))


def soc_after_energy_by_hand(
    ocv_of_soc: Callable[[ArrayLike], ArrayLike],
    *,
    soc_start: float,
    energy_j: float,
    power_w: float,
    n: int = 400_001,
) -> float:
    """The SoC after drawing ``energy_j`` at constant ``power_w`` on the same circuit.

    Energy per unit SoC is ``C_T V_b`` (``dE = P dt`` and ``dt = C_T dSoC / I``), so the
    answer solves ``int_{SoC_f}^{soc_start} C_T V_b(s) ds = energy_j`` (trapezoid on a
    fine grid, linear between its points).
    """
    r = R_I_OHM + R_D_OHM
    s = np.linspace(soc_start, 0.0, n)
    voc = np.asarray(ocv_of_soc(s), dtype=float)
    i = (voc - np.sqrt(voc**2 - 4 * r * power_w)) / (2 * r)
    per_soc = C_T_F * (voc - i * r)
    e = np.concatenate([[0.0], np.cumsum(0.5 * (per_soc[1:] + per_soc[:-1]) * -np.diff(s))])
    return float(np.interp(energy_j, e, s))
