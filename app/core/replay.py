"""The online estimator replayed over a recorded flight (Section 4.3, Figs. 14-17).

From take-off (first ``in_air``) to landing (last ``in_air``), every sample is fed to
:class:`app.core.online.OnlineEstimator`, the object that runs live (EKF SoC, subsystem 1
and the smoothed power error of Eqs. (13)-(15), the RLS of Eq. (33)); see that module for
the definitions. The initial SoC is :func:`app.core.battery.initial.initial_soc_at` at
take-off (the most lightly loaded sample in the minute before it, ``SoC(V + R_i I)``
through the fuzzy SoC(OCV), with the covariance the OCV slope gives) unless ``soc0`` is
given. The mission ahead is :meth:`app.core.mission.ahead.MissionAhead.remaining`, the
code the live monitor calls too. Coulomb counting from the same start,
``SoC_cc = SoC_0 - int I dt / C_T`` (Eq. (21)), is the reference the EKF is compared with.

* **At each waypoint** (a change of ``mission_seq``; with no mission in the record, every
  ``waypoint_interval_s``), :meth:`~app.core.online.OnlineEstimator.predict` with the state
  of that sample gives ``E^_R`` (Eqs. (16)-(17)) for "the rest of the flight" - the
  flight's own future velocities (one segment per sample), which isolates the power
  model's error, or the remaining segments of a mission's velocity profile when one is
  given - and Eqs. (34)-(39) give SoC_min and t_m with ``P_m = E^_R / T_rest``.
* **Measured** ``E_R`` from a waypoint is ``int V I dt`` from there to landing
  (trapezoid). Gaps in power and velocity are bridged linearly before replay (a replay
  can; a live link holds the last value instead).

The paper's metric is ``|E_R - E^_R| / P_m`` in seconds of flight, with ``P_m`` the
flight's mean measured power (Fig. 15 bins it; the paper reports a maximum of 7 s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.core.battery.ekf import EkfNoise
from app.core.battery.initial import InitialSoc, initial_soc_at, is_fitted
from app.core.mission.ahead import MissionAhead
from app.core.mission.timing import MissionTiming
from app.core.online import OnlineEstimator, OnlineSettings, Prediction
from app.core.power import EnergyToEnd, moving_average
from app.core.record import FlightRecord
from app.core.serial import json_safe
from app.core.vehicle import VehicleProfile

FloatArray = NDArray[np.float64]

DIRECT_ENERGY_LIMIT = 20_000_000
"""Above this many (waypoint, segment) evaluations, "the rest of the flight" uses
:class:`app.core.power.EnergyToEnd` (O(N) instead of O(W N)); below it, the direct sum."""


@dataclass(frozen=True)
class ReplaySettings:
    """Knobs of :func:`replay_flight`.

    Attributes
    ----------
    waypoint_interval_s : float
        Evaluation period when the record has no mission sequence.
    soc0 : float or None
        Initial SoC; ``None`` estimates it from the first voltage.
    rls_forgetting : float
        Forgetting factor of the RLS of Eq. (33).
    rls_smoothing_s : float
        Trailing moving-average window of delta_T and V_b before the RLS (0: raw).
    rls_max_std_v : float
        Largest standard error of V_b,delta(delta_T,max) at which Eq. (33) is used.
    ekf_noise : EkfNoise or None
        Noise model of the EKF; ``None`` for the library default.
    histogram_bin_s : float
        Bin width of the Fig. 15 histogram of the error in seconds.
    correct_time : bool
        With a mission: correct the time of the rest by the items flown so far
        (:class:`app.core.mission.timing.MissionTiming`); False predicts as planned.
    """

    waypoint_interval_s: float = 10.0
    soc0: float | None = None
    rls_forgetting: float = 0.999
    rls_smoothing_s: float = 30.0
    rls_max_std_v: float = 0.2
    ekf_noise: EkfNoise | None = None
    histogram_bin_s: float = 1.0
    correct_time: bool = True

    def __post_init__(self) -> None:
        if not self.waypoint_interval_s > 0:
            raise ValueError("waypoint_interval_s must be positive")
        if self.soc0 is not None and not 0.0 <= self.soc0 <= 1.0:
            raise ValueError(f"soc0 must be in [0, 1], got {self.soc0}")
        if not self.histogram_bin_s > 0:
            raise ValueError("histogram_bin_s must be positive")
        if self.rls_smoothing_s < 0:
            raise ValueError("rls_smoothing_s must be >= 0")


@dataclass(frozen=True, eq=False)
class ReplayTimeline:
    """One entry per waypoint evaluation, arrays of shape (W,).

    ``energy_*_j`` are E_R still needed from the waypoint to landing: measured
    (``int V I dt``) and predicted (Eq. (17)). ``error_s = (E_R - E^_R) / P_m`` with the
    flight's mean power; ``soc_ekf``/``soc_cc`` the filter and coulomb counting there;
    ``soc_min`` Eq. (36); ``soc_final`` and ``margin_s`` on the battery circuit, as
    ``evaluate`` and the live estimate give them (:class:`app.core.online.Prediction`);
    ``margin_eq39_s`` the paper's Eq. (39) beside them.
    """

    time_s: FloatArray
    mission_seq: FloatArray
    energy_measured_j: FloatArray
    energy_predicted_j: FloatArray
    error_s: FloatArray
    e_p_smoothed_w: FloatArray
    soc_ekf: FloatArray
    soc_cc: FloatArray
    soc_min: FloatArray
    soc_final: FloatArray
    margin_s: FloatArray
    mean_power_ahead_w: FloatArray
    alpha: FloatArray  # shape (W, 2), NaN without a fit
    time_ratio: FloatArray = field(default_factory=lambda: np.ones(0))
    """Flown / predicted moving time applied to the rest (1: not corrected)."""
    margin_eq39_s: FloatArray = field(default_factory=lambda: np.ones(0))

    def to_rows(self) -> list[dict[str, float | None]]:
        names = [
            "time_s", "mission_seq", "energy_measured_j", "energy_predicted_j", "error_s",
            "e_p_smoothed_w", "soc_ekf", "soc_cc", "soc_min", "soc_final", "margin_s",
            "margin_eq39_s", "mean_power_ahead_w",
        ]  # fmt: skip
        cols = {n: getattr(self, n) for n in names}
        rows = []
        for k in range(self.time_s.size):
            row = {n: json_safe(float(cols[n][k])) for n in names}
            row["alpha_1"] = json_safe(float(self.alpha[k, 0]))
            row["alpha_2"] = json_safe(float(self.alpha[k, 1]))
            if self.time_ratio.size == self.time_s.size:
                row["time_ratio"] = json_safe(float(self.time_ratio[k]))
            rows.append(row)
        return rows


@dataclass(frozen=True, eq=False)
class ReplayTraces:
    """Per-sample traces over the flight, arrays of shape (N,)."""

    time_s: FloatArray
    power_w: FloatArray
    power_now_w: FloatArray  # subsystem 1, Eq. (13)
    e_p_smoothed_w: FloatArray  # Eq. (15)
    soc_ekf: FloatArray  # held between battery samples
    soc_cc: FloatArray
    soc_std: FloatArray  # the EKF's one sigma


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """Outcome of :func:`replay_flight` (see the module docstring for the definitions).

    Attributes
    ----------
    max_abs_error_s, mean_abs_error_s : float
        The paper's metric over the waypoints, seconds at the flight's mean power.
    max_abs_error_share, mean_abs_error_share : float
        The same divided by the flight time.
    flight_time_s : float
        Take-off to landing.
    mean_power_w : float
        P_m of the metric: mean measured power over the flight.
    energy_used_j : float
        Measured energy from take-off to landing.
    histogram_edges_s, histogram_counts : ndarray
        Fig. 15: the signed error in seconds, binned.
    soc_ekf_vs_cc_max_abs, soc_ekf_vs_cc_final : float
        Largest and final |SoC_EKF - SoC_cc| over the flight.
    """

    timeline: ReplayTimeline
    traces: ReplayTraces
    max_abs_error_s: float
    mean_abs_error_s: float
    max_abs_error_share: float
    mean_abs_error_share: float
    flight_time_s: float
    mean_power_w: float
    energy_used_j: float
    histogram_edges_s: FloatArray
    histogram_counts: NDArray[np.int64]
    soc0: float
    soc_ekf_vs_cc_max_abs: float
    soc_ekf_vs_cc_final: float
    waypoint_source: str
    prediction_source: str
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self, *, traces: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "max_abs_error_s": json_safe(self.max_abs_error_s),
            "mean_abs_error_s": json_safe(self.mean_abs_error_s),
            "max_abs_error_share": json_safe(self.max_abs_error_share),
            "mean_abs_error_share": json_safe(self.mean_abs_error_share),
            "flight_time_s": self.flight_time_s,
            "mean_power_w": json_safe(self.mean_power_w),
            "energy_used_j": json_safe(self.energy_used_j),
            "n_waypoints": int(self.timeline.time_s.size),
            "waypoint_source": self.waypoint_source,
            "prediction_source": self.prediction_source,
            "histogram": {
                "edges_s": self.histogram_edges_s.tolist(),
                "counts": self.histogram_counts.tolist(),
            },
            "soc": {
                "soc0": self.soc0,
                "ekf_vs_coulomb_max_abs": json_safe(self.soc_ekf_vs_cc_max_abs),
                "ekf_vs_coulomb_final": json_safe(self.soc_ekf_vs_cc_final),
            },
            "timeline": self.timeline.to_rows(),
            "warnings": list(self.warnings),
        }
        if traces:
            out["traces"] = {
                k: [json_safe(float(x)) for x in getattr(self.traces, k)]
                for k in ("time_s", "power_w", "power_now_w", "e_p_smoothed_w", "soc_ekf", "soc_cc")
            }
        return out


def mission_seq_offset(record: FlightRecord) -> tuple[int, str | None]:
    """``item_index - mission_seq`` for the record's autopilot, and a warning if assumed.

    From ``metadata["mission_seq_convention"]`` (the simulator writes
    ``"MAVLink/PX4 seq = leg item_index - 1"``), else ``metadata["autopilot"]``
    (``"PX4"``: 1, ``"ArduPilot"``: 0, as the log importers write it). Unknown: 0, the
    ``source_index`` convention itself, with a warning saying so.
    """
    meta = record.metadata or {}
    convention = str(meta.get("mission_seq_convention", "")).replace(" ", "").lower()
    if "item_index-1" in convention:
        return 1, None
    autopilot = str(meta.get("autopilot", "")).lower()
    if autopilot == "px4":
        return 1, None
    if autopilot == "ardupilot":
        return 0, None
    return 0, (
        "the record does not say which autopilot wrote mission_seq: taken as the mission "
        "file's sequence numbers (home = 0, ArduPilot); for PX4 pass seq_offset=1"
    )


def _fill_gaps(t: FloatArray, y: FloatArray) -> FloatArray:
    ok = np.isfinite(y)
    if not ok.any():
        return y
    return np.interp(t, t[ok], y[ok])


def _energy_to_end_j(t: FloatArray, p: FloatArray) -> FloatArray:
    """``int_{t_k}^{t_end} p dt`` for every k (trapezoid), shape (N,)."""
    seg = 0.5 * (p[1:] + p[:-1]) * np.diff(t)
    return np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])


def replay_flight(
    record: FlightRecord,
    vehicle: VehicleProfile,
    *,
    settings: ReplaySettings | None = None,
    mission: MissionAhead | None = None,
) -> ReplayResult:
    """Run the online estimator over ``record`` (see the module docstring).

    Parameters
    ----------
    record : FlightRecord
        With voltage, current, velocities and ``in_air``; thrust optional (RLS).
    vehicle : VehicleProfile
        Battery (EKF, Eqs. (34)-(39)), power model and margin settings.
    settings : ReplaySettings, optional
    mission : MissionAhead, optional
        Predict with the mission's remaining segments (:meth:`MissionAhead.remaining`)
        instead of the flight's own velocities; waypoints are then the record's
        ``mission_seq`` changes.

    Raises
    ------
    ValueError
        No airborne samples, no power in the air, a measured voltage <= 0 or a current
        marked measured that is NaN or infinite in the air, or a mission with no
        sequence numbers.
    """
    s = settings or ReplaySettings()
    warnings: list[str] = []
    air = np.flatnonzero(record["in_air"] == 1)
    if air.size < 2:
        raise ValueError(f"{record.source}: the record has no airborne stretch to replay")
    lo, hi = int(air[0]), int(air[-1]) + 1
    if np.count_nonzero(record["in_air"][lo:hi] != 1):
        warnings.append(
            "the vehicle landed in between; replayed from first take-off to last landing"
        )
    t = np.asarray(record["time_s"][lo:hi], dtype=float)
    dt = float(np.median(np.diff(t)))
    v_v = np.asarray(record["v_v_mps"][lo:hi], dtype=float)
    v_h = np.asarray(record["v_h_mps"][lo:hi], dtype=float)
    volt = np.asarray(record["voltage_v"][lo:hi], dtype=float)
    cur = np.asarray(record["current_a"][lo:hi], dtype=float)
    thrust = np.asarray(record["thrust"][lo:hi], dtype=float)
    p_meas = np.asarray(record["power_w"][lo:hi], dtype=float)
    if not np.any(np.isfinite(p_meas)):
        raise ValueError(f"{record.source}: no battery power while in the air")
    vmask = record.valid.get("voltage_v")
    cmask = record.valid.get("current_a")
    # A pack voltage <= 0 or a "measured" current that is not a number is a broken log, not
    # a flight: replayed, it drives the EKF to SoC far below 0 without any complaint.
    v_valid = np.isfinite(volt)
    if vmask is not None:
        v_valid &= np.asarray(vmask[lo:hi], dtype=bool)
    bad_v = np.flatnonzero(v_valid & (volt <= 0))
    if bad_v.size:
        k = int(bad_v[0])
        raise ValueError(
            f"{record.source}: voltage_v is {volt[k]:g} V at t = {t[k]:.2f} s in the air "
            f"({bad_v.size} airborne samples <= 0 V); a battery voltage must be > 0"
        )
    if cmask is not None:
        bad_c = np.flatnonzero(np.asarray(cmask[lo:hi], dtype=bool) & ~np.isfinite(cur))
        if bad_c.size:
            k = int(bad_c[0])
            raise ValueError(
                f"{record.source}: current_a is {cur[k]} at t = {t[k]:.2f} s in the air, "
                f"marked measured ({bad_c.size} such airborne samples)"
            )
    measured = np.isfinite(volt) & np.isfinite(cur)
    if vmask is not None and cmask is not None:
        m = np.asarray(vmask[lo:hi]) & np.asarray(cmask[lo:hi])
        if m.any():
            measured &= m
    vel_ok = np.isfinite(v_v) & np.isfinite(v_h)
    if not vel_ok.all():
        warnings.append(f"{np.count_nonzero(~vel_ok)} samples without velocity: held/bridged")
        v_v, v_h = _fill_gaps(t, v_v), _fill_gaps(t, v_h)
        if not np.all(np.isfinite(v_v) & np.isfinite(v_h)):
            raise ValueError(f"{record.source}: no velocities while in the air")
    power = _fill_gaps(t, p_meas)
    cur_f = _fill_gaps(t, cur)

    battery = vehicle.battery
    ocv_lo, ocv_hi = float(battery.ocv_of_soc(0.0)), float(battery.ocv_of_soc(1.0))
    v_med = float(np.nanmedian(volt))
    if not (0.9 * ocv_lo <= v_med <= 1.1 * ocv_hi):
        warnings.append(
            f"the flight's median voltage {v_med:.2f} V is far outside the profile battery's "
            f"OCV range {ocv_lo:.2f}-{ocv_hi:.2f} V: SoC, SoC_min and t_m are not meaningful "
            "(the energy prediction and its error do not depend on them)"
        )

    # --- initial SoC at take-off, from the most lightly loaded sample before it, unless given
    start: float | InitialSoc
    if s.soc0 is not None:
        start = float(s.soc0)
    else:
        v_all = np.asarray(record["voltage_v"][:hi], dtype=float).copy()
        i_all = np.asarray(record["current_a"][:hi], dtype=float).copy()
        ok_all = np.isfinite(v_all) & np.isfinite(i_all)
        if vmask is not None and cmask is not None:
            ok_all &= np.asarray(vmask[:hi], dtype=bool) & np.asarray(cmask[:hi], dtype=bool)
        first = int(np.flatnonzero(measured)[0]) + lo if measured.any() else None
        v_all[~ok_all], i_all[~ok_all] = np.nan, np.nan
        if first is not None:
            at = lo if ok_all[: lo + 1].any() else first
            start = initial_soc_at(
                battery, np.asarray(record["time_s"][:hi], dtype=float), v_all, i_all, at_index=at
            )
        else:
            start = 1.0
            warnings.append("no measured battery sample: SoC starts at 1")
    soc0 = start.soc if isinstance(start, InitialSoc) else start

    # --- waypoints
    seq = np.asarray(record["mission_seq"][lo:hi], dtype=float)
    has_seq = np.any(seq >= 0)
    if mission is not None and not has_seq:
        raise ValueError(
            f"{record.source}: the record has no mission sequence numbers, so the mission's "
            "remaining segments cannot be matched to the flight"
        )
    seq_offset = 0
    if mission is not None:
        if mission.seq_offset is not None:
            seq_offset = int(mission.seq_offset)
        else:
            seq_offset, note = mission_seq_offset(record)
            if note is not None:
                warnings.append(note)
    if has_seq:
        change = np.concatenate([[True], seq[1:] != seq[:-1]]) & (seq >= 0)
        wp = np.flatnonzero(change)
        waypoint_source = "mission_seq changes"
    else:
        step = max(1, round(s.waypoint_interval_s / dt))
        wp = np.arange(0, t.size - 1, step)
        waypoint_source = f"every {s.waypoint_interval_s:g} s (no mission in the record)"
    wp = wp[wp < t.size - 1]
    if wp.size == 0:
        wp = np.array([0])

    # --- the online estimator, sample by sample as it runs live; a prediction at each
    # waypoint from the state at that sample (so nothing from the future leaks in)
    timing = None
    if mission is not None and s.correct_time:
        fm = vehicle.flight_model
        timing = MissionTiming.for_profile(
            mission.item_index, mission.v_v_mps, mission.v_h_mps, mission.duration_s,
            flight_model_error_rel=None if fm is None else fm.time_error_rel,
        )  # fmt: skip
    online = OnlineEstimator(
        vehicle,
        timing=timing,
        sample_period_s=dt,
        soc0=start,
        settings=OnlineSettings(
            rls_forgetting=s.rls_forgetting,
            rls_smoothing_s=s.rls_smoothing_s,
            rls_max_std_v=s.rls_max_std_v,
            ekf_noise=s.ekf_noise,
        ),
    )
    soc_ekf = np.empty(t.size)
    soc_std = np.empty(t.size)
    growing = np.zeros(t.size, dtype=bool)
    mismatch = np.zeros(t.size, dtype=bool)
    p_hat1 = np.empty(t.size)
    e_p = np.empty(t.size)
    seg_dt = np.diff(t)
    predictions: list[Prediction] = []
    alpha_wp = np.full((wp.size, 2), np.nan)
    ratio_wp = np.ones(wp.size)
    is_wp = np.zeros(t.size, dtype=bool)
    is_wp[wp] = True
    to_end: EnergyToEnd | None = None
    if mission is None and wp.size * t.size > DIRECT_ENERGY_LIMIT:
        # the online e_p ahead (OnlineState.e_p_ahead_w) vectorised, only to place the grid
        model = vehicle.power_model
        window = max(1, round(online.e_p_ahead_window_s / dt))
        e_s = moving_average(power - model.power_now_w(v_v, v_h), window)[wp]
        to_end = EnergyToEnd.build(
            model, v_v[:-1], v_h[:-1], seg_dt, wp, (float(e_s.min()), float(e_s.max()))
        )
    for k in range(t.size):
        state = online.update(
            time_s=float(t[k]), v_v_mps=float(v_v[k]), v_h_mps=float(v_h[k]),
            power_w=float(power[k]), voltage_v=float(volt[k]), current_a=float(cur[k]),
            thrust=float(thrust[k]), battery_valid=bool(measured[k]),
        )  # fmt: skip
        soc_ekf[k], p_hat1[k], e_p[k] = state.soc, state.power_now_w, state.e_p_smoothed_w
        soc_std[k], growing[k] = state.soc_std, state.soc_disagreement_growing
        mismatch[k] = state.battery_model_mismatch
        if mission is not None and seq[k] >= 0:
            if k == 0 and timing is not None:  # the record starts at take-off
                timing.begin(float(t[0]), int(seq[0]) + seq_offset)
            online.observe_mission_item(float(t[k]), int(seq[k]) + seq_offset)
        if is_wp[k]:
            ratio_wp[len(predictions)] = 1.0 if timing is None else timing.ratio
            alpha_wp[len(predictions)] = state.alpha
            e_r = None
            if to_end is not None:
                e_r = to_end.energy_j(len(predictions), state.e_p_ahead_w)
            if e_r is not None:
                rest = [float(t[-1] - t[k])]
                predictions.append(online.predict([0.0], [0.0], rest, energy_required_j=e_r))
            elif mission is None:
                predictions.append(online.predict(v_v[k:-1], v_h[k:-1], seg_dt[k:]))
            else:
                ahead = mission.remaining(seq[k], seq_offset=seq_offset)
                predictions.append(online.predict(ahead.v_v_mps, ahead.v_h_mps, ahead.duration_s))
    # what to tell the user about a battery model that does not fit: a model fitted to a test
    # of this pack is not to be fitted again (issue 18); the pack may have changed since
    refit = (
        "the profile's battery was fitted to a test, so the pack is not the one tested (aged, "
        "another pack, another cell count?): test this pack and fit it with `flightmargin "
        "fit-battery`"
        if is_fitted(battery)
        else "fit this pack with `flightmargin fit-battery`"
    )
    soc_hi, soc_lo = float(np.max(soc_ekf)), float(np.min(soc_ekf))
    pack = online.pack
    if pack.pack_weaker:
        parts = []
        if pack.capacity_determined:
            parts.append(
                f"capacity {pack.capacity_factor:.2f} +- {pack.capacity_factor_std:.2f} of the "
                "profile's"
            )
        if pack.resistance_determined:
            parts.append(
                f"resistance {pack.resistance_factor:.2f} +- {pack.resistance_factor_std:.2f} "
                "of the profile's"
            )
        if pack.voltage_deficit_determined:
            parts.append(
                f"voltage {pack.voltage_deficit_v:.2f} V below the profile's circuit along the "
                "charge counted"
            )
        warnings.append(
            "the pack is weaker than its profile (" + ", ".join(parts) + "): the margin uses "
            f"the weaker pack once determined; {refit}"
        )
    if soc_hi > 1.05 or soc_lo < -0.05:
        # Algorithm 1 as printed (EkfNoise()) is not clamped: leaving [0, 1] is the clearest
        # sign that the profile's battery is not this pack's. The default filter keeps the SoC
        # in [0, 1]; it says the same through its innovations (the mismatch warning below).
        warnings.append(
            f"the EKF SoC left [0, 1] (range {soc_lo:.2f} to {soc_hi:.2f}): the profile's "
            f"battery model does not match this pack; {refit}, "
            "and compose a profile with `flightmargin make-vehicle`"
        )
    charge_c = np.concatenate([[0.0], np.cumsum(0.5 * (cur_f[1:] + cur_f[:-1]) * np.diff(t))])
    soc_cc = soc0 - charge_c / battery.ecm.c_t_f
    if mismatch.any():
        k = int(np.flatnonzero(mismatch)[0])
        warnings.append(
            f"from t = {t[k]:.0f} s ({np.count_nonzero(mismatch)} samples) the measured voltage "
            "is far from what the profile's battery model predicts (EKF innovations more than "
            "5 times their expected size): the SoC follows coulomb counting and is only as "
            f"good as its start; {refit}"
        )
    if growing.any():
        k = int(np.flatnonzero(growing)[0])
        warnings.append(
            f"the EKF and coulomb counting disagree more and more from t = {t[k]:.0f} s "
            f"(by {abs(soc_ekf[k] - soc_cc[k]):.3f}, beyond 3 sigma of the filter): the "
            "battery model, its capacity or the current sensor is not this pack's"
        )

    e_meas_all = _energy_to_end_j(t, power)
    energy_used = float(e_meas_all[0])
    flight_time = float(t[-1] - t[0])
    p_mean = energy_used / flight_time if flight_time > 0 else float("nan")

    e_pred = np.array([p.energy_required_j for p in predictions])
    p_ahead = np.array([p.mean_power_ahead_w for p in predictions])
    soc_min = np.array([p.soc_min for p in predictions])
    soc_f = np.array([p.soc_final for p in predictions])
    t_m = np.array([p.flight_time_margin_s for p in predictions])
    t_m39 = np.array([p.flight_time_margin_eq39_s for p in predictions])
    e_meas = e_meas_all[wp]
    err_s = (e_meas - e_pred) / p_mean

    abs_err = np.abs(err_s)
    lo_edge = np.floor(np.min(err_s) / s.histogram_bin_s) * s.histogram_bin_s
    hi_edge = np.ceil(np.max(err_s) / s.histogram_bin_s) * s.histogram_bin_s
    if hi_edge <= lo_edge:
        hi_edge = lo_edge + s.histogram_bin_s
    n_bins = min(round((hi_edge - lo_edge) / s.histogram_bin_s), 200)
    counts, edges = np.histogram(err_s, bins=n_bins, range=(lo_edge, hi_edge))
    diff_soc = np.abs(soc_ekf - soc_cc)
    return ReplayResult(
        timeline=ReplayTimeline(
            time_s=t[wp],
            mission_seq=seq[wp],
            energy_measured_j=e_meas,
            energy_predicted_j=e_pred,
            error_s=err_s,
            e_p_smoothed_w=e_p[wp],
            soc_ekf=soc_ekf[wp],
            soc_cc=soc_cc[wp],
            soc_min=soc_min,
            soc_final=soc_f,
            margin_s=t_m,
            mean_power_ahead_w=p_ahead,
            alpha=alpha_wp,
            time_ratio=ratio_wp,
            margin_eq39_s=t_m39,
        ),
        traces=ReplayTraces(
            time_s=t,
            power_w=power,
            power_now_w=p_hat1,
            e_p_smoothed_w=e_p,
            soc_ekf=soc_ekf,
            soc_cc=soc_cc,
            soc_std=soc_std,
        ),
        max_abs_error_s=float(np.max(abs_err)),
        mean_abs_error_s=float(np.mean(abs_err)),
        max_abs_error_share=float(np.max(abs_err) / flight_time),
        mean_abs_error_share=float(np.mean(abs_err) / flight_time),
        flight_time_s=flight_time,
        mean_power_w=p_mean,
        energy_used_j=energy_used,
        histogram_edges_s=edges,
        histogram_counts=counts.astype(np.int64),
        soc0=soc0,
        soc_ekf_vs_cc_max_abs=float(np.nanmax(diff_soc)),
        soc_ekf_vs_cc_final=float(diff_soc[-1]),
        waypoint_source=waypoint_source,
        prediction_source="mission profile" if mission is not None else "flight's own velocities",
        warnings=tuple(warnings),
    )
