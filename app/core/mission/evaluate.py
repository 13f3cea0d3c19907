"""Go/no-go for a mission: energy required (Eq. 17), SoC at the end, margin (Eqs. 34-39).

Beyond the paper:

* **Uncertainty band.** The energy of a mission is a sum over its duration T, so its error
  is T times the error of the mean power over T. A power model trained by FlightMargin
  records, from its validation flights, the RMS of the mean residual (measured minus
  predicted power) over windows of 1 s to 600 s (``validation["window_mean_error"]``,
  see :func:`app.core.power_training.window_error_statistics`); noise averages out in
  long windows, slow errors (wind, payload, a colder pack) do not. The band is
  ``E_R + T * [min(0, b - k r_T), max(0, b + k r_T)]`` with bias ``b``, ``k = 1.96`` and
  ``r_T`` the windowed RMS interpolated at T (held at the longest window beyond it; only
  windows of at least ``MIN_WINDOW_BLOCKS`` blocks count).
  A model with only per-sample statistics uses their standard deviation as ``r_T``
  (conservative: as if every error were slow). A model with no validation data (the
  paper's published profile) uses ``+/- DEFAULT_RELATIVE_POWER_ERROR`` of the mean power
  instead: the paper's worst reported energy error is 2 % of the mission time, widened
  to 5 % for a vehicle that is not the paper's own. The power and time parts of the E_R
  band are independent and add in quadrature.
* **Flight time.** The velocity profile flies the vehicle's fitted flight model
  (:mod:`app.core.mission.flight_model`) when the profile has one, else the PX4-like
  model. A mission's time error adds ``P_m dT`` to the energy band: with a fitted model
  its per-flight errors ``e = (flown - predicted) / flown`` split by sign (RMS of the
  positive parts for the long side, of the negative parts for the short side, each at
  least ``TIME_ERROR_FLOOR_REL``; ``flown = T / (1 - 1.96 s)``); without,
  ``dT`` from ``-DEFAULT_TIME_BAND_REL[0] T`` to ``+DEFAULT_TIME_BAND_REL[1] T``: the
  PX4-like profile was within +/-2 % of the PX4-like simulator's flights, but an unseen
  ArduCopter-like vehicle flew the same missions 12 % longer (issue 9) and the project's
  ArduPilot-like navigator 19-24 % longer, while no vehicle flew them more than ~3 %
  faster; so -5 % / +25 %, wider on the optimistic side of time. ``mission_time_band_s``
  and ``flight_model`` (fitted or not, and the note) are in the result.
* **t_m on the battery circuit, its band and the verdict** (ERRATA 8, issue 9). Eqs.
  (37)-(39) draw E_R at V_nom and spend the rest at P_m down to SoC_min: optimistic (on
  simulated vehicles +65 s median, in every case, with the true energy). ``t_m`` is
  :func:`app.core.margin.circuit_flight_time_margin` (the mission at P_m through the
  1-RC circuit, then a hover at subsystem 2's hover power to V_b,min or SoC_s), Eq. (39)
  beside it. The band propagates the stated error sources through the same circuit
  (:func:`circuit_margin_band`: power model, flight time, battery voltage, SoC_0;
  quadrature), and the go/no-go is taken at its pessimistic edge.
* **Return reserve.** From the end of every leg: the energy to RTL from there (climb to
  RTL_RETURN_ALT unless near home, fly home at the vehicle's cruise speed, descend and
  land), each part a stop-to-stop leg of the same velocity model. The point of no return
  is the last leg end, in flight order, before the first one from which the energy used
  so far plus the reserve would take the SoC below SoC_min.
* **Mission time and extra hover time**: ``(SoC_f - SoC_min) E_T / P_hover`` with
  ``P_hover`` = subsystem 2 at ``v_v = v_h = e_p = 0``; and the same hover flown on the
  battery's circuit until V_b,min or SoC_s (:func:`app.core.margin.hover_time_to_limit_s`),
  which drops Eq. (38)'s energy linear in SoC and Eq. (35)'s current (ERRATA 8).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.core.battery.initial import model_ocv_std_v
from app.core.battery.model import BatteryModel
from app.core.margin import (
    CircuitMarginResult,
    MarginResult,
    circuit_flight_time_margin,
    flight_time_margin,
    hover_time_to_limit_s,
)
from app.core.mission.flight_model import TIME_ERROR_FLOOR_REL, apply_flight_model
from app.core.mission.legs import LAND_SLOW_ALT_M, RTL_MIN_DIST_M, Leg, plan_legs
from app.core.mission.model import Mission
from app.core.mission.parse import MissionError
from app.core.mission.profile import VelocityProfile, path_limits, trapezoid, velocity_profile
from app.core.vehicle import NavigationLimits, VehicleProfile

FloatArray = NDArray[np.float64]

DEFAULT_RELATIVE_POWER_ERROR = 0.05
"""Relative power error used for the band when the power model carries no validation."""

BAND_K = 1.96

DEFAULT_TIME_BAND_REL = (0.05, 0.25)
"""Mission-time band (shorter, longer) as a share of the time, without a flight model."""

MIN_WINDOW_BLOCKS = 10
"""Windows of the power model's windowed validation error used for the band need at least
this many independent blocks: an RMS of n block means is known to about 1 / sqrt(2 n)
(22 % at 10), and one block (a 300 s window on 5 short held-out flights) says nothing."""

BAND_SOURCES = ("power", "mission_time", "battery_voltage", "soc0")
"""The t_m band's error sources, in ``flight_time_margin_sources_s`` order."""


@dataclass(frozen=True, eq=False)
class WaypointTable:
    """One row per leg end (shape (L,) each), in flight order.

    Attributes
    ----------
    leg_index, item_index : int arrays
    kind : leg kinds
    arrival_time_s : time at the end of the leg (after its hold), s
    distance_m : cumulative 3-D path length, m
    energy_j : cumulative energy used, J
    soc : SoC after the leg (Eq. (37) with the energy so far)
    return_energy_j : energy to return home and land from there, J
    return_time_s : time to return home and land from there, s
    can_return : SoC after the return would still be >= SoC_min
    """

    leg_index: NDArray[np.int64]
    item_index: NDArray[np.int64]
    kind: NDArray[np.str_]
    arrival_time_s: FloatArray
    distance_m: FloatArray
    energy_j: FloatArray
    soc: FloatArray
    return_energy_j: FloatArray
    return_time_s: FloatArray
    can_return: NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class MissionEvaluation:
    """Everything :func:`evaluate_mission` found. Segment arrays have shape (S,).

    ``feasible`` and ``reason`` are the verdict, taken at the pessimistic edge of the t_m
    band (``flight_time_margin_band_s[0] >= 0``; ``feasible_central`` is the central
    estimate's). ``flight_time_margin_s`` is t_m flown on the battery's circuit (negative:
    time missing), ``flight_time_margin_eq39_s`` the paper's Eq. (39) with its band;
    ``flight_time_margin_sources_s`` gives, per error source, how far it moves t_m down and
    up (s, >= 0), the band being their root sum of squares. ``point_of_no_return_index``
    is the item (sequence number) of the last leg end from which return is feasible, None
    if none is.
    """

    mission: Mission
    legs: tuple[Leg, ...]
    profile: VelocityProfile
    segment_power_w: FloatArray
    segment_energy_j: FloatArray
    segment_soc_after: FloatArray
    waypoints: WaypointTable
    energy_required_j: float
    energy_required_band_j: tuple[float, float]
    mean_power_w: float
    hover_power_w: float
    mission_time_s: float
    distance_m: float
    horizontal_distance_m: float
    soc0: float
    soc_final: float
    soc_min: float
    energy_total_j: float
    flight_time_margin_s: float
    flight_time_margin_band_s: tuple[float, float]
    flight_time_margin_eq39_s: float
    flight_time_margin_eq39_band_s: tuple[float, float]
    flight_time_margin_sources_s: dict[str, tuple[float, float]]
    soc_final_circuit: float
    feasible_central: bool
    extra_hover_time_s: float
    extra_hover_time_direct_s: float
    feasible: bool
    reason: str
    point_of_no_return_index: int | None
    point_of_no_return_leg: int | None
    band_method: str
    mission_time_band_s: tuple[float, float]
    flight_model_fitted: bool
    flight_model_note: str
    e_p_w: float
    margin: MarginResult
    circuit: CircuitMarginResult
    warnings: tuple[str, ...]

    def to_dict(self, *, segments: bool = True) -> dict[str, Any]:
        """JSON-ready summary (the CLI's ``--json`` output)."""
        wp = self.waypoints
        out: dict[str, Any] = {
            "mission": self.mission.source,
            "feasible": self.feasible,
            "reason": self.reason,
            "energy_required_j": self.energy_required_j,
            "energy_required_band_j": list(self.energy_required_band_j),
            "energy_total_j": self.energy_total_j,
            "mean_power_w": self.mean_power_w,
            "hover_power_w": self.hover_power_w,
            "soc0": self.soc0,
            "soc_final": self.soc_final,
            "soc_min": self.soc_min,
            "flight_time_margin_s": self.flight_time_margin_s,
            "flight_time_margin_band_s": list(self.flight_time_margin_band_s),
            "flight_time_margin_eq39_s": self.flight_time_margin_eq39_s,
            "flight_time_margin_eq39_band_s": list(self.flight_time_margin_eq39_band_s),
            "flight_time_margin_sources_s": {
                k: list(v) for k, v in self.flight_time_margin_sources_s.items()
            },
            "soc_final_circuit": self.soc_final_circuit,
            "feasible_central": self.feasible_central,
            "extra_hover_time_s": self.extra_hover_time_s,
            "extra_hover_time_direct_s": self.extra_hover_time_direct_s,
            "mission_time_s": self.mission_time_s,
            "distance_m": self.distance_m,
            "horizontal_distance_m": self.horizontal_distance_m,
            "point_of_no_return_index": self.point_of_no_return_index,
            "band_method": self.band_method,
            "mission_time_band_s": list(self.mission_time_band_s),
            "flight_model": {"fitted": self.flight_model_fitted, "note": self.flight_model_note},
            "e_p_w": self.e_p_w,
            "warnings": list(self.warnings),
            "waypoints": [
                {
                    "leg": int(wp.leg_index[k]),
                    "item_index": int(wp.item_index[k]),
                    "kind": str(wp.kind[k]),
                    "time_s": float(wp.arrival_time_s[k]),
                    "distance_m": float(wp.distance_m[k]),
                    "energy_j": float(wp.energy_j[k]),
                    "soc": float(wp.soc[k]),
                    "return_energy_j": float(wp.return_energy_j[k]),
                    "return_time_s": float(wp.return_time_s[k]),
                    "can_return": bool(wp.can_return[k]),
                }
                for k in range(wp.leg_index.size)
            ],
        }
        if segments:
            p = self.profile
            out["segments"] = [
                {
                    "leg": int(p.leg_index[k]),
                    "item_index": int(p.item_index[k]),
                    "phase": str(p.phase[k]),
                    "v_v_mps": float(p.v_v_mps[k]),
                    "v_h_mps": float(p.v_h_mps[k]),
                    "duration_s": float(p.duration_s[k]),
                    "distance_m": float(p.distance_m[k]),
                    "power_w": float(self.segment_power_w[k]),
                    "energy_j": float(self.segment_energy_j[k]),
                    "soc_after": float(self.segment_soc_after[k]),
                }
                for k in range(p.duration_s.size)
            ]
        return out


def power_band_w(
    vehicle: VehicleProfile, mean_power_w: float, mission_time_s: float
) -> tuple[float, float, str]:
    """Offsets (W, low <= 0 <= high) added to every instant's power, and how they were derived.

    From the power model's held-out validation; the pre-flight band here and the live
    estimate's band (app.vehicles.estimate) both use it.
    """
    val = vehicle.power_model.validation or {}
    n = val.get("n_samples", 0) or 0
    bias = float(val.get("bias_w", 0.0) or 0.0)
    windows = val.get("window_mean_error") or {}
    if n > 0 and windows.get("window_s"):
        w_s = np.asarray(windows["window_s"], dtype=float)
        rms = np.asarray(windows["rms_w"], dtype=float)
        blocks = windows.get("n_blocks")
        if blocks is not None and len(blocks) == w_s.size:
            # Only windows with enough blocks for their RMS to mean something; beyond the
            # longest of them the RMS is held (slow errors do not average out).
            enough = np.asarray(blocks, dtype=float) >= MIN_WINDOW_BLOCKS
            if enough.any():
                w_s, rms = w_s[enough], rms[enough]
        r_t = float(np.interp(mission_time_s, w_s, rms))
        how = (
            f"validation residuals (n={n}): bias {bias:+.1f} W, RMS of the mean error over "
            f"{mission_time_s:.0f} s {r_t:.1f} W (windows of >= {MIN_WINDOW_BLOCKS} blocks, "
            f"held beyond {w_s[-1]:.0f} s); bias +/- {BAND_K} RMS"
        )
    else:
        sigma = val.get("residual_std_w", val.get("rmse_w"))
        if sigma is None or n <= 0 or not np.isfinite(sigma):
            d = DEFAULT_RELATIVE_POWER_ERROR * mean_power_w
            how = (
                f"no validation data in the power model: +/- {DEFAULT_RELATIVE_POWER_ERROR:.0%} "
                "of the mean power (paper's worst reported error 2 % of mission time, widened)"
            )
            return _with_payload_band(vehicle, -d / vehicle.power_model.mass_factor,
                                      d / vehicle.power_model.mass_factor, how,
                                      mean_power_w)  # fmt: skip
        r_t = float(sigma)
        how = (
            f"validation residuals (n={n}): bias {bias:+.1f} W, std {r_t:.1f} W, "
            f"offset bias +/- {BAND_K} std held over the whole mission"
        )
    lo, hi = min(0.0, bias - BAND_K * r_t), max(0.0, bias + BAND_K * r_t)
    return _with_payload_band(vehicle, lo, hi, how, mean_power_w)


def _with_payload_band(
    vehicle: VehicleProfile, lo_w: float, hi_w: float, how: str, mean_power_w: float
) -> tuple[float, float, str]:
    """A mass model's validation is on the empty vehicle's power: scaled to the payload's;
    a payload outside the trained ones widens the band by the mass law's uncertainty."""
    model = vehicle.power_model
    if model.mass is None:
        return lo_w, hi_w, how
    f = model.mass_factor
    lo_w, hi_w = lo_w * f, hi_w * f
    share = model.mass.extrapolation_share(model.payload_kg)
    if share > 0:
        extra = share * mean_power_w
        lo_w, hi_w = lo_w - extra, hi_w + extra
        how += (
            f"; payload {model.payload_kg:g} kg outside the trained payloads: "
            f"+/- {extra:.1f} W ({share:.1%}, mass exponent 1 to 2)"
        )
    return lo_w, hi_w, how


def _time_band(vehicle: VehicleProfile) -> tuple[float, float, str]:
    """Relative mission-time band (shorter, longer), both >= 0, and the note that says why."""
    fm = vehicle.flight_model
    if fm is None:
        lo, hi = DEFAULT_TIME_BAND_REL
        return (
            lo,
            hi,
            (
                "no flight model in the vehicle profile: mission time from the PX4-like "
                f"velocity profile, band -{lo:.0%} / +{hi:.0%} of the time (fit one with "
                "`flightmargin fit-flight` on this vehicle's logs)"
            ),
        )
    n = fm.source.get("n_flights", "?")
    errs = np.asarray((fm.residuals or {}).get("flight_time_rel_errors") or [], dtype=float)
    errs = errs[np.isfinite(errs)]
    if errs.size == 0:
        k = BAND_K * fm.time_error_rel
        return (
            k,
            k,
            (
                f"flight model fitted on {n} flight(s): time error {fm.time_error_rel:.1%} "
                f"RMS, band +/- {k:.1%} of the time"
            ),
        )
    # The model's per-flight errors e = (flown - predicted) / flown, split by sign: the RMS
    # of the positive parts (flights longer than predicted) bounds the long side, of the
    # negative parts the short side (s_long^2 + s_short^2 = RMS^2, the model's stated
    # error); each at least the model's floor. flown = predicted / (1 - e).
    floor = TIME_ERROR_FLOOR_REL
    s_long = max(float(np.sqrt(np.mean(np.maximum(errs, 0.0) ** 2))), floor)
    s_short = max(float(np.sqrt(np.mean(np.minimum(errs, 0.0) ** 2))), floor)
    e_long = min(BAND_K * s_long, 0.9)
    hi = 1.0 / (1.0 - e_long) - 1.0
    lo = 1.0 - 1.0 / (1.0 + BAND_K * s_short)
    return (
        lo,
        hi,
        (
            f"flight model fitted on {n} flight(s): time error {fm.time_error_rel:.1%} RMS "
            f"({s_long:.1%} on flights longer than predicted, {s_short:.1%} shorter, floor "
            f"{floor:.0%}), band -{lo:.1%} / +{hi:.1%} of the time"
        ),
    )


def _battery_voltage_std_v(battery: BatteryModel) -> float:
    """The battery model's voltage error, 1 sigma (:func:`model_ocv_std_v`).

    A pack scaled from a fitted cell (:func:`app.core.battery.pack.scale_to_pack`) keeps the
    cell's identification statistics in ``cell_fit_stats`` and the pack's voltage errors
    at the top level; :func:`model_ocv_std_v` would treat it as unfitted (0.03 V per cell).
    """
    stats = battery.fit_stats or {}
    cell = stats.get("cell_fit_stats")
    if isinstance(cell, dict) and "capacity_source" in cell and "capacity_source" not in stats:
        scaled = {**stats, "capacity_source": cell["capacity_source"]}
        battery = dataclasses.replace(battery, fit_stats=scaled)
    return model_ocv_std_v(battery)


@dataclass(frozen=True, eq=False)
class MarginBand:
    """t_m on the battery circuit and its band, from one state (:func:`circuit_margin_band`).

    Attributes
    ----------
    circuit : CircuitMarginResult
        Row 0 is the central estimate (the rows after it move one source each).
    flight_time_margin_s : float
        The central t_m (s).
    band_s : (float, float)
        ``(pessimistic, optimistic)`` t_m (s); ``band_s[0] <= flight_time_margin_s <=
        band_s[1]`` by construction (the central value minus / plus root sums of squares).
    sources_s : dict
        ``{source: (down, up)}`` (s) per :data:`BAND_SOURCES`.
    energy_required_band_j : (float, float)
        The E_R band (:func:`energy_band_j`).
    """

    circuit: CircuitMarginResult
    flight_time_margin_s: float
    band_s: tuple[float, float]
    sources_s: dict[str, tuple[float, float]]
    energy_required_band_j: tuple[float, float]

    @property
    def feasible(self) -> bool:
        """The central estimate ends the mission within the limits."""
        return bool(self.circuit.feasible[0])

    @property
    def feasible_pessimistic(self) -> bool:
        """The band's pessimistic edge is a margin >= 0: the go/no-go is taken here."""
        return bool(self.band_s[0] >= 0.0)


def energy_band_j(
    energy_j: float,
    time_s: float,
    mean_power_w: float,
    power_offsets_w: tuple[float, float],
    time_band_rel: tuple[float, float],
) -> tuple[float, float]:
    """The E_R band (J) of Eq. (17) from the power model's and the flight time's errors.

    The two are independent: their parts add in quadrature (each is already a 1.96-sigma
    half-width).
    """
    (lo_w, hi_w), (t_lo, t_hi) = power_offsets_w, time_band_rel
    return (
        energy_j - float(np.hypot(lo_w * time_s, mean_power_w * t_lo * time_s)),
        energy_j + float(np.hypot(hi_w * time_s, mean_power_w * t_hi * time_s)),
    )


def circuit_margin_band(
    vehicle: VehicleProfile,
    *,
    soc0: float,
    soc0_std: float,
    energy_j: float,
    mission_time_s: float,
    mean_power_w: float,
    hover_power_w: float,
    v_b_min_v: float,
    v_d0_v: float = 0.0,
    power_offsets_w: tuple[float, float] | None = None,
    time_band_rel: tuple[float, float] | None = None,
    pack_v_b_min_shift_v: float = 0.0,
) -> MarginBand:
    """t_m on the battery circuit and its band from stated error sources (beyond the paper).

    The one computation of t_m and its band, before take-off (:func:`evaluate_mission`)
    and in flight (``app.vehicles.estimate``, from the EKF's SoC, its sigma and
    polarisation ``v_d0_v``): the central value and every edge come from the same state
    through the same circuit, so the central value lies inside its band.

    Each source is moved to its pessimistic and its optimistic end (already 1.96 sigma)
    and flown through :func:`app.core.margin.circuit_flight_time_margin` with the rest at
    their central values; the sources are independent, so the band's half-widths are the
    root sum of squares of the moves (first-order propagation, each side on its own):

    * ``power``: the power model's held-out error (:func:`power_band_w`), one offset on every
      instant's power, as in Eq. (16): the mission's energy moves by ``dP T``, its mean
      power and the hover power by ``dP``;
    * ``mission_time``: the flight-time model's error (:func:`_time_band`): the mission
      lasts ``T (1 +/- dT)`` at the same mean power, so its energy moves by ``P_m dT T``;
    * ``battery_voltage``: the battery model's voltage error
      (:func:`_battery_voltage_std_v`, its fit and validation RMSE): a
      model that reads ``dV`` high reaches the true V_b,min ``dV`` later, so V_b,min of
      Eq. (34) moves by ``+/- 1.96 dV``;
    * ``soc0``: the start charge's uncertainty, ``+/- 1.96 soc0_std``;
    * ``pack`` (in flight, only when ``pack_v_b_min_shift_v`` > 0): a pack weaker than its
      profile whose voltage deficit grows as it drains (``PackEstimate.deficit_growth_v``):
      the pessimistic end raises V_b,min by that growth, the optimistic end leaves it.

    ``power_offsets_w`` and ``time_band_rel`` default to :func:`power_band_w` over
    ``mission_time_s`` and :func:`_time_band` of the vehicle.
    """
    if power_offsets_w is None:
        lo, hi, _ = power_band_w(vehicle, mean_power_w, mission_time_s)
        power_offsets_w = (lo, hi)
    if time_band_rel is None:
        t_lo_rel, t_hi_rel, _ = _time_band(vehicle)
        time_band_rel = (t_lo_rel, t_hi_rel)
    lo_w, hi_w = power_offsets_w
    t_lo, t_hi = time_band_rel
    d_v = BAND_K * _battery_voltage_std_v(vehicle.battery)
    d_s = BAND_K * soc0_std
    e_t, t_tot, p_m, p_h, vmin = energy_j, mission_time_s, mean_power_w, hover_power_w, v_b_min_v
    # rows: central, then (pessimistic, optimistic) per source in BAND_SOURCES order
    rows = np.array(
        [
            [soc0, e_t, p_m, p_h, vmin],
            [soc0, e_t + hi_w * t_tot, p_m + hi_w, p_h + hi_w, vmin],
            [soc0, e_t + lo_w * t_tot, p_m + lo_w, p_h + lo_w, vmin],
            [soc0, e_t * (1.0 + t_hi), p_m, p_h, vmin],
            [soc0, e_t * (1.0 - t_lo), p_m, p_h, vmin],
            [soc0, e_t, p_m, p_h, vmin + d_v],
            [soc0, e_t, p_m, p_h, max(vmin - d_v, 1e-6)],
            [max(soc0 - d_s, 1e-6), e_t, p_m, p_h, vmin],
            [min(soc0 + d_s, 1.0), e_t, p_m, p_h, vmin],
        ]
    )
    pack_shift = float(pack_v_b_min_shift_v) if pack_v_b_min_shift_v > 0 else 0.0
    sources_used = BAND_SOURCES + (("pack",) if pack_shift > 0 else ())
    if pack_shift > 0:
        rows = np.vstack([rows, [soc0, e_t, p_m, p_h, vmin + pack_shift], rows[0]])
    rows[:, 1] = np.maximum(rows[:, 1], 0.0)  # no energy given back by the mission
    rows[:, 2:4] = np.maximum(rows[:, 2:4], 1e-6)  # a power offset larger than the power
    res = circuit_flight_time_margin(
        battery=vehicle.battery,
        settings=vehicle.margin,
        soc0=rows[:, 0],
        energy_required_j=rows[:, 1],
        mean_power_w=rows[:, 2],
        hover_power_w=rows[:, 3],
        v_b_min_v=rows[:, 4],
        v_d0_v=v_d0_v,
    )
    t = res.flight_time_margin_s
    t_m = float(t[0])
    moves = t[1:].reshape(len(sources_used), 2) - t_m
    down = np.maximum(-moves, 0.0).max(axis=1)
    up = np.maximum(moves, 0.0).max(axis=1)
    band = (t_m - float(np.sqrt(np.sum(down**2))), t_m + float(np.sqrt(np.sum(up**2))))
    sources = {k: (float(down[i]), float(up[i])) for i, k in enumerate(sources_used)}
    return MarginBand(
        circuit=res,
        flight_time_margin_s=t_m,
        band_s=band,
        sources_s=sources,
        energy_required_band_j=energy_band_j(e_t, t_tot, p_m, (lo_w, hi_w), (t_lo, t_hi)),
    )


def return_reserve(
    north_m: FloatArray,
    east_m: FloatArray,
    alt_m: FloatArray,
    vehicle: VehicleProfile,
    *,
    e_p_w: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Energy and time to RTL and land from each position (vectorised, shape (N,) each).

    Follows the RTL legs of :func:`app.core.mission.legs.plan_legs`: climb to the return
    altitude unless within ``RTL_MIN_DIST_M`` of home, fly home at the cruise speed, descend
    at the descent speed to ``LAND_SLOW_ALT_M`` and at the land speed below it; each part
    starts and ends at rest. Positions on the ground (alt <= 0) need no return.
    """
    # The vehicle's fitted speeds and accelerations, when it has a flight model.
    nav: NavigationLimits = apply_flight_model((), vehicle.navigation, vehicle.flight_model)[1]
    n = np.asarray(north_m, dtype=float)
    dist = np.hypot(n, np.asarray(east_m, dtype=float))
    alt = np.asarray(alt_m, dtype=float)
    ret_alt = np.where(dist < RTL_MIN_DIST_M, alt, np.maximum(alt, nav.rtl_return_alt_m))
    cruise = min(nav.cruise_speed_mps, nav.max_horizontal_speed_mps)
    zero = np.zeros_like(alt)
    # Four stop-to-stop parts per position: climb, fly home, descend fast, descend slow.
    h = np.concatenate([zero, dist, zero, zero])
    v = np.concatenate(
        [
            alt - ret_alt,
            zero,
            np.maximum(ret_alt - LAND_SLOW_ALT_M, 0.0),
            np.minimum(ret_alt, LAND_SLOW_ALT_M),
        ]
    )
    v_desc = np.concatenate(
        [np.full(alt.size * 3, nav.descent_speed_mps), np.full(alt.size, nav.land_speed_mps)]
    )
    length, cos_phi, sin_s, v_max, acc = path_limits(
        h, v, np.full(h.size, cruise), np.full(h.size, nav.climb_speed_mps), v_desc, nav
    )
    moving = length > 1e-9
    v_max = np.where(moving, v_max, 0.0)
    acc = np.where(moving & np.isfinite(acc), acc, 1.0)
    stop = np.zeros(h.size)
    v_p, t, _ = trapezoid(np.where(moving, length, 0.0), v_max, acc, stop, stop)
    t = np.where(moving[:, None], t, 0.0)
    speed = np.column_stack([v_p / 2, v_p, v_p / 2])
    power = vehicle.power_model.power_ahead_w(
        (speed * sin_s[:, None]).ravel(), (speed * cos_phi[:, None]).ravel(), e_p_w
    ).reshape(speed.shape)
    e_part = np.sum(power * t, axis=1).reshape(4, alt.size).sum(axis=0)
    t_part = np.sum(t, axis=1).reshape(4, alt.size).sum(axis=0)
    grounded = alt <= 0.01
    return np.where(grounded, 0.0, e_part), np.where(grounded, 0.0, t_part)


def evaluate_mission(
    mission: Mission,
    vehicle: VehicleProfile,
    soc0: float,
    *,
    e_p_w: float = 0.0,
    legs: tuple[Leg, ...] | None = None,
    soc0_std: float = 0.0,
) -> MissionEvaluation:
    """Evaluate a mission before (or, with ``e_p_w``, during) flight.

    Parameters
    ----------
    mission : Mission
    vehicle : VehicleProfile
        Power model (subsystem 2, Eq. (16)), battery (E_T, Eq. (38)), margin settings and
        navigation limits.
    soc0 : float in (0, 1]
        SoC at the start, SoC_0 of Eq. (37).
    e_p_w : float
        Smoothed power error of Eq. (15); 0 before take-off.
    legs : tuple of Leg, optional
        Precomputed :func:`plan_legs` output.
    soc0_std : float >= 0
        1-sigma uncertainty of ``soc0`` (0: the start charge is known; from a rested
        voltage, :func:`app.core.battery.initial.initial_soc`'s ``soc_std``). A source of
        the t_m band.

    Returns
    -------
    MissionEvaluation

    Notes
    -----
    ``E_R = sum_i P_m,i T_i`` (Eq. (17)) with ``P_m,i`` = subsystem 2 at the segment's
    ``(v_v, v_h, e_p)``; ``P_m = E_R / T`` (time-weighted mean power) enters Eqs. (35) and
    (39); ``SoC_f = SoC_0 - E_R / E_T`` (Eq. (37)) and Eq. (39)'s t_m are reported as
    ``soc_final`` and ``flight_time_margin_eq39_s``. ``flight_time_margin_s`` and its band
    are the circuit's (:func:`app.core.margin.circuit_flight_time_margin`: the mission at
    P_m, then a hover at subsystem 2's hover power, on the 1-RC circuit down to V_b,min of
    Eq. (34) or SoC_s), and the verdict is GO when the band's pessimistic edge is >= 0.
    """
    if not (np.isfinite(soc0) and 0.0 < soc0 <= 1.0):
        raise ValueError(f"initial SoC must be in (0, 1], got {soc0!r}")
    if not (np.isfinite(soc0_std) and soc0_std >= 0.0):
        raise ValueError(f"soc0_std must be finite and >= 0, got {soc0_std!r}")
    if not np.isfinite(e_p_w):
        raise ValueError(f"power error e_p must be finite, got {e_p_w!r}")
    nav = vehicle.navigation
    if legs is None:
        legs = plan_legs(mission, nav)
    if not legs:
        raise MissionError("the mission never leaves the ground", source=mission.source)
    prof = velocity_profile(legs, nav, vehicle.flight_model)
    if prof.duration_s.size == 0:
        raise MissionError("the mission has no flight segment", source=mission.source)

    power = vehicle.power_model.power_ahead_w(prof.v_v_mps, prof.v_h_mps, e_p_w)  # Eq. (16)
    energy = power * prof.duration_s  # terms of Eq. (17)
    e_r = float(np.sum(energy))
    t_total = prof.total_time_s
    p_m = e_r / t_total
    battery = vehicle.battery
    e_t = battery.energy_total_j

    lo_w, hi_w, how = power_band_w(vehicle, p_m, t_total)
    t_lo, t_hi, time_note = _time_band(vehicle)
    e_band = energy_band_j(e_r, t_total, p_m, (lo_w, hi_w), (t_lo, t_hi))
    p_band = np.array([max(e_band[1] / t_total, 1e-6), p_m, max(e_band[0] / t_total, 1e-6)])
    alpha = vehicle.thrust_voltage_alpha
    res = flight_time_margin(
        battery=battery,
        settings=vehicle.margin,
        soc0=soc0,
        energy_required_j=np.array([e_band[1], e_r, e_band[0]]),
        mean_power_w=p_band,
        alpha=None if alpha is None else np.asarray(alpha, dtype=float),
    )
    soc_f = float(res.soc_final[1])
    soc_min = float(res.soc_min[1])
    t_m_eq39 = float(res.flight_time_margin_s[1])
    v_b_min = float(res.v_b_min_v[1])
    hover_w = float(vehicle.power_model.power_ahead_w(0.0, 0.0, 0.0)[0])
    margin_band = circuit_margin_band(
        vehicle,
        soc0=soc0,
        soc0_std=soc0_std,
        energy_j=e_r,
        mission_time_s=t_total,
        mean_power_w=p_m,
        hover_power_w=hover_w,
        v_b_min_v=v_b_min,
        power_offsets_w=(lo_w, hi_w),
        time_band_rel=(t_lo, t_hi),
    )
    circuit, t_m = margin_band.circuit, margin_band.flight_time_margin_s
    tm_band, sources = margin_band.band_s, margin_band.sources_s
    feasible_central = margin_band.feasible
    # The verdict at the band's pessimistic edge: an optimistic GO can put the vehicle down
    # short of home, a pessimistic NO-GO costs a flight (issue 9).
    feasible = margin_band.feasible_pessimistic

    cum_e = np.cumsum(energy)
    soc_after = soc0 - cum_e / e_t
    n_legs = len(legs)
    # Leg ends: the last segment of each leg (legs without segments take the previous value).
    last_seg = np.full(n_legs, -1, dtype=np.int64)
    np.maximum.at(last_seg, prof.leg_index, np.arange(prof.leg_index.size))
    last_seg = np.maximum.accumulate(last_seg)
    has = last_seg >= 0
    idx = np.where(has, last_seg, 0)
    cum_t = prof.end_time_s
    cum_d = np.cumsum(prof.distance_m)
    wp_e = np.where(has, cum_e[idx], 0.0)
    north = np.fromiter((lg.north_m for lg in legs), float, n_legs)
    east = np.fromiter((lg.east_m for lg in legs), float, n_legs)
    alt = np.fromiter((lg.alt_rel_m for lg in legs), float, n_legs)
    ret_e, ret_t = return_reserve(north, east, alt, vehicle, e_p_w=e_p_w)
    can_return = soc0 - (wp_e + ret_e) / e_t >= soc_min
    waypoints = WaypointTable(
        leg_index=np.arange(n_legs, dtype=np.int64),
        item_index=np.fromiter((lg.item_index for lg in legs), np.int64, n_legs),
        kind=np.array([lg.kind for lg in legs], dtype="<U10"),
        arrival_time_s=np.where(has, cum_t[idx], 0.0),
        distance_m=np.where(has, cum_d[idx], 0.0),
        energy_j=wp_e,
        soc=soc0 - wp_e / e_t,
        return_energy_j=ret_e,
        return_time_s=ret_t,
        can_return=can_return,
    )
    bad = np.flatnonzero(~can_return)
    pnr_leg: int | None
    if bad.size == 0:
        pnr_leg = n_legs - 1
    elif bad[0] == 0:
        pnr_leg = None
    else:
        pnr_leg = int(bad[0] - 1)
    pnr_item = None if pnr_leg is None else int(legs[pnr_leg].item_index)

    extra_hover = (soc_f - soc_min) * e_t / hover_w if hover_w > 0 else float("nan")
    extra_hover_direct = (
        float(
            hover_time_to_limit_s(
                battery=battery,
                settings=vehicle.margin,
                soc_start=soc_f,
                power_w=hover_w,
                v_b_min_v=v_b_min,
                # the polarisation the mission left, not a rested pack (optimistic)
                v_d0_v=float(circuit.v_d_final_v[0]),
            )
        )
        if hover_w > 0 and soc_f > vehicle.margin.soc_s
        else 0.0
    )

    warnings = list(mission.warnings)
    if legs[-1].kind != "land":
        warnings.append(
            "the mission ends in the air (no LAND or RTL at the end): the energy to come "
            f"home from there ({ret_e[-1]:.0f} J) is not included in E_R"
        )
    soc_f_circuit = float(circuit.soc_final[0])
    usable_j = float(circuit.energy_available_j[0])
    band_txt = f"band {tm_band[0]:.0f} s to {tm_band[1]:.0f} s"
    if feasible:
        reason = (
            f"feasible: {t_m:.0f} s of flight-time margin on the battery circuit ({band_txt}); "
            f"Eqs. (37)-(39): SoC at the end {soc_f:.3f} {'>=' if soc_f >= soc_min else '<'} "
            f"SoC_min {soc_min:.3f}, t_m {t_m_eq39:.0f} s"
        )
    elif feasible_central:
        reason = (
            f"infeasible at the pessimistic edge of the band: {t_m:.0f} s of margin on the "
            f"central estimate, but {band_txt} (Eq. (39): {t_m_eq39:.0f} s)"
        )
    else:
        ratio = e_r / usable_j if usable_j > 0 else float("inf")
        reason = (
            f"infeasible: the mission needs {e_r / 1000:.1f} kJ, {ratio:.2f} times the "
            f"{usable_j / 1000:.1f} kJ the battery delivers before its limits (V_b,min "
            f"{v_b_min:.2f} V, SoC_s {vehicle.margin.soc_s:.2f}) ({-t_m:.0f} s of flight "
            f"missing; Eq. (39): SoC at the end {soc_f:.3f}, SoC_min {soc_min:.3f})"
        )

    return MissionEvaluation(
        mission=mission,
        legs=legs,
        profile=prof,
        segment_power_w=power,
        segment_energy_j=energy,
        segment_soc_after=soc_after,
        waypoints=waypoints,
        energy_required_j=e_r,
        energy_required_band_j=(float(e_band[0]), float(e_band[1])),
        mean_power_w=p_m,
        hover_power_w=hover_w,
        mission_time_s=t_total,
        distance_m=float(np.sum(prof.distance_m)),
        horizontal_distance_m=float(np.sum(prof.horizontal_m)),
        soc0=float(soc0),
        soc_final=soc_f,
        soc_min=soc_min,
        energy_total_j=float(e_t),
        flight_time_margin_s=t_m,
        flight_time_margin_band_s=tm_band,
        flight_time_margin_eq39_s=t_m_eq39,
        flight_time_margin_eq39_band_s=(
            float(res.flight_time_margin_s[0]),
            float(res.flight_time_margin_s[2]),
        ),
        flight_time_margin_sources_s=sources,
        soc_final_circuit=soc_f_circuit,
        feasible_central=feasible_central,
        extra_hover_time_s=float(extra_hover),
        extra_hover_time_direct_s=extra_hover_direct,
        feasible=feasible,
        reason=reason,
        point_of_no_return_index=pnr_item,
        point_of_no_return_leg=pnr_leg,
        band_method=f"{how}; time: {time_note}",
        mission_time_band_s=(t_total * (1 - t_lo), t_total * (1 + t_hi)),
        flight_model_fitted=vehicle.flight_model is not None,
        flight_model_note=time_note,
        e_p_w=float(e_p_w),
        margin=res,
        circuit=circuit,
        warnings=tuple(warnings),
    )
