"""The pack's capacity and resistance estimated in flight, each with its uncertainty.

Beyond the paper, whose E_T (Eq. (38)) and battery circuit (Eqs. (20)-(23)) are the
profile's: a pack that has aged since it was tested (80-85 % of its capacity, 1.5 times its
resistance) has less energy and sags more, and a margin computed with the profile's pack is
optimistic by minutes (issue 18: sim ``--aged-pack`` gave t_m 515 s at landing against a
true 235.5 s). Two estimates, fed one battery sample at a time by
:class:`app.core.online.OnlineEstimator`:

* **Resistance, from voltage sag against current steps** (as autopilots estimate it, e.g.
  PX4's battery resistance estimate): between two samples at most ``STEP_MAX_DT_S`` apart
  whose current changed by a step (at least ``STEP_MIN_C`` C), the OCV and the polarisation
  have hardly moved, so ``-dV = R dI``. The factor is the least-squares slope through the
  origin of ``-dV`` on ``rho R_i dI``, with ``R_i`` the model's at the present SoC (its
  resistance table) and ``rho`` the step resistance of the battery's own test over its
  fitted ``R_i`` (:func:`app.core.battery.initial.step_resistance_ratio`; 1 for the paper's
  tables, whose test is not known): 1 on the pack that was tested. Its standard error is the
  residual scatter over ``sqrt(sum (rho R_i dI)^2)``.
* **Capacity, from coulomb counting against the OCV path.** At every sample the voltage
  alone gives a SoC: ``OCV = V + R_i I + V_d`` (``R_i`` with the resistance factor once it is
  determined, ``V_d`` the filter's) through the increasing OCV table
  (:class:`app.core.battery.ocv.MonotoneOcv`). Against the charge counted ``q`` (Ah) it
  falls as ``SoC_v = a - q / Q`` with ``Q`` the pack's capacity: a weighted least-squares
  line. Its intercept is free: an R_i that is wrong by ``dR`` shifts every SoC_v at a
  steady current by the same ``dR I / slope``, which moves the intercept, not the slope (the
  rested start is therefore not a point of the line: it has no ``R_i I`` in it). The weight
  of a sample is ``1 / sigma^2`` with ``sigma`` the model's voltage error (its OCV error, the
  filter's doubt of V_d, and ``rel R_i (I - I_mean)``, the part of the R_i doubt that the
  intercept does not absorb) over the OCV slope, and, because
  that error is correlated over ``tau_c`` (120 s fitted, 600 s not,
  :func:`app.core.battery.ekf.robust_noise`), a sample counts for ``dt / tau_c`` of one.
  Samples where the table is flat (less than ``MIN_SLOPE_V_PER_CELL``) carry nothing.

* **Voltage deficit along the coulomb path from the start** (what the margin acts on). From
  the start (the rested voltage, ``soc0`` and the polarisation ``v_d0_v``) the charge counted
  gives ``SoC_cc = soc0 - q / C_T`` (Eq. (21)) and the profile's own circuit, driven by the
  measured current, predicts ``V_model = OCV(SoC_cc) - R_i I - V_d`` (Eqs. (20)-(23), its
  ``V_d`` integrated here, not the filter's, which absorbs model errors). The deficit is
  ``V_model - V``, averaged over ``DEFICIT_WINDOW_S`` (an exponential mean) of samples under
  load (at least ``DEFICIT_MIN_C`` C). It starts at 0 by construction (the start is read from
  the same table) and grows when the pack has less capacity (its OCV falls faster than the
  charge counted says) or more resistance, fast or slow (it sags more than the circuit
  says), whichever it is: both bring V_b,min closer. Measured on the simulator with the
  paper's tables (``bench_live_truth``): a fresh pack -0.15 to -0.28 V (it sags less than the
  paper's circuit), the aged one (85 % capacity, 1.5x resistance) +0.10 V at take-off, +0.25 V
  after 60 s, +0.45 V after 240 s. It is *determined* after ``DEFICIT_MIN_S`` s under load.
  It grows as a weaker pack drains (the capacity part with the charge drawn, the slow
  polarisation as it builds, the resistance toward empty), so its growth per unit of SoC
  drawn, the slope of a least-squares line of the loaded samples' deficit on
  ``soc0 - SoC_cc``, is kept too (``voltage_deficit_slope_v``, once ``DEFICIT_MIN_SPAN``
  of SoC has been drawn under load): the pessimistic edge of the margin extrapolates the
  deficit along it to where the margin ends (:meth:`PackEstimate.deficit_growth_v`).

An estimate is *determined* once its standard error is at most ``DETERMINED_STD`` of the
profile's value (and, for the capacity, ``MIN_COUNTED_FRACTION`` of the profile's
capacity has been counted). The pack is *weaker than its profile* when a determined resistance is
above ``1 + max(WEAKER_RESISTANCE, 2 sigma)`` of the profile's, or a determined voltage deficit
is above ``max(WEAKER_DEFICIT_V_PER_CELL per cell, 2 sigma)`` of the model's voltage error.

In the margin (:meth:`PackEstimate.margin_battery`, :attr:`PackEstimate.deficit_in_use`): a
determined resistance above the profile's scales R_i and R_d, and a determined positive
deficit raises V_b,min by itself (the pack reaches the true V_b,min when the profile's
circuit still reads the deficit above it; the ``battery_voltage`` source of the band is the
doubt around it). A pack that reads better than its profile is left at the profile.

The capacity *factor* is not acted on. The capacity line is biased where the circuit misses a
slow polarisation: read through a fitted 1-RC model, the simulator's fresh 2-RC packs give
0.84-1.01 of their capacity (median 0.86 on the paper hexarotor's pack, 0.92 on population
vehicles, ``bench_soc_matrix --issue18``), as low as an aged pack's 0.85, and its standard
error does not show that bias. It is reported (``capacity_factor``, ``capacity_determined``)
and not used in E_T until a circuit that follows the slow polarisation removes the bias;
``CAPACITY_IN_MARGIN`` says so in one place. A capacity fade still reaches the margin
through the deficit, which needs no slope fitted.

The estimates need a model of the pack's OCV shape: with a model not fitted to the pack
(the paper's tables on another pack) the OCV error is 30 mV per cell, correlated over the
whole flight, and the capacity is rarely determined in one flight; the resistance, which
needs no OCV, is.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from app.core.battery.initial import step_resistance_ratio
from app.core.battery.model import BatteryModel
from app.core.battery.ocv import MonotoneOcv

STEP_MAX_DT_S = 0.5
STEP_MIN_C = 0.5
"""A current step of at least half the capacity's 1C current (2 A on a 4 Ah pack)."""
STEP_MIN_COUNT = 10
DETERMINED_STD = 0.05
"""A factor is determined once its standard error is at most this (5 % of the profile's)."""
MIN_COUNTED_FRACTION = 0.1
MIN_SLOPE_V_PER_CELL = 0.1
WEAKER_CAPACITY = 0.05
CAPACITY_IN_MARGIN = False
"""Whether a determined capacity is used in E_T and the flag (module docstring: not yet)."""
WEAKER_RESISTANCE = 0.15
DEFICIT_WINDOW_S = 30.0
"""Time constant of the deficit's exponential mean (s of loaded samples)."""
DEFICIT_MIN_C = 1.0
"""A sample is under load from 1C (4 A on a 4 Ah pack; a multirotor hovers at several C)."""
DEFICIT_MIN_S = 10.0
DEFICIT_MAX_DT_S = 5.0
"""A gap in the samples counts for at most this in the mean and the loaded time."""
WEAKER_DEFICIT_V_PER_CELL = 0.03
DEFICIT_MIN_SPAN = 0.05
"""The deficit's slope is used once this much SoC has been drawn under load."""


@dataclass(frozen=True)
class PackEstimate:
    """The pack as estimated so far.

    Attributes
    ----------
    capacity_factor, capacity_factor_std : float
        Capacity over the profile's (NaN before there is a line to fit).
    capacity_determined : bool
    resistance_factor, resistance_factor_std : float
        Step resistance over the profile's ``R_i`` (NaN before the first step).
    resistance_determined : bool
    voltage_deficit_v : float
        The profile's circuit voltage along the coulomb path minus the measured one (V;
        positive: the pack is lower than the profile says; NaN before a sample under load).
    voltage_deficit_determined : bool
    voltage_deficit_slope_v : float
        The deficit's growth per unit of SoC drawn (V; NaN until ``DEFICIT_MIN_SPAN``).
    pack_weaker : bool
        Weaker than its profile (module docstring).
    """

    capacity_factor: float = math.nan
    capacity_factor_std: float = math.nan
    capacity_determined: bool = False
    resistance_factor: float = math.nan
    resistance_factor_std: float = math.nan
    resistance_determined: bool = False
    voltage_deficit_v: float = math.nan
    voltage_deficit_determined: bool = False
    voltage_deficit_slope_v: float = math.nan
    pack_weaker: bool = False

    @property
    def capacity_in_use(self) -> float:
        """The factor the filter counts charge with: the estimate once determined, else 1."""
        return self.capacity_factor if self.capacity_determined else 1.0

    @property
    def resistance_in_use(self) -> float:
        return self.resistance_factor if self.resistance_determined else 1.0

    @property
    def deficit_in_use(self) -> float:
        """How far (V) the margin raises V_b,min: a determined positive deficit, else 0."""
        d = self.voltage_deficit_v
        return max(d, 0.0) if self.voltage_deficit_determined and math.isfinite(d) else 0.0

    def deficit_growth_v(self, soc_now: float, soc_end: float) -> float:
        """How much more the margin's deficit is expected to be at ``soc_end`` (V, >= 0).

        The deficit now extrapolated along its slope (module docstring) over the SoC still
        to be drawn, less what is in use now (:attr:`deficit_in_use`), for a pack already
        seen below its profile (a determined positive deficit): a fresh pack that sags less
        than the profile's circuit while its slow polarisation builds adds nothing (the
        first minute's slope of the paper hexarotor's fresh pack, extrapolated, took the
        pessimistic edge from 321 s to 163 s); what the pessimistic edge of the margin adds
        to V_b,min.
        """
        k, d = self.voltage_deficit_slope_v, self.voltage_deficit_v
        if not (self.deficit_in_use > 0 and math.isfinite(k) and k > 0):
            return 0.0
        at_end = d + k * max(soc_now - soc_end, 0.0)
        return max(at_end, 0.0) - self.deficit_in_use

    def margin_battery(self, battery: BatteryModel) -> BatteryModel:
        """``battery`` as the margin should see the pack: never better than the profile.

        A determined resistance above the profile's scales R_i and R_d (V_b on the circuit,
        V_b,min); with ``CAPACITY_IN_MARGIN`` a determined capacity below it would scale Q_B
        (E_T of Eq. (38)) and C_T.
        A pack that looks better than its profile is left at the profile (the decision is at
        the pessimistic edge).
        """
        c = min(self.capacity_in_use, 1.0) if CAPACITY_IN_MARGIN else 1.0
        r = max(self.resistance_in_use, 1.0)
        if c == 1.0 and r == 1.0:
            return battery
        e = battery.ecm
        ecm = type(e)(
            r_i_ohm=e.r_i_ohm * r, r_d_ohm=e.r_d_ohm * r, c_d_f=e.c_d_f / r, c_t_f=e.c_t_f * c
        )
        return dataclasses.replace(battery, capacity_ah=battery.capacity_ah * c, ecm=ecm)


class PackHealth:
    """Capacity and resistance of the pack from the samples of one flight (module docstring).

    Parameters
    ----------
    battery : BatteryModel
        The profile's.
    soc0, soc0_std : float
        The start (rested voltage) and its doubt: the first point of the capacity line.
    model_voltage_std_v : float
        The model's OCV error (V, 1 sigma).
    resistance_rel_std : float
        The profile's R_i doubt (relative).
    error_time_s : float
        Correlation time of the model error.
    v_d0_v : float
        The polarisation at the start (the deficit's circuit starts there).
    """

    def __init__(
        self,
        battery: BatteryModel,
        *,
        soc0: float,
        soc0_std: float,
        model_voltage_std_v: float,
        resistance_rel_std: float,
        error_time_s: float,
        v_d0_v: float = 0.0,
    ) -> None:
        self.battery = battery
        self._table = MonotoneOcv.from_model(battery.ocv_of_soc)
        self._rho = step_resistance_ratio(battery)
        self.model_voltage_std_v = float(model_voltage_std_v)
        self.resistance_rel_std = float(resistance_rel_std)
        self.error_time_s = max(float(error_time_s), 1e-9)
        # capacity line: sums of w, w q, w q^2, w y, w q y, w I (the mean current), w y^2 and
        # the effective sample count (sum of dt / tau_c)
        self._c = [0.0] * 8
        self.soc0, self.soc0_std = float(soc0), float(soc0_std)
        self._r = [0.0, 0.0, 0.0, 0]  # resistance: sum x^2, x y, y^2, n
        self._last: tuple[float, float, float] | None = None  # time, current, voltage
        self.charge_ah = 0.0
        # the deficit: the profile's V_d along the path, its exponential mean, loaded seconds
        self._vd_model = float(v_d0_v)
        self._c_t_f = battery.ecm.c_t_f
        self._deficit = [math.nan, 0.0]
        # the deficit's line on the SoC drawn: sums of w, w x, w x^2, w d, w x d (w = dt)
        self._dl = [0.0] * 5
        self.estimate = PackEstimate()

    def update(
        self, time_s: float, current_a: float, voltage_v: float, *, soc: float, v_d_v: float,
        v_d_var: float, innovation_var_v2: float = 0.0,
    ) -> PackEstimate:  # fmt: skip
        """One battery sample (discharge positive), with the filter's SoC and ``V_d``.

        ``innovation_var_v2`` (the filter's mean squared innovation) is accepted for the
        record but not used: it also grows when the capacity is wrong, which is what the
        line is to find.
        """
        b = self.battery
        g = 1.0 if b.resistance_scale is None else float(b.resistance_scale(soc))
        r_i = b.ecm.r_i_ohm * g
        dt = 0.0
        if self._last is not None:
            t0, i0, v0 = self._last
            dt = time_s - t0
            self.charge_ah += i0 * max(dt, 0.0) / 3600.0
            di = current_a - i0
            if 0 < dt <= STEP_MAX_DT_S and abs(di) >= STEP_MIN_C * b.capacity_ah:
                x, y = self._rho * r_i * di, -(voltage_v - v0)
                r = self._r
                r[0] += x * x
                r[1] += x * y
                r[2] += y * y
                r[3] += 1
        self._track_deficit(dt, current_a, voltage_v)
        self._last = (float(time_s), float(current_a), float(voltage_v))
        k_r = self._resistance()
        if dt > 0:
            rel = self.resistance_rel_std if not self.estimate.resistance_determined else (
                self.estimate.resistance_factor_std / max(self.estimate.resistance_factor, 1e-9)
            )  # fmt: skip
            k_use = k_r if self.estimate.resistance_determined else 1.0
            ocv = voltage_v + k_use * r_i * current_a + v_d_v
            soc_v = self._table.soc_at(ocv)
            _, slope = self._table.value_and_slope(soc_v)
            if slope >= MIN_SLOPE_V_PER_CELL * b.cells_series and 0.0 < soc_v < 1.0:
                c = self._c
                i_mean = c[5] / c[0] if c[0] > 0 else current_a
                di_mean = current_a - i_mean
                var_v = self.model_voltage_std_v**2 + (rel * r_i * di_mean) ** 2 + v_d_var
                share = min(dt, self.error_time_s) / self.error_time_s
                w = share * slope**2 / var_v
                q = self.charge_ah
                c[5] += w * current_a
                c[0] += w
                c[1] += w * q
                c[2] += w * q * q
                c[3] += w * soc_v
                c[4] += w * q * soc_v
                c[6] += w * soc_v * soc_v
                c[7] += share
        self._capacity()
        return self.estimate

    def _track_deficit(self, dt: float, current_a: float, voltage_v: float) -> None:
        """The deficit after this sample (module docstring); ``dt`` since the previous one."""
        b, e = self.battery, self.battery.ecm
        soc_cc = min(max(self.soc0 - self.charge_ah * 3600.0 / self._c_t_f, 0.0), 1.0)  # Eq. (21)
        g = 1.0 if b.resistance_scale is None else float(b.resistance_scale(soc_cc))
        if dt > 0 and self._last is not None:
            # Eq. (22) discretised exactly, with the previous sample's current (Eq. (24))
            a = math.exp(-dt / max(e.r_d_ohm * e.c_d_f, 1e-9))
            self._vd_model = self._vd_model * a + e.r_d_ohm * g * self._last[1] * (1.0 - a)
        if current_a < DEFICIT_MIN_C * b.capacity_ah or not dt > 0:
            return
        v_model = float(b.ocv_of_soc(soc_cc)) - e.r_i_ohm * g * current_a - self._vd_model
        d = v_model - voltage_v
        mean, loaded_s = self._deficit
        step_s = min(dt, DEFICIT_MAX_DT_S)
        w = 1.0 - math.exp(-step_s / DEFICIT_WINDOW_S)
        mean = d if not math.isfinite(mean) else mean + w * (d - mean)
        self._deficit = [mean, loaded_s + step_s]
        x = self.soc0 - soc_cc
        dl = self._dl
        dl[0] += step_s
        dl[1] += step_s * x
        dl[2] += step_s * x * x
        dl[3] += step_s * d
        dl[4] += step_s * x * d
        self.estimate = _replace(
            self.estimate, voltage_deficit_v=mean,
            voltage_deficit_determined=bool(loaded_s + step_s >= DEFICIT_MIN_S),
            voltage_deficit_slope_v=self._deficit_slope(),
        )  # fmt: skip

    def _deficit_slope(self) -> float:
        """The slope of the deficit on the SoC drawn (V per unit SoC), NaN while too short."""
        w, wx, wxx, wd, wxd = self._dl
        if w <= 0:
            return math.nan
        var_x = wxx / w - (wx / w) ** 2
        # the span drawn under load: a uniform draw over a span L has a variance L^2 / 12
        if var_x <= DEFICIT_MIN_SPAN**2 / 12.0:
            return math.nan
        return (wxd / w - (wx / w) * (wd / w)) / var_x

    def _resistance(self) -> float:
        sxx, sxy, syy, n = self._r
        if n < 2 or sxx <= 0:
            return math.nan
        k = sxy / sxx
        var = max(syy - sxy * sxy / sxx, 0.0) / (n - 1)
        std = math.sqrt(var / sxx)
        determined = n >= STEP_MIN_COUNT and k > 0 and std <= DETERMINED_STD
        self.estimate = _replace(
            self.estimate, resistance_factor=k, resistance_factor_std=std,
            resistance_determined=determined,
        )  # fmt: skip
        return k

    def _capacity(self) -> None:
        w, wq, wqq, wy, wqy, _, wyy, n_eff = self._c
        # y = a - b q: normal equations [[w, -wq], [-wq, wqq]] [a, b] = [wy, -wqy]
        det = w * wqq - wq * wq
        q_model = self.battery.capacity_ah
        if det <= 0 or self.charge_ah <= 0:
            self._flag(self.estimate)
            return
        b = (w * -wqy + wq * wy) / det  # Cramer's rule for the second unknown
        a = (wy * wqq - wq * wqy) / det
        # the scatter about the line beyond what the weights allow (reduced chi-square over
        # the effective samples) widens the slope's doubt: a model error the fit statistics
        # do not show
        chi2 = wyy - 2 * a * wy + 2 * b * wqy + a * a * w - 2 * a * b * wq + b * b * wqq
        var_b = (w / det) * max(1.0, max(chi2, 0.0) / max(n_eff - 2.0, 1.0))
        factor, std = math.nan, math.nan
        if b > 0:
            factor = 1.0 / (b * q_model)
            std = factor * math.sqrt(var_b) / b
        determined = (
            math.isfinite(factor)
            and self.charge_ah >= MIN_COUNTED_FRACTION * q_model
            and std <= DETERMINED_STD
        )
        est = _replace(
            self.estimate, capacity_factor=factor, capacity_factor_std=std,
            capacity_determined=determined,
        )  # fmt: skip
        self._flag(est)

    def _flag(self, est: PackEstimate) -> None:
        """``est`` with ``pack_weaker`` set (module docstring) becomes the estimate."""
        cells = self.battery.cells_series
        weaker = (
            (
                CAPACITY_IN_MARGIN
                and est.capacity_determined
                and est.capacity_factor < 1.0 - max(WEAKER_CAPACITY, 2 * est.capacity_factor_std)
            )
            or (
                est.resistance_determined
                and est.resistance_factor
                > 1.0 + max(WEAKER_RESISTANCE, 2 * est.resistance_factor_std)
            )
            or (
                est.voltage_deficit_determined
                and est.voltage_deficit_v
                > max(WEAKER_DEFICIT_V_PER_CELL * cells, 2 * self.model_voltage_std_v)
            )
        )
        self.estimate = _replace(est, pack_weaker=bool(weaker))

    def state_dict(self) -> dict[str, Any]:
        e = self.estimate
        return {
            "c": list(self._c),
            "r": [float(x) for x in self._r[:3]] + [int(self._r[3])],
            "last": None if self._last is None else list(self._last),
            "charge_ah": self.charge_ah,
            "model_voltage_std_v": self.model_voltage_std_v,
            "resistance_rel_std": self.resistance_rel_std,
            "error_time_s": self.error_time_s,
            "pack_weaker": e.pack_weaker,
            "soc0": self.soc0,
            "vd_model": self._vd_model,
            "deficit": [None if not math.isfinite(x) else float(x) for x in self._deficit],
            "deficit_line": list(self._dl),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self._c = [float(x) for x in state["c"]]
        r = state["r"]
        self._r = [float(r[0]), float(r[1]), float(r[2]), int(r[3])]
        last = state["last"]
        self._last = None if last is None else (float(last[0]), float(last[1]), float(last[2]))
        self.charge_ah = float(state["charge_ah"])
        # a state saved before the deficit: it starts from this sample's charge at V_d = 0
        self.soc0 = float(state.get("soc0", self.soc0 + self.charge_ah * 3600.0 / self._c_t_f))
        self._vd_model = float(state.get("vd_model", 0.0))
        mean, loaded_s = state.get("deficit", [None, 0.0])
        self._deficit = [math.nan if mean is None else float(mean), float(loaded_s)]
        self._dl = [float(x) for x in state.get("deficit_line", [0.0] * 5)]
        self.estimate = PackEstimate(
            voltage_deficit_v=self._deficit[0],
            voltage_deficit_determined=bool(self._deficit[1] >= DEFICIT_MIN_S),
            voltage_deficit_slope_v=self._deficit_slope(),
        )
        self._resistance()
        self._capacity()


def _replace(e: PackEstimate, **kw: Any) -> PackEstimate:
    return dataclasses.replace(e, **kw)
