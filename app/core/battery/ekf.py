"""SoC estimation with the extended Kalman filter of Algorithm 1, Eqs. (24)-(30).

State ``x = [SoC, V_d]``, input the held current ``u`` (discharge positive), output
the terminal voltage linearised as Eq. (25): ``C = [dV_oc/dSoC, -1]``, ``D = -R_i``.
``dV_oc/dSoC`` is the membership-weighted consequent slope of the fuzzy OCV(SoC)
model (``TrapezoidTS.slope``), the paper's "partial derivative of its consequent".

Corrections to the printed algorithm (ERRATA 3): the update, Eq. (29), starts from the
predicted state ``x^-[k]`` (printed ``x^-[k-1]``), and Eq. (30) gives the posterior
``P[k]`` (printed ``P[k+1]``).

Noise model (ERRATA 4), :class:`EkfNoise`, per step of ``dt`` seconds:

* process: ``Q = B sigma_I^2 B^T + diag(q_soc^2, q_vd^2) dt``. The first term is the
  paper's ``B Q B^T`` (Eq. (27)): the measured current that drives the prediction is
  noisy with standard deviation ``sigma_I``. The second is optional additive random-walk
  noise for model error (capacity, OCV, a second time constant).
* measurement: ``R = D sigma_I^2 D^T + sigma_V^2 = R_i^2 sigma_I^2 + sigma_V^2``. The
  paper's ``D R D^T`` (Eq. (28)) counts only the current noise seen through ``R_i``; the
  voltage sensor's own noise ``sigma_V`` (and the model's voltage error) is added. The
  innovation variance is ``S = C P^- C^T + R``.
* ``sigma_I^2 = current_std_a^2 + (current_rel_std |I|)^2``: an absolute floor and a
  relative part, as Hall-effect power modules are specified (e.g. 2 %).

When the same current sample drives the prediction and the ``R_i`` drop, their noises
are correlated; like the paper, the filter ignores that cross-covariance.

The covariance update uses the Joseph form and is symmetrised, so ``P`` stays symmetric
positive semi-definite. SoC is not clamped: an estimate outside [0, 1] tells that the
model or the capacity is wrong, and clamping would hide it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.battery.ecm import Hold, discretise
from app.core.battery.model import BatteryModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EkfNoise:
    """Noise model of the SoC EKF (ERRATA 4); see the module docstring for Q and R.

    Attributes
    ----------
    current_std_a : float
        Absolute standard deviation of the current measurement, A.
    current_rel_std : float
        Relative standard deviation of the current (0.02 for a 2 % sensor).
    voltage_std_v : float
        Standard deviation of the voltage measurement plus the model's voltage error, V.
    process_soc_std : float
        Additive SoC random walk, per square root of a second.
    process_vd_std_v : float
        Additive V_d random walk, V per square root of a second.
    """

    current_std_a: float = 0.05
    current_rel_std: float = 0.02
    voltage_std_v: float = 0.01
    process_soc_std: float = 1e-5
    process_vd_std_v: float = 1e-4

    def __post_init__(self) -> None:
        for name in (
            "current_std_a",
            "current_rel_std",
            "voltage_std_v",
            "process_soc_std",
            "process_vd_std_v",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.voltage_std_v == 0 and self.current_std_a == 0 and self.current_rel_std == 0:
            raise ValueError("the measurement noise is zero: set voltage_std_v > 0")

    def current_variance(self, current_a: float) -> float:
        """``sigma_I^2`` at a given current, A^2."""
        return self.current_std_a**2 + (self.current_rel_std * current_a) ** 2


@dataclass(frozen=True, eq=False)
class EkfState:
    """Filter state after one step.

    Attributes
    ----------
    soc : float
    v_d_v : float
    covariance : ndarray, shape (2, 2)
        Posterior P[k], Eq. (30).
    innovation_v : float
        ``y[k] - y(x^-[k], u)``, Eq. (29).
    predicted_voltage_v : float
        ``y(x^-[k], u)``.
    """

    soc: float
    v_d_v: float
    covariance: FloatArray
    innovation_v: float
    predicted_voltage_v: float


class SocEkf:
    """The EKF of Algorithm 1 for one battery, step by step.

    Parameters
    ----------
    battery : BatteryModel
    noise : EkfNoise
    soc0 : float
        Initial estimate x_0 = [soc0, 0].
    p0 : array_like, shape (2, 2), optional
        Initial covariance P_0; default ``diag(0.3^2, 0.01^2)`` (an SoC known only to
        about 30 %, a relaxed RC pair).
    v_d0 : float
    """

    def __init__(
        self,
        battery: BatteryModel,
        noise: EkfNoise | None = None,
        soc0: float = 1.0,
        p0: ArrayLike | None = None,
        v_d0: float = 0.0,
    ) -> None:
        self.battery = battery
        self.noise = noise if noise is not None else EkfNoise()
        self._x = np.array([float(soc0), float(v_d0)])
        p = np.diag([0.3**2, 0.01**2]) if p0 is None else np.asarray(p0, dtype=float)
        if p.shape != (2, 2) or not np.all(np.isfinite(p)):
            raise ValueError(f"p0 must be a finite 2 x 2 matrix, got shape {p.shape}")
        p = 0.5 * (p + p.T)
        if np.linalg.eigvalsh(p).min() < 0:
            raise ValueError("p0 must be positive semi-definite")
        self._p = p

    @property
    def soc(self) -> float:
        return float(self._x[0])

    @property
    def covariance(self) -> FloatArray:
        return self._p.copy()

    def predict(self, input_current_a: float, dt_s: float) -> None:
        """Eqs. (26)-(27): propagate over ``dt_s`` with the held current."""
        if dt_s == 0:
            return
        d = discretise(self.battery.ecm, dt_s)
        b = d.B
        q = self.noise.current_variance(input_current_a) * np.outer(b, b)
        q[0, 0] += self.noise.process_soc_std**2 * dt_s
        q[1, 1] += self.noise.process_vd_std_v**2 * dt_s
        self._x = d.A @ self._x + b * input_current_a  # Eq. (26)
        self._p = d.A @ self._p @ d.A.T + q  # Eq. (27)

    def update(self, current_a: float, voltage_v: float) -> EkfState:
        """Eqs. (28)-(30) with the voltage ``voltage_v`` measured at ``current_a``."""
        soc, v_d = float(self._x[0]), float(self._x[1])
        ocv = float(self.battery.ocv_of_soc(soc))
        slope = float(self.battery.ocv_of_soc.slope(soc))
        r_i = self.battery.ecm.r_i_ohm
        predicted = ocv - r_i * current_a - v_d  # y(x^-[k], u), nonlinear Eq. (23)
        c = np.array([slope, -1.0])  # Eq. (25)
        r = (r_i**2) * self.noise.current_variance(current_a) + self.noise.voltage_std_v**2
        pc = self._p @ c
        s = float(c @ pc) + r
        k = pc / s  # Eq. (28)
        innovation = float(voltage_v) - predicted
        self._x = self._x + k * innovation  # Eq. (29), from x^-[k] (ERRATA 3)
        ikc = np.eye(2) - np.outer(k, c)
        p = ikc @ self._p @ ikc.T + r * np.outer(k, k)  # Eq. (30), Joseph form
        self._p = 0.5 * (p + p.T)
        return EkfState(
            soc=float(self._x[0]),
            v_d_v=float(self._x[1]),
            covariance=self._p.copy(),
            innovation_v=innovation,
            predicted_voltage_v=predicted,
        )

    def step(
        self,
        current_a: float,
        voltage_v: float,
        dt_s: float,
        *,
        input_current_a: float | None = None,
    ) -> EkfState:
        """One loop of Algorithm 1: predict over ``dt_s``, then update with the sample.

        Parameters
        ----------
        current_a, voltage_v : float
            The new sample (discharge positive).
        dt_s : float
            Time since the previous sample, >= 0.
        input_current_a : float, optional
            Current held over the interval (Eq. (24)'s ``u[k-1]``); default ``current_a``.
        """
        if not (np.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        if not (np.isfinite(current_a) and np.isfinite(voltage_v)):
            raise ValueError("current_a and voltage_v must be finite")
        u = current_a if input_current_a is None else input_current_a
        self.predict(float(u), float(dt_s))
        return self.update(float(current_a), float(voltage_v))


@dataclass(frozen=True, eq=False)
class EkfResult:
    """Result of :func:`run_soc_ekf`.

    Attributes
    ----------
    soc, v_d_v : ndarray, shape (N,)
    covariance : ndarray, shape (N, 2, 2)
    innovation_v : ndarray, shape (N,)
    """

    soc: FloatArray
    v_d_v: FloatArray
    covariance: FloatArray
    innovation_v: FloatArray

    @property
    def soc_std(self) -> FloatArray:
        """One-sigma SoC uncertainty, shape (N,)."""
        return np.sqrt(np.clip(self.covariance[:, 0, 0], 0.0, None))


def run_soc_ekf(
    battery: BatteryModel,
    time_s: ArrayLike,
    current_a: ArrayLike,
    voltage_v: ArrayLike,
    *,
    soc0: float,
    noise: EkfNoise | None = None,
    p0: ArrayLike | None = None,
    hold: Hold = "previous",
) -> EkfResult:
    """Run Algorithm 1 over a recorded trace.

    Sample 0 is an update only (no prediction); each later sample predicts over its
    interval and updates. The loop is per sample because the filter is recursive.

    Parameters
    ----------
    battery : BatteryModel
    time_s, current_a, voltage_v : array_like, shape (N,)
    soc0 : float
    noise : EkfNoise, optional
    p0 : array_like, shape (2, 2), optional
    hold : {"previous", "next"}
        Which sample's current is held over each interval, as in
        :func:`app.core.battery.ecm.simulate_ecm` (``"previous"`` is Eq. (24)).

    Returns
    -------
    EkfResult
    """
    t = np.asarray(time_s, dtype=float).ravel()
    i = np.asarray(current_a, dtype=float).ravel()
    v = np.asarray(voltage_v, dtype=float).ravel()
    if not (t.size == i.size == v.size) or t.size == 0:
        raise ValueError(
            f"time_s, current_a, voltage_v have {t.size}, {i.size}, {v.size} samples: "
            "they must agree and be non-empty"
        )
    if np.any(np.diff(t) < 0):
        raise ValueError(f"time_s decreases at sample {int(np.flatnonzero(np.diff(t) < 0)[0]) + 1}")
    if hold not in ("previous", "next"):
        raise ValueError(f"hold must be 'previous' or 'next', got {hold!r}")
    ekf = SocEkf(battery, noise, soc0, p0)
    n = t.size
    soc = np.empty(n)
    v_d = np.empty(n)
    cov = np.empty((n, 2, 2))
    innov = np.empty(n)
    for k in range(n):
        if k == 0:
            state = ekf.update(float(i[0]), float(v[0]))
        else:
            u = i[k - 1] if hold == "previous" else i[k]
            state = ekf.step(
                float(i[k]), float(v[k]), float(t[k] - t[k - 1]), input_current_a=float(u)
            )
        soc[k], v_d[k], cov[k], innov[k] = (
            state.soc,
            state.v_d_v,
            state.covariance,
            state.innovation_v,
        )
    return EkfResult(soc=soc, v_d_v=v_d, covariance=cov, innovation_v=innov)
