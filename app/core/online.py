"""The online estimator: what runs on every telemetry sample during a flight.

One object holds the state of the paper's three online parts and is fed one sample at
a time, exactly as a live vehicle link delivers them; :func:`app.core.replay.replay_flight`
drives the same object over a recorded flight.

* **SoC**: the EKF of Algorithm 1 (:class:`app.core.battery.ekf.SocEkf`), stepped at every
  measured battery sample with the time since the previous one.
* **Power error**: subsystem 1 (Eq. (13)) for the present velocities, its error against the
  measured power (Eq. (14)) and the trailing moving average of Eq. (15).
* **Eq. (33)**: recursive least squares of ``V_b = alpha_1 delta_T + alpha_2`` on delta_T and
  V_b smoothed by a trailing moving average (``rls_smoothing_s``). Eq. (33) is the relation
  "for a constant flight condition" (Fig. 7): raw samples are dominated by manoeuvres (a
  climb raises delta_T and sags V_b by R_i I within a second), which gives a load-sag slope
  and a V_b,min far too high. The fit is used only once it is physically sensible
  (alpha_1 < 0: delta_T rises as V_b falls, Eq. (32)) and determined (standard error of
  V_b at delta_T,max below ``rls_max_std_v``, the variance inflated by the smoothing window
  because smoothed samples are correlated over it). Until then the profile's prior, if any,
  else V_b,min = V_b,s.

:meth:`OnlineEstimator.predict` then gives E^_R for the segments ahead (subsystem 2,
Eqs. (16)-(17), with the current e~_p) and SoC_min, SoC_f and t_m (Eqs. (34)-(39)).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.battery.ekf import EkfNoise, SocEkf
from app.core.margin import (
    RecursiveLeastSquares,
    flight_time_margin,
    hover_time_to_limit_s,
    rls_prediction_std,
)
from app.core.vehicle import VehicleProfile

FloatArray = NDArray[np.float64]
MIN_RLS_UPDATES = 10


class TrailingMean:
    """Mean of the last ``window`` values pushed (of all of them before it is full).

    The incremental form of :func:`app.core.power.moving_average`, Eq. (15).
    """

    def __init__(self, window: int) -> None:
        if window < 1:
            raise ValueError(f"moving-average window must be >= 1, got {window}")
        self.window = window
        self._values: deque[float] = deque(maxlen=window)
        self._sum = 0.0

    def push(self, value: float) -> float:
        if not math.isfinite(value):
            raise ValueError(f"moving average: value must be finite, got {value!r}")
        if len(self._values) == self.window:
            self._sum -= self._values[0]
        self._values.append(value)
        self._sum += value
        return self._sum / len(self._values)


@dataclass(frozen=True)
class OnlineSettings:
    """Knobs of the online estimator.

    Attributes
    ----------
    rls_forgetting : float
        Forgetting factor of the RLS of Eq. (33).
    rls_smoothing_s : float
        Trailing moving-average window of delta_T and V_b before the RLS (0: raw samples).
    rls_max_std_v : float
        Largest standard error of V_b,delta(delta_T,max) at which Eq. (33) is used.
    ekf_noise : EkfNoise or None
        Noise model of the EKF; ``None`` for the library default.
    """

    rls_forgetting: float = 0.999
    rls_smoothing_s: float = 30.0
    rls_max_std_v: float = 0.2
    ekf_noise: EkfNoise | None = None

    def __post_init__(self) -> None:
        if self.rls_smoothing_s < 0:
            raise ValueError("rls_smoothing_s must be >= 0")
        if not self.rls_max_std_v > 0:
            raise ValueError("rls_max_std_v must be positive")


@dataclass(frozen=True, eq=False)
class OnlineState:
    """The estimator after one sample.

    Attributes
    ----------
    soc : float
        EKF state of charge (held between battery samples).
    power_now_w : float
        Subsystem 1, Eq. (13).
    e_p_smoothed_w : float
        e~_p, Eq. (15).
    alpha : ndarray, shape (2,)
        ``[alpha_1, alpha_2]`` of Eq. (33) in use, NaN while there is none.
    """

    soc: float
    power_now_w: float
    e_p_smoothed_w: float
    alpha: FloatArray


@dataclass(frozen=True, eq=False)
class Prediction:
    """What the rest of the flight needs, from the current state.

    Attributes
    ----------
    energy_required_j : float
        E^_R, Eq. (17).
    mean_power_ahead_w : float
        P_m used in Eqs. (35) and (39): E^_R over the time ahead.
    soc_final, soc_min, flight_time_margin_s : float
        Eqs. (37), (36), (39).
    feasible : bool
    hover_after_s : float
        Hover time left after the segments, flown on the battery circuit down to V_b,min
        or SoC_s (:func:`app.core.margin.hover_time_to_limit_s`; 0 when infeasible).
    """

    energy_required_j: float
    mean_power_ahead_w: float
    soc_final: float
    soc_min: float
    flight_time_margin_s: float
    feasible: bool
    hover_after_s: float


class OnlineEstimator:
    """EKF SoC, the smoothed power error and Eq. (33), updated one sample at a time.

    Parameters
    ----------
    vehicle : VehicleProfile
    sample_period_s : float
        Nominal period of the samples fed (sets the moving-average windows).
    soc0 : float
        Initial SoC of the EKF.
    settings : OnlineSettings, optional
    """

    def __init__(
        self,
        vehicle: VehicleProfile,
        *,
        sample_period_s: float,
        soc0: float,
        settings: OnlineSettings | None = None,
    ) -> None:
        if not sample_period_s > 0:
            raise ValueError("sample_period_s must be positive")
        self.vehicle = vehicle
        self.settings = settings or OnlineSettings()
        s = self.settings
        model = vehicle.power_model
        self._ekf = SocEkf(vehicle.battery, s.ekf_noise, soc0=soc0)
        self._ep_mean = TrailingMean(
            max(1, round(model.maf_window * model.sample_period_s / sample_period_s))
        )
        self.rls_window = max(1, round(s.rls_smoothing_s / sample_period_s))
        self._thrust_mean = TrailingMean(self.rls_window)
        self._volt_mean = TrailingMean(self.rls_window)
        self._rls = RecursiveLeastSquares(2, forgetting=s.rls_forgetting)
        self._last_battery_time_s: float | None = None
        self._last_current_a: float | None = None
        prior = vehicle.thrust_voltage_alpha
        self._prior = None if prior is None else np.asarray(prior, dtype=float)
        self.soc = float(soc0)
        self.e_p_smoothed_w = 0.0
        self.alpha = np.full(2, np.nan)

    def update(
        self,
        *,
        time_s: float,
        v_v_mps: float,
        v_h_mps: float,
        power_w: float,
        voltage_v: float,
        current_a: float,
        thrust: float,
        battery_valid: bool,
    ) -> OnlineState:
        """Feed one sample; returns the state after it.

        ``v_v_mps``, ``v_h_mps`` and ``power_w`` must be finite (a live link holds the
        last value over a gap); ``voltage_v``, ``current_a`` are used only when
        ``battery_valid``, and must then be finite; ``thrust`` may be NaN.
        """
        for name, value in (("v_v_mps", v_v_mps), ("v_h_mps", v_h_mps), ("power_w", power_w)):
            if not math.isfinite(value):
                raise ValueError(f"online estimator: {name} must be finite, got {value!r}")
        if battery_valid and not (math.isfinite(voltage_v) and math.isfinite(current_a)):
            raise ValueError("online estimator: a valid battery sample needs finite V and I")
        if battery_valid:
            last = self._last_battery_time_s
            dt = 0.0 if last is None else float(time_s - last)
            # Eq. (24): the state moves with the current of the previous sample, u[k-1].
            held = float(current_a) if self._last_current_a is None else self._last_current_a
            self.soc = self._ekf.step(
                float(current_a), float(voltage_v), dt, input_current_a=held
            ).soc
            self._last_battery_time_s = float(time_s)
            self._last_current_a = float(current_a)
        p_now = float(self.vehicle.power_model.power_now_w([v_v_mps], [v_h_mps])[0])
        self.e_p_smoothed_w = self._ep_mean.push(float(power_w) - p_now)  # Eqs. (14)-(15)

        if np.isfinite(thrust) and np.isfinite(voltage_v):
            thrust_s = self._thrust_mean.push(float(thrust))
            volt_s = self._volt_mean.push(float(voltage_v))
            if battery_valid:
                self._rls.update([thrust_s, 1.0], volt_s)
        rls = self._rls
        delta_max = self.vehicle.margin.delta_t_max
        if (
            rls.n_updates >= max(MIN_RLS_UPDATES, 2 * self.rls_window)
            and rls.theta[0] < 0
            and rls_prediction_std(rls, [delta_max, 1.0]) * np.sqrt(self.rls_window)
            < self.settings.rls_max_std_v
        ):
            self.alpha = rls.theta.copy()
        elif self._prior is not None:
            self.alpha = self._prior.copy()
        else:
            self.alpha = np.full(2, np.nan)
        return OnlineState(
            soc=self.soc,
            power_now_w=p_now,
            e_p_smoothed_w=self.e_p_smoothed_w,
            alpha=self.alpha.copy(),
        )

    def predict(
        self,
        v_v_mps: ArrayLike,
        v_h_mps: ArrayLike,
        duration_s: ArrayLike,
        *,
        fallback_power_w: float | None = None,
    ) -> Prediction:
        """E^_R and the margin for the segments ahead (Eqs. (16)-(17), (34)-(39)).

        ``fallback_power_w`` is P_m when nothing is ahead (a manual flight, E^_R = 0);
        by default subsystem 2's hover power with the current e~_p.
        """
        model = self.vehicle.power_model
        t = np.asarray(duration_s, dtype=float).ravel()
        e_r = model.energy_required_j(v_v_mps, v_h_mps, t, self.e_p_smoothed_w)
        rest = float(np.sum(t))
        if fallback_power_w is None:
            fallback_power_w = float(model.power_ahead_w([0.0], [0.0], self.e_p_smoothed_w)[0])
        p_m = e_r / rest if rest > 0 and e_r > 0 else fallback_power_w
        alpha = self.alpha if np.all(np.isfinite(self.alpha)) else None
        m = flight_time_margin(
            battery=self.vehicle.battery,
            settings=self.vehicle.margin,
            soc0=self.soc,
            energy_required_j=e_r,
            mean_power_w=p_m,
            alpha=alpha,
        )
        hover_w = float(model.power_ahead_w([0.0], [0.0], self.e_p_smoothed_w)[0])
        hover_after = (
            float(
                hover_time_to_limit_s(
                    battery=self.vehicle.battery, settings=self.vehicle.margin,
                    soc_start=float(m.soc_final), power_w=hover_w, v_b_min_v=float(m.v_b_min_v),
                )
            )
            if bool(m.feasible) and hover_w > 0
            else 0.0
        )  # fmt: skip
        return Prediction(
            hover_after_s=hover_after,
            energy_required_j=float(e_r),
            mean_power_ahead_w=float(p_m),
            soc_final=float(m.soc_final),
            soc_min=float(m.soc_min),
            flight_time_margin_s=float(m.flight_time_margin_s),
            feasible=bool(m.feasible),
        )
