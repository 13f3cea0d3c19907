"""The online estimator: what runs on every telemetry sample during a flight.

One object holds the state of the paper's three online parts and is fed one sample at
a time, exactly as a live vehicle link delivers them; :func:`app.core.replay.replay_flight`
drives the same object over a recorded flight.

* **SoC**: the EKF of Algorithm 1 (:class:`app.core.battery.ekf.SocEkf`), stepped at every
  measured battery sample with the time since the previous one. It starts from
  :func:`app.core.battery.initial.initial_soc` (a rested or lightly loaded voltage, with
  the covariance the OCV slope gives) and uses the model-error-aware noise of
  :func:`app.core.battery.ekf.robust_noise` unless told otherwise. Coulomb counting from the
  same start (Eq. (21)) runs beside it; a disagreement that is large against the filter's
  own uncertainty and still growing is flagged (:attr:`OnlineState.soc_disagreement_growing`):
  the battery model, its capacity or the current sensor is not this pack's.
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

:meth:`OnlineEstimator.state_dict` and :meth:`OnlineEstimator.from_state` save and restore
everything the estimator carries between samples as a JSON-safe dict, so that a restarted
server resumes a flight where it stopped.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.battery.ekf import UNFITTED_MODEL_ERROR_TIME_S, EkfNoise, SocEkf, robust_noise
from app.core.battery.health import PackEstimate, PackHealth
from app.core.battery.initial import UNFITTED_R_I_REL_STD, InitialSoc
from app.core.battery.model import BatteryModel
from app.core.margin import (
    RecursiveLeastSquares,
    circuit_flight_time_margin,
    flight_time_margin,
    rls_prediction_std,
)
from app.core.mission.timing import MissionTiming
from app.core.vehicle import VehicleProfile

FloatArray = NDArray[np.float64]
MIN_RLS_UPDATES = 10
RLS_FORGETTING_PERIOD_S = 0.1
"""The period ``OnlineSettings.rls_forgetting`` is given per (the paper's 10 Hz samples)."""
STATE_VERSION = 4
"""4: with the pack's health (capacity, resistance; a state of version 3 loads with none
counted yet); 3: with e_p ahead, the disagreement window as flat lists; 2: moving averages over
seconds of the sample clock (1: over sample counts)."""
DISAGREEMENT_WINDOW_S = 60.0
"""EKF - coulomb counting is "growing" when it rose over this window ..."""
DISAGREEMENT_GROWTH = 0.01
"""... by at least this much, while it exceeds 3 sigma of the EKF and this floor:"""
DISAGREEMENT_FLOOR = 0.03
MODEL_MISMATCH_RATIO = 25.0
"""Innovations with 5 times the RMS the noise model expects, over the adaptive-R window:
the battery model does not describe this pack (a 3S model on a 4S pack gives ~1000)."""


class TrailingMean:
    """Mean of the values pushed over the last ``window_s`` seconds of the sample clock.

    The incremental form of :func:`app.core.power.moving_average`, Eq. (15), with the
    window in seconds rather than samples: for samples every ``T`` seconds and
    ``window_s = j T`` it is the mean of the last ``j`` values (of all of them before
    that), as Eq. (15) with window ``j``. In seconds, a link whose rate changes in flight
    (a ground station asking for another stream rate, a sample period measured from the
    first few jittery samples) keeps the window the power model was trained with, and a
    gap in the samples leaves no stale values in the mean.
    """

    # Times within this of the window's edge count as on it, so that a sample clock of
    # k * T (with its rounding) keeps exactly j samples.
    EDGE_S = 1e-6

    def __init__(self, window_s: float) -> None:
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"moving-average window must be > 0 s, got {window_s!r}")
        self.window_s = float(window_s)
        self._times: deque[float] = deque()
        self._values: deque[float] = deque()
        self._sum = 0.0

    def __len__(self) -> int:
        return len(self._values)

    @property
    def mean(self) -> float:
        """The current mean (NaN before the first value)."""
        return self._sum / len(self._values) if self._values else math.nan

    def push(self, time_s: float, value: float) -> float:
        """Add ``value`` at ``time_s`` (non-decreasing) and return the trailing mean."""
        if not math.isfinite(value):
            raise ValueError(f"moving average: value must be finite, got {value!r}")
        if self._times and time_s < self._times[-1]:
            raise ValueError(
                f"moving average: time went back from {self._times[-1]} s to {time_s} s"
            )
        edge = time_s - self.window_s + self.EDGE_S
        while self._times and self._times[0] <= edge:
            self._times.popleft()
            self._sum -= self._values.popleft()
        self._times.append(float(time_s))
        self._values.append(float(value))
        self._sum += value
        if len(self._values) == 1:
            self._sum = float(value)  # no rounding carried over from values gone
        return self._sum / len(self._values)

    def state_dict(self) -> dict[str, Any]:
        return {
            "window_s": self.window_s,
            "times": list(self._times),
            "values": list(self._values),
            "sum": self._sum,
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> TrailingMean:
        m = cls(float(state["window_s"]))
        m._times.extend(float(t) for t in state["times"])
        m._values.extend(float(v) for v in state["values"])
        m._sum = float(state["sum"])
        return m


@dataclass(frozen=True)
class OnlineSettings:
    """Knobs of the online estimator.

    Attributes
    ----------
    rls_forgetting : float
        Forgetting factor of the RLS of Eq. (33) per ``RLS_FORGETTING_PERIOD_S`` (0.1 s,
        the paper's 10 Hz samples) of the sample clock: 0.999 is a memory of about 100 s
        whatever the rate the samples come at.
    rls_smoothing_s : float
        Trailing moving-average window of delta_T and V_b before the RLS (0: raw samples).
    rls_max_std_v : float
        Largest standard error of V_b,delta(delta_T,max) at which Eq. (33) is used.
    ekf_noise : EkfNoise or None
        Noise model of the EKF; ``None`` for :func:`app.core.battery.ekf.robust_noise` of
        the vehicle's battery.
    e_p_ahead_s : float
        Window (s of the sample clock) of the e_p average fed to subsystem 2 for the rest
        of the mission (:attr:`OnlineState.e_p_ahead_w`); 0: Eq. (15)'s own window.
    pack_health : bool
        Use the pack's capacity and resistance estimated in flight
        (:mod:`app.core.battery.health`) in the margin once determined and weaker than the
        profile's (they are estimated and reported either way).
    """

    rls_forgetting: float = 0.999
    rls_smoothing_s: float = 30.0
    rls_max_std_v: float = 0.2
    ekf_noise: EkfNoise | None = None
    e_p_ahead_s: float = 30.0
    pack_health: bool = True

    def __post_init__(self) -> None:
        if self.rls_smoothing_s < 0:
            raise ValueError("rls_smoothing_s must be >= 0")
        if not self.e_p_ahead_s >= 0:
            raise ValueError("e_p_ahead_s must be >= 0")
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
    e_p_ahead_w : float
        The e_p that subsystem 2 (Eq. (16)) is given for the segments ahead: its average
        over :attr:`OnlineSettings.e_p_ahead_s`. Beyond the paper, which leaves Eq. (15)'s
        window j open: that e_p is applied to minutes of flight ahead, and over a few
        seconds it is mostly the manoeuvre just flown (arriving at a waypoint, turning,
        climbing), which does not persist; 5 s swung t_m by +-100 s between waypoints and
        the verdict between GO and NO-GO (``docs/population-bench.md``).
    alpha : ndarray, shape (2,)
        ``[alpha_1, alpha_2]`` of Eq. (33) in use, NaN while there is none.
    soc_std : float
        The EKF's one-sigma SoC uncertainty.
    soc_cc : float
        Coulomb counting from the same start, Eq. (21).
    soc_disagreement_growing : bool
        ``|SoC - SoC_cc|`` exceeds 3 sigma and 0.03 and rose by 0.01 or more over the last
        60 s: the battery model, its capacity or the current sensor is not this pack's.
    battery_model_mismatch : bool
        The EKF's innovations are far larger than its noise model allows
        (:data:`MODEL_MISMATCH_RATIO`): the voltage says little about the SoC, which then
        follows coulomb counting.
    pack : PackEstimate
        The pack's capacity and resistance over the profile's, estimated in flight, and
        whether it is weaker than its profile (``pack_weaker``).
    """

    soc: float
    power_now_w: float
    e_p_smoothed_w: float
    alpha: FloatArray
    e_p_ahead_w: float = float("nan")
    soc_std: float = float("nan")
    soc_cc: float = float("nan")
    soc_disagreement_growing: bool = False
    battery_model_mismatch: bool = False
    pack: PackEstimate = dataclasses.field(default_factory=PackEstimate)

    @property
    def pack_weaker(self) -> bool:
        """The pack is weaker than its profile (:mod:`app.core.battery.health`)."""
        return self.pack.pack_weaker

    @property
    def capacity_factor(self) -> float:
        return self.pack.capacity_factor

    @property
    def capacity_factor_std(self) -> float:
        return self.pack.capacity_factor_std

    @property
    def resistance_factor(self) -> float:
        return self.pack.resistance_factor

    @property
    def resistance_factor_std(self) -> float:
        return self.pack.resistance_factor_std


@dataclass(frozen=True, eq=False)
class Prediction:
    """What the rest of the flight needs, from the current state.

    Attributes
    ----------
    energy_required_j : float
        E^_R, Eq. (17).
    mean_power_ahead_w : float
        P_m used in Eqs. (35) and (39): E^_R over the time ahead.
    soc_min : float
        SoC_min, Eq. (36) (with V_b,min of Eq. (34)).
    soc_final, flight_time_margin_s, feasible : float, float, bool
        SoC at the end of the segments and t_m on the battery circuit, as ``evaluate``
        gives them before take-off (:func:`app.core.margin.circuit_flight_time_margin`:
        E^_R drawn at P_m, then a hover down to V_b,min or SoC_s); ``feasible``: the
        segments end within those limits.
    hover_after_s : float
        The hover time of that margin (0 when infeasible).
    soc_final_eq37, flight_time_margin_eq39_s : float
        The paper's Eqs. (37) and (39), reported beside (optimistic from a partly
        charged pack: the energy per unit SoC falls with the voltage).
    hover_power_w, v_b_min_v, v_d0_v : float
        The hover power of the margin (subsystem 2 at rest with the current e~_p), V_b,min
        of Eq. (34) (raised by ``voltage_deficit_v``) and the filter's polarisation V_d
        (Eq. (22)) the circuit starts from: what a band around this prediction is computed
        with (:func:`app.core.mission.evaluate.circuit_margin_band`).
    voltage_deficit_v : float
        The pack's voltage deficit V_b,min was raised by (V; 0: none,
        :mod:`app.core.battery.health`).
    voltage_deficit_growth_v : float
        How much more the deficit is expected to be at SoC_min (V, >= 0,
        ``PackEstimate.deficit_growth_v``): the band's pessimistic edge raises V_b,min by it
        (the ``pack`` source of :func:`app.core.mission.evaluate.circuit_margin_band`).
    """

    energy_required_j: float
    mean_power_ahead_w: float
    soc_final: float
    soc_min: float
    flight_time_margin_s: float
    feasible: bool
    hover_after_s: float
    soc_final_eq37: float = math.nan
    flight_time_margin_eq39_s: float = math.nan
    hover_power_w: float = math.nan
    v_b_min_v: float = math.nan
    v_d0_v: float = 0.0
    voltage_deficit_v: float = 0.0
    voltage_deficit_growth_v: float = 0.0


class OnlineEstimator:
    """EKF SoC, the smoothed power error and Eq. (33), updated one sample at a time.

    Parameters
    ----------
    vehicle : VehicleProfile
    sample_period_s : float
        Nominal period of the samples fed (s). Informative only: the moving averages run
        over seconds of the samples' own clock, so a rate that changes in flight, or a
        period measured from a few jittery samples, changes nothing.
    soc0 : float or InitialSoc
        Initial SoC of the EKF: an :class:`~app.core.battery.initial.InitialSoc` (from
        :func:`~app.core.battery.initial.initial_soc`) also sets the initial covariance
        and polarisation; a bare number starts with the filter's default covariance.
    settings : OnlineSettings, optional
    timing : MissionTiming, optional
        The mission's predicted item times; fed by :meth:`observe_mission_item`, it scales
        the moving segments :meth:`predict` is given by the pace flown so far.
    """

    def __init__(
        self,
        vehicle: VehicleProfile,
        *,
        sample_period_s: float,
        soc0: float | InitialSoc,
        settings: OnlineSettings | None = None,
        timing: MissionTiming | None = None,
    ) -> None:
        if not sample_period_s > 0:
            raise ValueError("sample_period_s must be positive")
        self.vehicle = vehicle
        self.sample_period_s = float(sample_period_s)
        self.settings = settings or OnlineSettings()
        s = self.settings
        model = vehicle.power_model
        battery = vehicle.battery
        noise = s.ekf_noise if s.ekf_noise is not None else robust_noise(battery)
        if isinstance(soc0, InitialSoc):
            self._ekf = SocEkf(battery, noise, soc0=soc0.soc, p0=soc0.covariance, v_d0=soc0.v_d_v)
            soc_start = soc0.soc
        else:
            self._ekf = SocEkf(battery, noise, soc0=float(soc0))
            soc_start = float(soc0)
        self._pack = self._new_pack_health(soc_start)
        # Algorithm 1 as printed (EkfNoise()) keeps the profile's pack in the margin
        self._apply_pack = self.settings.pack_health and noise != EkfNoise()
        self.soc_cc = soc_start
        self._disagreement: deque[tuple[float, float]] = deque()
        self.soc_disagreement_growing = False
        # Eq. (15)'s window j at the training period, in seconds of the sample clock.
        self._ep_mean = TrailingMean(model.maf_window * model.sample_period_s)
        self._ep_ahead = TrailingMean(s.e_p_ahead_s or self._ep_mean.window_s)
        # rls_smoothing_s = 0: raw samples (a window shorter than any sample period).
        rls_window_s = s.rls_smoothing_s if s.rls_smoothing_s > 0 else 2 * TrailingMean.EDGE_S
        self._thrust_mean = TrailingMean(rls_window_s)
        self._volt_mean = TrailingMean(rls_window_s)
        self._rls = RecursiveLeastSquares(2, forgetting=s.rls_forgetting)
        self._rls_first_time_s: float | None = None
        self._rls_last_time_s: float | None = None
        self._last_battery_time_s: float | None = None
        self._last_current_a: float | None = None
        prior = vehicle.thrust_voltage_alpha
        self._prior = None if prior is None else np.asarray(prior, dtype=float)
        self.soc = soc_start
        self.e_p_smoothed_w = 0.0
        self.e_p_ahead_w = 0.0
        self.alpha = np.full(2, np.nan)
        # Mission time corrected in flight (app.core.mission.timing); None: as predicted.
        self.timing = timing

    def _new_pack_health(self, soc_start: float) -> PackHealth:
        n = self._ekf.noise
        return PackHealth(
            self.vehicle.battery,
            v_d0_v=self._ekf.v_d_v,
            soc0=soc_start,
            soc0_std=self.soc_std,
            model_voltage_std_v=max(n.model_voltage_std_v, n.voltage_std_v),
            resistance_rel_std=n.resistance_rel_std or UNFITTED_R_I_REL_STD,
            error_time_s=n.model_error_time_s or UNFITTED_MODEL_ERROR_TIME_S,
        )

    @property
    def pack(self) -> PackEstimate:
        """The pack's health so far (:mod:`app.core.battery.health`)."""
        return self._pack.estimate

    def _track_pack(self, time_s: float, current_a: float, voltage_v: float) -> None:
        """The pack's health after this sample (:mod:`app.core.battery.health`).

        Nothing is fed back into the filter (measured, ``bench_soc_matrix --issue18``): the
        capacity read through a 1-RC circuit from the OCV path of a 2-RC pack drifts with the
        slow polarisation (a fresh pack reads 0.83-0.89 of its capacity), and the filter with
        the step resistance explains the load sag of an aged pack by its resistance and
        counts charge with the profile's capacity, which made its SoC after 60 s worse on
        aged packs (p90 0.053 -> 0.057 on the simulator) and on fresh ones (0.015 -> 0.024).
        The estimates go to the margin (:attr:`margin_battery`, only a weaker pack) and to
        :attr:`OnlineState.pack`.
        """
        ekf = self._ekf
        self._pack.update(
            time_s, current_a, voltage_v, soc=ekf.soc, v_d_v=ekf.v_d_v,
            v_d_var=float(ekf.covariance[1, 1]), innovation_var_v2=ekf.innovation_var_v2,
        )  # fmt: skip

    @property
    def battery_model_mismatch(self) -> bool:
        """See :attr:`OnlineState.battery_model_mismatch`."""
        return bool(self._ekf.innovation_ratio > MODEL_MISMATCH_RATIO)

    @property
    def soc_std(self) -> float:
        """The EKF's one-sigma SoC uncertainty, ``sqrt(P_00)``."""
        return float(np.sqrt(max(self._ekf.covariance[0, 0], 0.0)))

    def _track_disagreement(self, time_s: float) -> None:
        d = abs(self.soc - self.soc_cc)
        hist = self._disagreement
        hist.append((time_s, d))
        while len(hist) > 1 and hist[1][0] <= time_s - DISAGREEMENT_WINDOW_S:
            hist.popleft()
        old_t, old_d = hist[0]
        self.soc_disagreement_growing = (
            time_s - old_t >= DISAGREEMENT_WINDOW_S - self.sample_period_s
            and d > max(DISAGREEMENT_FLOOR, 3.0 * self.soc_std)
            and d - old_d >= DISAGREEMENT_GROWTH
        )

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
            self.soc_cc -= held * dt / self.vehicle.battery.ecm.c_t_f  # Eq. (21)
            self._last_battery_time_s = float(time_s)
            self._last_current_a = float(current_a)
            self._track_disagreement(float(time_s))
            self._track_pack(float(time_s), float(current_a), float(voltage_v))
        p_now = float(self.vehicle.power_model.power_now_w([v_v_mps], [v_h_mps])[0])
        t = float(time_s)
        e_p = float(power_w) - p_now  # Eq. (14)
        self.e_p_smoothed_w = self._ep_mean.push(t, e_p)  # Eq. (15)
        self.e_p_ahead_w = self._ep_ahead.push(t, e_p)

        if np.isfinite(thrust) and np.isfinite(voltage_v):
            thrust_s = self._thrust_mean.push(t, float(thrust))
            volt_s = self._volt_mean.push(t, float(voltage_v))
            if battery_valid:
                last = self._rls_last_time_s
                step_s = RLS_FORGETTING_PERIOD_S if last is None else max(t - last, 0.0)
                lam = self.settings.rls_forgetting ** (step_s / RLS_FORGETTING_PERIOD_S)
                self._rls.update([thrust_s, 1.0], volt_s, forgetting=lam)
                if self._rls_first_time_s is None:
                    self._rls_first_time_s = t
                self._rls_last_time_s = t
        rls = self._rls
        delta_max = self.vehicle.margin.delta_t_max
        # Smoothed samples are correlated over the window: its sample count inflates the
        # variance, and the fit waits for two windows of evidence (in seconds, so a faster
        # stream does not make a shorter wait).
        n_window = max(1, len(self._volt_mean))
        evidence_s = 0.0 if self._rls_first_time_s is None else t - self._rls_first_time_s
        if (
            rls.n_updates >= MIN_RLS_UPDATES
            and evidence_s >= 2 * self.settings.rls_smoothing_s
            and rls.theta[0] < 0
            and rls_prediction_std(rls, [delta_max, 1.0]) * np.sqrt(n_window)
            < self.settings.rls_max_std_v
            and self._consistent_with_eq32(rls.theta, delta_max)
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
            e_p_ahead_w=self.e_p_ahead_w,
            alpha=self.alpha.copy(),
            soc_std=self.soc_std,
            soc_cc=self.soc_cc,
            soc_disagreement_growing=self.soc_disagreement_growing,
            battery_model_mismatch=self.battery_model_mismatch,
            pack=self.pack,
        )

    def _consistent_with_eq32(self, theta: FloatArray, delta_max: float) -> bool:
        """Whether the Eq. (33) line at delta_T,max is one Eq. (32) allows.

        Eq. (32), ``V_m = V_b u_d``: at a constant flight condition the motors need the same
        V_m, so the duty rises as V_b falls along the hyperbola ``u_d V_b = V_m``. delta_T is
        the duty or, with a quadratic thrust curve (PX4's ``THR_MDL_FAC`` = 1), about its
        square: ``delta_T V_b^n`` is constant with n in [1, 2]. Any line through data on
        such a convex curve (a secant or a tangent) meets delta_T,max at or below the
        curve's ``V_b (delta_T / delta_T,max)^(1/n)`` from the present smoothed point; n = 2
        gives the highest. A fit above that, by more than the accepted standard error, has
        learnt the load sag of manoeuvres (delta_T up, V_b down by R_i I within a second),
        not the discharge, and would put V_b,min near the present voltage: SoC_min of 0.8
        on a full pack, a false NO-GO.
        """
        v_now, d_now = self._volt_mean.mean, self._thrust_mean.mean
        if not (math.isfinite(v_now) and math.isfinite(d_now) and 0 < d_now <= delta_max):
            # at or beyond delta_T,max already: Eq. (33) is an interpolation, nothing to bound
            return math.isfinite(v_now) and math.isfinite(d_now) and d_now > 0
        v_at_max = float(theta[0]) * delta_max + float(theta[1])
        bound = v_now * math.sqrt(d_now / delta_max) + self.settings.rls_max_std_v
        return v_at_max <= bound

    @property
    def e_p_ahead_window_s(self) -> float:
        """The window of :attr:`OnlineState.e_p_ahead_w` (s of the sample clock)."""
        return self._ep_ahead.window_s

    def observe_mission_item(self, time_s: float, item_index: int) -> None:
        """The vehicle is flying to mission item ``item_index`` (``source_index``) now."""
        if self.timing is not None:
            self.timing.observe(time_s, item_index)

    def predict(
        self,
        v_v_mps: ArrayLike,
        v_h_mps: ArrayLike,
        duration_s: ArrayLike,
        *,
        fallback_power_w: float | None = None,
        energy_required_j: float | None = None,
    ) -> Prediction:
        """E^_R and the margin for the segments ahead (Eqs. (16)-(17), (34)-(39)).

        ``fallback_power_w`` is P_m when nothing is ahead (a manual flight, E^_R = 0);
        by default subsystem 2's hover power with the current e~_p. ``energy_required_j``
        is E^_R already computed for these segments (replay's
        :class:`app.core.power.EnergyToEnd`); the segments then only give the time.
        """
        model = self.vehicle.power_model
        t = np.asarray(duration_s, dtype=float).ravel()
        if energy_required_j is not None:  # computed by the caller for these segments
            e_r = float(energy_required_j)
        else:
            if self.timing is not None:  # the moving segments ahead at the pace flown so far
                t = self.timing.scale(np.ravel(v_v_mps), np.ravel(v_h_mps), t)
            e_r = model.energy_required_j(v_v_mps, v_h_mps, t, self.e_p_ahead_w)
        rest = float(np.sum(t))
        # Subsystem 2 at hover with the current e~_p: P_m of a manual flight and the power
        # of the hover after the segments; evaluated once.
        hover_w = float(model.power_ahead_w([0.0], [0.0], self.e_p_ahead_w)[0])
        if fallback_power_w is None:
            fallback_power_w = hover_w
        p_m = e_r / rest if rest > 0 and e_r > 0 else fallback_power_w
        alpha = self.alpha if np.all(np.isfinite(self.alpha)) else None
        # E_T (Eq. (38)) and the circuit with the pack's capacity and resistance once the
        # flight has determined them weaker than the profile's (app.core.battery.health)
        battery = self.margin_battery
        # V_b,min of Eq. (34) raised by the pack's voltage deficit (app.core.battery.health):
        # the pack reaches the true limit while the profile's circuit still reads the
        # deficit above it, so the model-side limit is max(V_b,s, V_b,delta) + deficit
        deficit = self.margin_voltage_deficit_v
        settings = self.vehicle.margin
        if deficit > 0:
            settings = dataclasses.replace(settings, v_b_s_v=settings.v_b_s_v + deficit)
            if alpha is not None:
                alpha = np.asarray(alpha, dtype=float) + np.array([0.0, deficit])
        m = flight_time_margin(
            battery=battery,
            settings=settings,
            soc0=self.soc,
            energy_required_j=e_r,
            mean_power_w=p_m,
            alpha=alpha,
        )
        # t_m as evaluate gives it before take-off: the rest drawn through the circuit at
        # P_m, then a hover to the first limit (ERRATA 8); Eq. (39) beside it.
        v_d0 = max(self._ekf.v_d_v, 0.0)  # the pack's polarisation now, from the filter
        c = circuit_flight_time_margin(
            battery=battery, settings=self.vehicle.margin, soc0=self.soc,
            energy_required_j=max(e_r, 0.0), mean_power_w=p_m,
            hover_power_w=hover_w if hover_w > 0 else p_m, v_b_min_v=float(m.v_b_min_v),
            v_d0_v=v_d0,
        )  # fmt: skip
        return Prediction(
            hover_after_s=float(c.hover_time_s),
            energy_required_j=float(e_r),
            mean_power_ahead_w=float(p_m),
            soc_final=float(c.soc_final),
            soc_min=float(m.soc_min),
            flight_time_margin_s=float(c.flight_time_margin_s),
            feasible=bool(c.feasible),
            soc_final_eq37=float(m.soc_final),
            flight_time_margin_eq39_s=float(m.flight_time_margin_s),
            hover_power_w=hover_w if hover_w > 0 else p_m,
            v_b_min_v=float(m.v_b_min_v),
            v_d0_v=float(v_d0),
            voltage_deficit_v=float(deficit),
            voltage_deficit_growth_v=float(
                self.pack.deficit_growth_v(self.soc, float(m.soc_min)) if self._apply_pack else 0.0
            ),
        )

    @property
    def margin_voltage_deficit_v(self) -> float:
        """How far the margin raises V_b,min (V): ``PackEstimate.deficit_in_use``; 0 with
        Algorithm 1 as printed or ``pack_health`` off.

        Unlike :attr:`margin_battery`, a battery model that does not describe the pack
        (:attr:`battery_model_mismatch`) does not switch it off: an aged pack under a
        tightly fitted model is such a mismatch (its innovations are many times the fit's
        noise), and a deficit only ever lowers the margin.
        """
        if not self._apply_pack:
            return 0.0
        return self.pack.deficit_in_use

    @property
    def margin_battery(self) -> BatteryModel:
        """The profile's battery as the margin sees the pack (``PackEstimate.margin_battery``)."""
        if not self._apply_pack or self.battery_model_mismatch:
            # a model that does not describe the pack says nothing of its capacity
            return self.vehicle.battery
        return self.pack.margin_battery(self.vehicle.battery)

    # ------------------------------------------------------------------ saved state

    def state_dict(self) -> dict[str, Any]:
        """Everything carried between samples, as a JSON-safe dict (no NaN, no arrays).

        The vehicle profile is not included: :meth:`from_state` is given it again, and
        refuses a state saved for a vehicle of another name.
        """
        rls = self._rls
        return {
            "version": STATE_VERSION,
            "vehicle": self.vehicle.name,
            "sample_period_s": self.sample_period_s,
            "settings": {
                "rls_forgetting": self.settings.rls_forgetting,
                "rls_smoothing_s": self.settings.rls_smoothing_s,
                "rls_max_std_v": self.settings.rls_max_std_v,
                "ekf_noise": _noise_dict(self._ekf.noise),
                "e_p_ahead_s": self.settings.e_p_ahead_s,
                "pack_health": self.settings.pack_health,
            },
            "pack_health": self._pack.state_dict(),
            "ekf": self._ekf.state_dict(),
            "e_p_mean": self._ep_mean.state_dict(),
            "thrust_mean": self._thrust_mean.state_dict(),
            "voltage_mean": self._volt_mean.state_dict(),
            "rls": {
                "theta": [float(v) for v in rls.theta],
                "covariance": [[float(v) for v in row] for row in rls.covariance],
                "n_updates": int(rls.n_updates),
                "residual_variance": float(rls.residual_variance),
                "first_time_s": self._rls_first_time_s,
                "last_time_s": self._rls_last_time_s,
            },
            "last_battery_time_s": self._last_battery_time_s,
            "last_current_a": self._last_current_a,
            "soc": self.soc,
            "soc_cc": self.soc_cc,
            # two flat lists, not pairs: saved every batch, and flat lists are cheap to check
            "disagreement": {
                "times": [t for t, _ in self._disagreement],
                "values": [d for _, d in self._disagreement],
            },
            "soc_disagreement_growing": self.soc_disagreement_growing,
            "e_p_smoothed_w": self.e_p_smoothed_w,
            "e_p_ahead": self._ep_ahead.state_dict(),
            "e_p_ahead_w": self.e_p_ahead_w,
            "alpha": [None if not math.isfinite(a) else float(a) for a in self.alpha],
        }

    @classmethod
    def from_state(cls, vehicle: VehicleProfile, state: dict[str, Any]) -> OnlineEstimator:
        """An estimator that continues exactly where :meth:`state_dict` left off.

        Raises
        ------
        ValueError
            A state of another version or saved for a vehicle of another name.
        """
        if state.get("version") not in (3, STATE_VERSION):
            raise ValueError(
                f"online estimator state version {state.get('version')!r}, expected {STATE_VERSION}"
            )
        if state.get("vehicle") != vehicle.name:
            raise ValueError(
                f"online estimator state was saved for vehicle {state.get('vehicle')!r}, "
                f"not {vehicle.name!r}"
            )
        st = state["settings"]
        settings = OnlineSettings(
            rls_forgetting=float(st["rls_forgetting"]),
            rls_smoothing_s=float(st["rls_smoothing_s"]),
            rls_max_std_v=float(st["rls_max_std_v"]),
            ekf_noise=EkfNoise(**st["ekf_noise"]),
            e_p_ahead_s=float(st["e_p_ahead_s"]),
            pack_health=bool(st.get("pack_health", False)),
        )
        est = cls(
            vehicle,
            sample_period_s=float(state["sample_period_s"]),
            soc0=float(state["soc"]),
            settings=settings,
        )
        est._ekf.load_state(state["ekf"])
        if state.get("pack_health") is not None:
            est._pack.load_state(state["pack_health"])
        else:  # version 3: nothing counted yet; the capacity line starts from here
            est._pack = est._new_pack_health(est._ekf.soc)
        est._ep_mean = TrailingMean.from_state(state["e_p_mean"])
        est._thrust_mean = TrailingMean.from_state(state["thrust_mean"])
        est._volt_mean = TrailingMean.from_state(state["voltage_mean"])
        r = state["rls"]
        est._rls.theta = np.asarray(r["theta"], dtype=float)
        est._rls.covariance = np.asarray(r["covariance"], dtype=float)
        est._rls.n_updates = int(r["n_updates"])
        est._rls.residual_variance = float(r["residual_variance"])
        first = r["first_time_s"]
        est._rls_first_time_s = None if first is None else float(first)
        last_rls = r["last_time_s"]
        est._rls_last_time_s = None if last_rls is None else float(last_rls)
        last_t, last_i = state["last_battery_time_s"], state["last_current_a"]
        est._last_battery_time_s = None if last_t is None else float(last_t)
        est._last_current_a = None if last_i is None else float(last_i)
        est.soc = float(state["soc"])
        est.soc_cc = float(state["soc_cc"])
        dis = state["disagreement"]
        est._disagreement = deque(
            (float(t), float(d)) for t, d in zip(dis["times"], dis["values"], strict=True)
        )
        est.soc_disagreement_growing = bool(state["soc_disagreement_growing"])
        est.e_p_smoothed_w = float(state["e_p_smoothed_w"])
        est._ep_ahead = TrailingMean.from_state(state["e_p_ahead"])
        est.e_p_ahead_w = float(state["e_p_ahead_w"])
        est.alpha = np.array(
            [np.nan if a is None else float(a) for a in state["alpha"]], dtype=float
        )
        return est


def _noise_dict(noise: EkfNoise) -> dict[str, float | None]:
    out = dataclasses.asdict(noise)
    # JSON has no infinity: an open gate is saved as a very large one.
    if not math.isfinite(out["gate_sigma"]):
        out["gate_sigma"] = 1e300
    return out
