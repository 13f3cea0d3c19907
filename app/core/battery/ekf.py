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

Beyond the paper, for a battery model that is not quite the pack's (all off in the
defaults of :class:`EkfNoise`, which are Algorithm 1 as printed; :func:`robust_noise` turns
them on, and the online estimator uses it):

* ``model_voltage_std_v``: the model's own voltage error (its fit RMSE) is part of R.
  Without it a 10 mV sensor makes the filter believe a 1-RC model of a 2-RC pack to 10 mV,
  and where the OCV is flat (1.3 V per unit SoC in the paper's Table 3 between 0.3 and
  0.56) a 50 mV model error becomes a 0.04 SoC error.
* ``innovation_window_s``: adaptive R. The innovation variance is tracked by an
  exponentially weighted mean of ``nu^2`` over this window, and R is raised to
  ``E[nu^2] - C P C^T`` when that is larger (the innovation covariance identity
  ``S = C P C^T + R``): a model error that the fit statistics do not show (another pack,
  an R_i that aged) widens R instead of dragging the SoC.
* ``gate_sigma``: innovation gating. An innovation beyond ``gate_sigma sqrt(S)`` (a current
  step the 1-RC model cannot follow, a sensor glitch) is not rejected, which would let a
  real offset be ignored for ever, but its R is inflated so that its normalised
  innovation equals the gate: no single sample moves the state by more than a
  ``gate_sigma`` innovation would.
* ``model_error_time_s``: the model error is not white. Correlated over ``tau_c`` it
  carries one sample's worth of information per ``tau_c``, not per ``dt``, so its part of
  R is multiplied by ``tau_c / dt`` (the white-noise equivalent of a correlated error).
  Without it a 10 Hz filter believes a 30 mV model bias 1200 times over in two minutes
  and follows the model's OCV curve instead of the charge counted (measured: 0.05 SoC RMSE
  with a model fitted to the pack, against 0.01 with it).
* ``soc_std_floor``, ``capacity_rel_std``: a floor on the SoC variance,
  ``P_00 >= soc_std_floor^2 + (capacity_rel_std * Delta SoC)^2`` with ``Delta SoC`` the
  charge counted since the start over C_T. Coulomb counting with a capacity known to
  ``capacity_rel_std`` cannot be better than that, and without a floor P_00 shrinks
  towards zero on a long flight, the gain vanishes and the filter can no longer see that
  the capacity (an aged pack) is wrong.

* ``monotone_ocv``: the OCV and its Jacobian from the model's increasing table
  (:class:`app.core.battery.ocv.MonotoneOcv`) instead of the consequent slope of Eq. (25):
  where the paper's curve dips or bends between rules the consequent slope has the wrong
  size or sign, and the filter runs away (issue 18: 0.388 -> 0.484 while the pack fell from
  0.35 to 0.28).
* ``resistance_rel_std``: the model's R_i is known to this fraction (30 % for a model not
  fitted to the pack, the fit's own error but at least 3 % for a fitted one,
  :func:`app.core.battery.initial.r_i_rel_std`), so its voltage error
  under load is ``rel R_i I``: at take-off (25 A on the paper's 41.6 mOhm) 0.3 V, three times
  the OCV error. It is part of the correlated model error. Without it the load sag at
  take-off moved the SoC by 0.06 (a full pack read as 1.06).
* ``clip_soc``: the SoC is kept in [0, 1] (P is left as it is, which is honest: the
  truncated distribution is narrower). Leaving [0, 1] is still reported, by the
  innovation ratio and the coulomb-counting disagreement.

Another pack (:meth:`SocEkf.set_pack`): the filter can count charge against ``C_T`` times a
capacity factor and use ``R_i`` and ``R_d`` times a resistance factor, with that
resistance's own doubt. The online estimator does not feed its in-flight estimates
(:mod:`app.core.battery.health`) back (measured worse, :class:`app.core.online.OnlineEstimator`);
a resumed state carries the factors it was saved with.

The covariance update uses the Joseph form and is symmetrised, so ``P`` stays symmetric
positive semi-definite. With :func:`EkfNoise` defaults (Algorithm 1) SoC is not clamped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.battery.ecm import DiscreteEcm, Hold, discretise
from app.core.battery.initial import is_fitted, model_ocv_std_v, r_i_rel_std
from app.core.battery.model import BatteryModel, EcmParameters
from app.core.battery.ocv import MonotoneOcv
from app.core.fuzzy import TrapezoidTS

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
    model_voltage_std_v : float
        The battery model's own voltage error, added to R, V (0: the paper's R).
    innovation_window_s : float
        Window of the adaptive R (0: off).
    gate_sigma : float
        Innovation gate in standard deviations (inf: off).
    soc_std_floor, capacity_rel_std : float
        Floor of the SoC variance (module docstring; 0: off).
    model_error_time_s : float
        Correlation time of the model error (0: white).
    resistance_rel_std : float
        Relative doubt of R_i: a model voltage error ``rel R_i I`` (0: off).
    monotone_ocv : bool
        OCV and Jacobian from the increasing table (False: Eq. (25) as printed).
    clip_soc : bool
        Keep the SoC in [0, 1].
    """

    current_std_a: float = 0.05
    current_rel_std: float = 0.02
    voltage_std_v: float = 0.01
    process_soc_std: float = 1e-5
    process_vd_std_v: float = 1e-4
    model_voltage_std_v: float = 0.0
    innovation_window_s: float = 0.0
    gate_sigma: float = float("inf")
    soc_std_floor: float = 0.0
    capacity_rel_std: float = 0.0
    model_error_time_s: float = 0.0
    resistance_rel_std: float = 0.0
    monotone_ocv: bool = False
    clip_soc: bool = False

    def __post_init__(self) -> None:
        for name in (
            "current_std_a",
            "current_rel_std",
            "voltage_std_v",
            "process_soc_std",
            "process_vd_std_v",
            "model_voltage_std_v",
            "innovation_window_s",
            "soc_std_floor",
            "capacity_rel_std",
            "model_error_time_s",
            "resistance_rel_std",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not self.gate_sigma > 0:
            raise ValueError(f"gate_sigma must be positive, got {self.gate_sigma!r}")
        if self.voltage_std_v == 0 and self.current_std_a == 0 and self.current_rel_std == 0:
            raise ValueError("the measurement noise is zero: set voltage_std_v > 0")

    def current_variance(self, current_a: float) -> float:
        """``sigma_I^2`` at a given current, A^2."""
        return self.current_std_a**2 + (self.current_rel_std * current_a) ** 2


ROBUST_GATE_SIGMA = 4.0
ROBUST_INNOVATION_WINDOW_S = 30.0
ROBUST_SOC_STD_FLOOR = 0.0
FITTED_MODEL_ERROR_TIME_S = 120.0
UNFITTED_MODEL_ERROR_TIME_S = 600.0
FITTED_CAPACITY_REL_STD = 0.03
UNFITTED_CAPACITY_REL_STD = 0.15


def robust_noise(battery: BatteryModel, base: EkfNoise | None = None) -> EkfNoise:
    """The noise model the online estimator uses for ``battery`` (module docstring).

    ``base``'s sensor noise is kept; model error from the battery's fit statistics
    (:func:`app.core.battery.initial.model_ocv_std_v`); a 30 s adaptive-R window (several
    of the 1-RC time constants, so a manoeuvre's transient does not raise R for long); a
    4-sigma gate (a Gaussian innovation exceeds it once in 16,000 samples); a capacity
    known to 3 % for a model fitted to a test of the pack (the fit's own capacity is within
    0.5 %; the pack ages after the test), to 15 % for one that was not (an aged pack has
    80-85 % of its rated capacity); and the model error's correlation time: 120 s for a
    fitted model, whose remaining error is the dynamics a 1-RC circuit misses (a LiPo's
    slow diffusion, minutes), 600 s (a whole flight) for one that was not fitted to this
    pack, whose error is its OCV curve and R_i: a function of SoC and current that
    persists as long as the flight does.

    Issue 18: R_i known to 30 % when not fitted, to the fit's error (at least 3 %) when
    fitted (:func:`app.core.battery.initial.r_i_rel_std`), its voltage error under load part
    of the model error; the OCV and its Jacobian from the increasing table (the cause of the
    run-away at SoC 0.35); SoC kept in [0, 1]. Checked across the test matrix of
    ``bench/bench_soc_matrix.py`` (fresh and aged packs, SoC 0.4-1.0, fitted and paper
    models), not tuned to one flight.
    """
    b = base if base is not None else EkfNoise()
    return EkfNoise(
        current_std_a=b.current_std_a,
        current_rel_std=b.current_rel_std,
        voltage_std_v=b.voltage_std_v,
        process_soc_std=b.process_soc_std,
        process_vd_std_v=b.process_vd_std_v,
        model_voltage_std_v=max(b.model_voltage_std_v, model_ocv_std_v(battery)),
        innovation_window_s=ROBUST_INNOVATION_WINDOW_S,
        gate_sigma=ROBUST_GATE_SIGMA,
        soc_std_floor=ROBUST_SOC_STD_FLOOR,
        model_error_time_s=(
            FITTED_MODEL_ERROR_TIME_S if is_fitted(battery) else UNFITTED_MODEL_ERROR_TIME_S
        ),
        capacity_rel_std=(
            FITTED_CAPACITY_REL_STD if is_fitted(battery) else UNFITTED_CAPACITY_REL_STD
        ),
        resistance_rel_std=r_i_rel_std(battery),
        monotone_ocv=True,
        clip_soc=True,
    )


Rule = tuple[float, float, float, float, float, float]


def _rules(model: TrapezoidTS) -> tuple[Rule, ...]:
    """``(a, b, c, d, slope, intercept)`` per rule, as Python floats for the scalar path."""
    return tuple(
        (float(p[0]), float(p[1]), float(p[2]), float(p[3]), float(sl), float(ic))
        for p, sl, ic in zip(model.points, model.slopes, model.intercepts, strict=True)
    )


def _ocv_and_slope(rules: tuple[Rule, ...], soc: float) -> tuple[float, float]:
    """``V_oc(soc)`` and the consequent slope, as ``TrapezoidTS.__call__`` and ``.slope``.

    Both are membership-weighted means over the same memberships (Eqs. (2)-(3)), so one pass
    gives both; in plain Python, because for one input numpy's per-call overhead is most of
    the cost. Eq. (3) is applied literally (ERRATA 1), and outside every support the rule
    whose core is nearest takes membership 1, exactly as :meth:`TrapezoidTS.memberships`.
    """
    total = num_slope = num_icpt = 0.0
    for a, b, c, d, sl, ic in rules:
        rising = (soc - a) / (b - a) if b != a else (1.0 if soc >= a else 0.0)
        falling = (d - soc) / (d - c) if d != c else (1.0 if soc <= d else 0.0)
        u = max(min(min(rising, 1.0), falling), 0.0)
        total += u
        num_slope += u * sl
        num_icpt += u * ic
    if total == 0.0:
        best = min(
            range(len(rules)),
            key=lambda k: (
                max(min(rules[k][1], rules[k][2]) - soc, 0.0)
                + max(soc - max(rules[k][1], rules[k][2]), 0.0)
            ),
        )
        _, _, _, _, sl, ic = rules[best]
        return sl * soc + ic, sl
    slope = num_slope / total
    return slope * soc + num_icpt / total, slope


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
        self._discrete: DiscreteEcm | None = None  # cached for the last dt (constant live)
        self._ocv_rules = _rules(battery.ocv_of_soc)
        self._ocv_table = (
            MonotoneOcv.from_model(battery.ocv_of_soc) if self.noise.monotone_ocv else None
        )
        self._ecm = battery.ecm  # the circuit in use: the profile's, or with set_pack's factors
        self.capacity_factor = 1.0
        self.resistance_factor = 1.0
        self._resistance_rel_std = self.noise.resistance_rel_std
        self._innovation_var = 0.0  # adaptive R: weighted mean of nu^2
        self._n_updates = 0
        self._counted_soc = 0.0  # |charge| moved since the start over C_T
        self._last_dt_s: float | None = None
        self.innovation_ratio = float("nan")
        """Mean squared innovation over the adaptive-R window divided by what the noise model
        expects (``C P C^T + R`` before adaptation): about 1 when the model fits the pack."""
        self.last_r_v2 = float("nan")

    @property
    def soc(self) -> float:
        return float(self._x[0])

    @property
    def covariance(self) -> FloatArray:
        return self._p.copy()

    @property
    def v_d_v(self) -> float:
        return float(self._x[1])

    @property
    def innovation_var_v2(self) -> float:
        """Mean squared innovation over the adaptive-R window, V^2 (0 while it is off)."""
        return float(self._innovation_var)

    def _discretised(self, dt_s: float) -> DiscreteEcm:
        """Eq. (24)'s A and B, rebuilt only when dt changes (a live link's dt is constant)."""
        d = self._discrete
        if d is None or d.dt_s != dt_s:
            d = self._discrete = discretise(self._ecm, dt_s)
        return d

    def set_pack(
        self,
        *,
        capacity_factor: float = 1.0,
        resistance_factor: float = 1.0,
        resistance_rel_std: float | None = None,
    ) -> None:
        """Count charge against ``C_T * capacity_factor``, use ``R_i, R_d * resistance_factor``.

        The pack's capacity and resistance as estimated in flight
        (:class:`app.core.battery.health.PackHealth`); ``R_d C_d`` is kept. A resistance
        known from the flight has its own doubt (``resistance_rel_std``), which replaces the
        profile's in the model error of R.
        """
        for name, value in (("capacity_factor", capacity_factor),
                            ("resistance_factor", resistance_factor)):  # fmt: skip
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        e = self.battery.ecm
        self._ecm = EcmParameters(
            r_i_ohm=e.r_i_ohm * resistance_factor,
            r_d_ohm=e.r_d_ohm * resistance_factor,
            c_d_f=e.c_d_f / resistance_factor,
            c_t_f=e.c_t_f * capacity_factor,
        )
        self.capacity_factor = float(capacity_factor)
        self.resistance_factor = float(resistance_factor)
        if resistance_rel_std is not None:
            self._resistance_rel_std = float(resistance_rel_std)
        self._discrete = None

    def _ocv(self, soc: float) -> tuple[float, float]:
        if self._ocv_table is not None:
            # The model itself where it is increasing (its value, and its own derivative, not
            # the consequent slope); the running maximum inside a dip (flat: no information).
            v, _ = _ocv_and_slope(self._ocv_rules, soc)
            top = self._ocv_table.running_max_below(soc)
            if v >= top or not 0.0 <= soc <= 1.0:
                h = 1e-6
                hi, _ = _ocv_and_slope(self._ocv_rules, soc + h)
                lo, _ = _ocv_and_slope(self._ocv_rules, soc - h)
                return v, max((hi - lo) / (2 * h), 0.0)
            return top, 0.0
        return _ocv_and_slope(self._ocv_rules, soc)

    def _clip(self) -> None:
        if self.noise.clip_soc:
            self._x[0] = min(max(float(self._x[0]), 0.0), 1.0)

    def _resistance_factor(self, soc: float) -> tuple[float, float]:
        """The factor on R_i and R_d at ``soc`` and its slope (1, 0 without a table)."""
        scale = self.battery.resistance_scale
        return (1.0, 0.0) if scale is None else scale.factor_and_slope(soc)

    def predict(self, input_current_a: float, dt_s: float) -> None:
        """Eqs. (26)-(27): propagate over ``dt_s`` with the held current.

        With a resistance table R_d is the one of the present SoC, and the transition's
        Jacobian has the term ``d(b_d g(SoC) I)/dSoC`` in its V_d row.
        """
        if dt_s == 0:
            return
        d = self._discretised(dt_s)
        b, a = d.B, d.A
        if self.battery.resistance_scale is not None:
            g, dg = self._resistance_factor(float(self._x[0]))
            gain = float(d.B[1])
            b = np.array([d.B[0], gain * g])
            a = d.A.copy()
            a[1, 0] += gain * dg * input_current_a
        q = self.noise.current_variance(input_current_a) * np.outer(b, b)
        q[0, 0] += self.noise.process_soc_std**2 * dt_s
        q[1, 1] += self.noise.process_vd_std_v**2 * dt_s
        self._x = d.A @ self._x + b * input_current_a  # Eq. (26)
        self._p = a @ self._p @ a.T + q  # Eq. (27)
        self._clip()
        self._counted_soc += abs(b[0] * input_current_a)
        n = self.noise
        if n.soc_std_floor > 0 or n.capacity_rel_std > 0:
            floor = n.soc_std_floor**2 + (n.capacity_rel_std * self._counted_soc) ** 2
            if self._p[0, 0] < floor:
                # Raise the SoC variance, keeping the correlation with V_d.
                scale = np.sqrt(floor / self._p[0, 0]) if self._p[0, 0] > 0 else 0.0
                if scale > 0:
                    self._p[0, :] *= scale
                    self._p[:, 0] *= scale
                else:
                    self._p[0, 0] = floor

    def update(self, current_a: float, voltage_v: float, dt_s: float = 0.0) -> EkfState:
        """Eqs. (28)-(30) with the voltage ``voltage_v`` measured at ``current_a``.

        ``dt_s`` (time since the previous update) weights the adaptive R's mean.
        """
        soc, v_d = float(self._x[0]), float(self._x[1])
        ocv, slope = self._ocv(soc)
        g, dg = self._resistance_factor(soc)
        r_i = self._ecm.r_i_ohm * g
        n = self.noise
        predicted = ocv - r_i * current_a - v_d  # y(x^-[k], u), nonlinear Eq. (23)
        # Eq. (25), with the slope of R_i(SoC) I when the resistance has a table
        c = np.array([slope - self._ecm.r_i_ohm * dg * current_a, -1.0])
        r_white = (r_i**2) * n.current_variance(current_a) + n.voltage_std_v**2
        # the model's own error: its OCV, and its R_i under load (a bias that scales with I)
        r_load = (self._resistance_rel_std * r_i * current_a) ** 2
        r_model = n.model_voltage_std_v**2 + r_load
        pc = self._p @ c
        cpc = float(c @ pc)
        innovation = float(voltage_v) - predicted
        if n.innovation_window_s > 0:
            if self._n_updates > 0:
                r_model = max(r_model, self._innovation_var - cpc - r_white)
            w = 1.0 if self._n_updates == 0 else min(1.0, dt_s / n.innovation_window_s)
            self._innovation_var += w * (innovation**2 - self._innovation_var)
            self.innovation_ratio = self._innovation_var / (
                r_white + n.model_voltage_std_v**2 + cpc
            )
            if n.resistance_rel_std > 0:
                # what the noise model expects includes the R_i doubt under load
                self.innovation_ratio = self._innovation_var / (
                    r_white + n.model_voltage_std_v**2 + r_load + cpc
                )
        if n.model_error_time_s > 0:
            # A model error correlated over tau_c carries the information of one sample per
            # tau_c, not one per dt: as white noise its variance is tau_c / dt times larger.
            # A sample without an interval (the first) is counted as 1 s of evidence: it is
            # close to the voltage the initial SoC was read from, with the same model error.
            if dt_s > 0:
                self._last_dt_s = dt_s
            r_model *= max(1.0, n.model_error_time_s / (self._last_dt_s or 1.0))
        r = r_white + r_model
        s = cpc + r
        if innovation**2 > n.gate_sigma**2 * s:
            # Soft gate: inflate R so that this innovation sits on the gate.
            s = innovation**2 / n.gate_sigma**2
            r = s - cpc
        self.last_r_v2 = r
        k = pc / s  # Eq. (28)
        self._x = self._x + k * innovation  # Eq. (29), from x^-[k] (ERRATA 3)
        self._clip()
        ikc = np.eye(2) - np.outer(k, c)
        p = ikc @ self._p @ ikc.T + r * np.outer(k, k)  # Eq. (30), Joseph form
        self._p = 0.5 * (p + p.T)
        self._n_updates += 1
        return EkfState(
            soc=float(self._x[0]),
            v_d_v=float(self._x[1]),
            covariance=self._p.copy(),
            innovation_v=innovation,
            predicted_voltage_v=predicted,
        )

    def state_dict(self) -> dict[str, Any]:
        """The filter's state as a JSON-safe dict (:meth:`load_state` restores it)."""
        return {
            "x": [float(v) for v in self._x],
            "p": [[float(v) for v in row] for row in self._p],
            "innovation_var": float(self._innovation_var),
            "n_updates": int(self._n_updates),
            "counted_soc": float(self._counted_soc),
            "last_dt_s": self._last_dt_s,
            "innovation_ratio": (
                None if not np.isfinite(self.innovation_ratio) else float(self.innovation_ratio)
            ),
            "capacity_factor": self.capacity_factor,
            "resistance_factor": self.resistance_factor,
            "resistance_rel_std": self._resistance_rel_std,
        }

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved (the battery and noise are the caller's)."""
        x = np.asarray(state["x"], dtype=float)
        p = np.asarray(state["p"], dtype=float)
        if (
            x.shape != (2,)
            or p.shape != (2, 2)
            or not (np.all(np.isfinite(x)) and np.all(np.isfinite(p)))
        ):
            raise ValueError("EKF state: x must be 2 finite numbers and p a finite 2 x 2 matrix")
        self._x, self._p = x, p
        self._innovation_var = float(state["innovation_var"])
        self._n_updates = int(state["n_updates"])
        self._counted_soc = float(state["counted_soc"])
        last = state.get("last_dt_s")
        self._last_dt_s = None if last is None else float(last)
        ratio = state.get("innovation_ratio")
        self.innovation_ratio = float("nan") if ratio is None else float(ratio)
        # a state saved before the pack's factors (STATE_VERSION 3) has the profile's pack
        self.set_pack(
            capacity_factor=float(state.get("capacity_factor", 1.0)),
            resistance_factor=float(state.get("resistance_factor", 1.0)),
            resistance_rel_std=float(
                state.get("resistance_rel_std", self.noise.resistance_rel_std)
            ),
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
        return self.update(float(current_a), float(voltage_v), float(dt_s))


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
