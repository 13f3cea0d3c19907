"""What a flight flew, from its samples: the truth a pre-flight prediction is judged by.

* **Energy** ``E = int V I dt`` (trapezoid over consecutive battery samples) from the first
  to the last airborne sample: the measured counterpart of the pre-flight ``E_R`` of
  Eq. (17).
* **Flight time**: first take-off to last touchdown (the mission time ``T`` of Eq. (17)).
* **Margin left at landing**: the pack's state at touchdown is the start SoC less the
  charge drawn (coulomb counting, Eq. (21)); from there a hover on the battery circuit to
  the first limit (V_b,min of Eq. (34), SoC_s), as
  :func:`app.core.margin.hover_time_to_limit_s` flies the margin of a pre-flight check
  (ERRATA 8). The polarisation at touchdown is taken at its steady state for the hover
  current, ``V_d = R_d I`` (the pack was just flying), not rested.

Comparing: ``error = predicted - flown`` (positive: the prediction said more than there
was). For energy and time the prediction is *optimistic* when it under-estimates what the
flight needed; for the margin when it said more margin than was left. A prediction's band
``[pessimistic, optimistic]`` holds the truth or misses it on one side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from app.core.margin import flight_time_margin, hover_time_to_limit_s
from app.core.vehicle import VehicleProfile

MIN_HOVER_SAMPLES = 10
HOVER_H_MPS = 0.5
HOVER_V_MPS = 0.3


@dataclass(frozen=True)
class Flown:
    """:func:`flown_summary`: what was flown, with units in the names."""

    energy_j: float
    flight_time_s: float
    mean_power_w: float
    soc0: float
    soc_landing: float
    hover_power_w: float
    hover_power_source: str  # "measured hover", "power model + ...", "power model"
    margin_left_s: float
    takeoff_time_s: float
    landing_time_s: float

    def to_dict(self) -> dict[str, Any]:
        return {
            k: v if isinstance(v := getattr(self, k), str) else _num(v)
            for k in self.__dataclass_fields__
        }


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def flown_summary(
    vehicle: VehicleProfile,
    *,
    time_s: ArrayLike,
    voltage_v: ArrayLike,
    current_a: ArrayLike,
    battery_valid: ArrayLike,
    in_air: ArrayLike,
    soc0: float,
    v_v_mps: ArrayLike | None = None,
    v_h_mps: ArrayLike | None = None,
) -> Flown | None:
    """What was flown (module docstring); ``None`` without an airborne stretch.

    Parameters
    ----------
    time_s, voltage_v, current_a, battery_valid, in_air : array_like, shape (N,)
        Samples in order; NaN voltage/current or ``battery_valid`` false: no measurement.
    soc0 : float
        SoC at the first sample (the flight's start SoC).
    v_v_mps, v_h_mps : array_like, shape (N,), optional
        Velocities (NED) to find the hovering samples; without them the model's hover.
    """
    t = np.asarray(time_s, dtype=float).ravel()
    v = np.asarray(voltage_v, dtype=float).ravel()
    i = np.asarray(current_a, dtype=float).ravel()
    ok = np.asarray(battery_valid, dtype=bool).ravel() & np.isfinite(v) & np.isfinite(i)
    air = np.flatnonzero(np.asarray(in_air, dtype=bool).ravel())
    if air.size < 2:
        return None
    lo, hi = int(air[0]), int(air[-1])
    t_off, t_land = float(t[lo]), float(t[hi])
    if not t_land > t_off:
        return None
    battery = vehicle.battery
    # charge and energy between consecutive measurements (the current held between
    # samples that carried none); energy only inside the airborne stretch
    k = np.flatnonzero(ok)
    energy_j = 0.0
    charge_c = 0.0
    if k.size >= 2:
        tk, vk, ik = t[k], v[k], i[k]
        dt = np.diff(tk)
        charge_c = float(np.sum(0.5 * (ik[1:] + ik[:-1]) * dt * (tk[1:] <= t_land)))
        p = vk * ik
        in_flight = (tk[:-1] >= t_off) & (tk[1:] <= t_land)
        energy_j = float(np.sum(0.5 * (p[1:] + p[:-1]) * dt * in_flight))
    flight_time_s = t_land - t_off
    soc_landing = float(soc0) - charge_c / battery.ecm.c_t_f
    model = vehicle.power_model
    hover_w = float(model.power_ahead_w([0.0], [0.0], 0.0)[0])
    source = "power model"
    if v_v_mps is not None and v_h_mps is not None:
        vv = np.asarray(v_v_mps, dtype=float).ravel()
        vh = np.asarray(v_h_mps, dtype=float).ravel()
        airborne = np.zeros(t.size, dtype=bool)
        airborne[lo : hi + 1] = True
        flying = ok & airborne & np.isfinite(vv) & np.isfinite(vh)
        hovering = flying & (np.abs(vh) < HOVER_H_MPS) & (np.abs(vv) < HOVER_V_MPS)
        if np.count_nonzero(hovering) >= MIN_HOVER_SAMPLES:
            measured = float(np.median(v[hovering] * i[hovering]))
            if measured > 0:
                hover_w, source = measured, "measured hover"
        elif np.count_nonzero(flying) >= MIN_HOVER_SAMPLES:
            # too little hover flown: the model's hover with the flight's mean error
            # (e_p of Eq. (14) averaged over the flight), as subsystem 2 predicts it
            e_p = float(np.mean(v[flying] * i[flying] - model.power_now_w(vv[flying], vh[flying])))
            corrected = float(model.power_ahead_w([0.0], [0.0], e_p)[0])
            if corrected > 0:
                hover_w, source = corrected, "power model + the flight's mean error"
    margin_left_s = math.nan
    if hover_w > 0 and math.isfinite(soc_landing):
        alpha = vehicle.thrust_voltage_alpha
        m = flight_time_margin(
            battery=battery, settings=vehicle.margin, soc0=soc_landing, energy_required_j=0.0,
            mean_power_w=hover_w, alpha=None if alpha is None else np.asarray(alpha),
        )  # fmt: skip
        v_b_min = float(np.ravel(m.v_b_min_v)[0])
        v_land = float(v[k[-1]]) if k.size else battery.nominal_voltage_v
        v_d0 = battery.ecm.r_d_ohm * hover_w / max(v_land, 1e-3)
        hover = hover_time_to_limit_s(
            battery=battery, settings=vehicle.margin, soc_start=soc_landing,
            power_w=hover_w, v_b_min_v=v_b_min, v_d0_v=v_d0,
        )  # fmt: skip
        margin_left_s = float(hover)
    return Flown(
        energy_j=energy_j,
        flight_time_s=flight_time_s,
        mean_power_w=energy_j / flight_time_s,
        soc0=float(soc0),
        soc_landing=soc_landing,
        hover_power_w=hover_w,
        hover_power_source=source,
        margin_left_s=margin_left_s,
        takeoff_time_s=t_off,
        landing_time_s=t_land,
    )


@dataclass(frozen=True)
class Judged:
    """One predicted figure against the flown one."""

    predicted: float
    flown: float
    error: float  # predicted - flown, in the figure's unit
    error_pct: float  # of the flown figure
    band: tuple[float, float] | None  # (pessimistic, optimistic)
    inside_band: bool | None
    side: str  # "optimistic", "pessimistic" or "exact"

    def to_dict(self, unit: str) -> dict[str, Any]:
        return {
            f"predicted_{unit}": _num(self.predicted),
            f"flown_{unit}": _num(self.flown),
            f"error_{unit}": _num(self.error),
            "error_pct": _num(self.error_pct),
            f"band_{unit}": None if self.band is None else [_num(b) for b in self.band],
            "inside_band": self.inside_band,
            "side": self.side,
        }


def judge(
    predicted: float,
    flown: float,
    *,
    band: tuple[float, float] | None = None,
    optimistic_when_above: bool,
) -> Judged:
    """``predicted`` against ``flown``: the error, inside the band, which side it errs on.

    ``optimistic_when_above``: a margin over-stated is optimistic (True); an energy or a
    time under-stated is (False). The band is ``(low, high)`` in any order.
    """
    error = float(predicted) - float(flown)
    pct = 100.0 * error / abs(flown) if flown != 0 and math.isfinite(flown) else math.nan
    if error == 0:
        side = "exact"
    elif (error > 0) == optimistic_when_above:
        side = "optimistic"
    else:
        side = "pessimistic"
    inside = None
    if band is not None and all(math.isfinite(b) for b in band):
        lo, hi = min(band), max(band)
        inside = bool(lo <= flown <= hi)
    return Judged(
        predicted=float(predicted), flown=float(flown), error=error, error_pct=pct,
        band=band, inside_band=inside, side=side,
    )  # fmt: skip
