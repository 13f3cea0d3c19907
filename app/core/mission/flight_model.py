"""How one vehicle actually flies its legs, learned from its logs (beyond the paper).

The paper takes the velocity profile of Eq. (17) from "the behaviour of the navigation
algorithm" (Section 3.2.2); :mod:`app.core.mission.profile` models a stock PX4. A vehicle
with other parameters or another autopilot flies the same mission in a different time
(an ArduCopter with S-curves slows at every corner), and the energy is power times time.
This module fits, from flight records with mission progress (``mission_seq``: PX4
``mission_result``, ArduPilot ``MISE``/``CMD``), the few numbers that set the time:

* **Legs.** The record is cut where ``mission_seq`` changes (in the air); each piece is one
  observed leg, from the position where the autopilot switched to that item to the
  position where it switched away. Pieces under 0.5 s (DO commands) join the next one.
* **Speed reached against commanded** (``speed_ratio``): on level legs longer than 20 m
  that hold their peak (within 5 %) for 3 s or more, the peak of the 1-s smoothed speed
  over the commanded speed (from the mission's planned legs when given; without a
  mission the ratio is not fitted and is 1).
* **Climb, descent, takeoff and landing rates** (m/s): the median vertical speed of
  steady, nearly vertical flight (horizontal < 0.5 m/s, 2 s or more): climbing in the
  first leg from the ground (takeoff), other climbs, descents above 6 m, and the final
  descent below 4.5 m (``land_speed_mps``); where there is none, the median peak speed
  of vertical legs (horizontal < 2 m + 0.2 x vertical) of that kind.
* **Corners** (``corner_speed_ratio`` at ``corner_angle_deg``): at each junction between
  two level legs that flow (no hold), the minimum speed within 6 m of the switch point
  over the smaller of the two legs' peak speeds, against the turn angle between the legs'
  chords. Per 15-degree knot either a ratio of the legs' speed or an absolute cap
  (``corner_speed_cap_mps``), whichever fits; knots no flight turned by are
  interpolated; both non-increasing in the angle.
* **Acceleration and waypoint overhead.** Each leg flown as the trapezoid of
  :mod:`app.core.mission.profile` from entry speed ``v_a`` to peak ``v_p`` to exit ``v_b``
  takes ``L / v_p + x / a`` with ``x = ((v_p - v_a)^2 + (v_p - v_b)^2) / (2 v_p)``. A
  linear least-squares fit of the observed time lost ``T - hold - L / v_p`` on ``x``
  (level legs: ``1 / a_h``; vertical legs: ``1 / a_v``) and on a stop indicator (legs
  that end at rest: ``waypoint_overhead_s``, the settling a trapezoid does not have)
  gives effective accelerations: the constant ones that reproduce the time of a
  jerk-limited or position-loop approach.
* **Residuals.** Every observed leg is predicted again with the fitted numbers; the
  statistics of the relative leg-time error and of each flight's summed time
  (``flight_time_rel_errors``) travel with the model and set the evaluate band.

The model is applied by :func:`apply_flight_model` (speed limits) and by
:func:`app.core.mission.profile.velocity_profile` (corners, overhead); see there.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.core.mission.legs import LAND_SLOW_ALT_M, Leg, local_ne_m
from app.core.record import FlightRecord
from app.core.vehicle import NavigationLimits

FloatArray = NDArray[np.float64]

KIND = "flightmargin.flight_model/1"
CORNER_KNOTS_DEG = tuple(float(x) for x in range(0, 181, 15))
MIN_PIECE_S = 0.5
LEVEL_MIN_M = 20.0
PLATEAU_MIN_S = 3.0
CORNER_WINDOW_M = 6.0
STOP_SPEED_MPS = 0.3
HOLD_DETECT_S = 1.0
TIME_ERROR_FLOOR_REL = 0.03
"""Smallest relative time error a fitted model claims. In-sample flight-time errors were
0.5-2 % RMS, held-out ones up to 5 % (bench/bench_flight_time.py, both navigators): 3 %
makes the 1.96-sigma band (+/- 5.9 %) cover them."""

# Bounds checked by FlightModel (also the schema a profile validator can use).
BOUNDS: dict[str, tuple[float, float]] = {
    "speed_ratio": (0.2, 2.0),
    "takeoff_speed_mps": (0.05, 20.0),
    "climb_speed_mps": (0.05, 20.0),
    "descent_speed_mps": (0.05, 20.0),
    "land_speed_mps": (0.05, 10.0),
    "horizontal_accel_mps2": (0.05, 20.0),
    "vertical_accel_mps2": (0.05, 20.0),
    "waypoint_overhead_s": (0.0, 30.0),
    "jerk_mps3": (0.2, 100.0),
    "time_error_rel": (0.0, 1.0),
}


@dataclass(frozen=True, eq=False)
class FlightModel:
    """A vehicle's fitted flight-time behaviour (see the module notes). Units in names.

    ``None`` for a rate means "not seen in the logs: keep the profile's navigation limit".
    ``time_error_rel`` is the relative error of a flight's time the model claims (the RMS
    of ``flight_time_rel_errors``, at least :data:`TIME_ERROR_FLOOR_REL`).
    ``vertical_speed_commands`` is False for a vehicle seen to climb and descend at its
    own rates whatever a DO_CHANGE_SPEED (types 2 and 3) asked for.
    """

    speed_ratio: float = 1.0
    takeoff_speed_mps: float | None = None
    climb_speed_mps: float | None = None
    descent_speed_mps: float | None = None
    land_speed_mps: float | None = None
    horizontal_accel_mps2: float | None = None
    vertical_accel_mps2: float | None = None
    corner_angle_deg: tuple[float, ...] = CORNER_KNOTS_DEG
    corner_speed_ratio: tuple[float, ...] | None = None
    corner_speed_cap_mps: tuple[float, ...] | None = None
    waypoint_overhead_s: float = 0.0
    time_error_rel: float = 0.1
    vertical_speed_commands: bool = True
    jerk_mps3: float | None = None
    residuals: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, (lo, hi) in BOUNDS.items():
            value = getattr(self, name)
            if value is None:
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"flight model: {name} must be in [{lo:g}, {hi:g}], got {value!r}")
        angles = np.asarray(self.corner_angle_deg, dtype=float)
        if angles.ndim != 1 or angles.size < 2 or np.any(np.diff(angles) <= 0):
            raise ValueError("flight model: corner_angle_deg must be at least 2 increasing angles")
        if angles[0] < 0 or angles[-1] > 180:
            raise ValueError("flight model: corner_angle_deg must lie in [0, 180]")
        if self.corner_speed_ratio is not None:
            r = np.asarray(self.corner_speed_ratio, dtype=float)
            if r.shape != angles.shape or not np.all(np.isfinite(r)):
                raise ValueError(
                    "flight model: corner_speed_ratio needs one finite value per corner angle"
                )
            if np.any(r < 0) or np.any(r > 1):
                raise ValueError("flight model: corner_speed_ratio must lie in [0, 1]")
        if self.corner_speed_cap_mps is not None:
            c = np.asarray(self.corner_speed_cap_mps, dtype=float)
            if c.shape != angles.shape or not np.all(np.isfinite(c)) or np.any(c < 0):
                raise ValueError(
                    "flight model: corner_speed_cap_mps needs one finite value >= 0 per angle"
                )

    def corner_speed(self, turn_rad: FloatArray, v_max_mps: FloatArray) -> FloatArray | None:
        """Junction speed ``min(r(theta) v_max, cap(theta))`` (None: corners not fitted)."""
        if self.corner_speed_ratio is None:
            return None
        deg = np.degrees(np.asarray(turn_rad, dtype=float))
        v = np.interp(deg, self.corner_angle_deg, self.corner_speed_ratio) * v_max_mps
        if self.corner_speed_cap_mps is not None:
            v = np.minimum(v, np.interp(deg, self.corner_angle_deg, self.corner_speed_cap_mps))
        return np.asarray(v)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``kind`` plus every field; rates ``null`` when not fitted."""
        return {
            "kind": KIND,
            "speed_ratio": self.speed_ratio,
            "takeoff_speed_mps": self.takeoff_speed_mps,
            "climb_speed_mps": self.climb_speed_mps,
            "descent_speed_mps": self.descent_speed_mps,
            "land_speed_mps": self.land_speed_mps,
            "horizontal_accel_mps2": self.horizontal_accel_mps2,
            "vertical_accel_mps2": self.vertical_accel_mps2,
            "corner_angle_deg": list(self.corner_angle_deg),
            "corner_speed_ratio": (
                None if self.corner_speed_ratio is None else list(self.corner_speed_ratio)
            ),
            "corner_speed_cap_mps": (
                None if self.corner_speed_cap_mps is None else list(self.corner_speed_cap_mps)
            ),
            "waypoint_overhead_s": self.waypoint_overhead_s,
            "time_error_rel": self.time_error_rel,
            "vertical_speed_commands": self.vertical_speed_commands,
            "jerk_mps3": self.jerk_mps3,
            "residuals": dict(self.residuals),
            "source": dict(self.source),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FlightModel:
        if not isinstance(data, dict):
            raise ValueError("flight model: expected a JSON object")
        kind = data.get("kind", KIND)
        if kind != KIND:
            raise ValueError(f"flight model: kind must be {KIND!r}, got {kind!r}")

        def opt(name: str) -> float | None:
            v = data.get(name)
            return None if v is None else float(v)

        ratio = data.get("corner_speed_ratio")
        cap = data.get("corner_speed_cap_mps")
        return cls(
            speed_ratio=float(data.get("speed_ratio", 1.0)),
            takeoff_speed_mps=opt("takeoff_speed_mps"),
            climb_speed_mps=opt("climb_speed_mps"),
            descent_speed_mps=opt("descent_speed_mps"),
            land_speed_mps=opt("land_speed_mps"),
            horizontal_accel_mps2=opt("horizontal_accel_mps2"),
            vertical_accel_mps2=opt("vertical_accel_mps2"),
            corner_angle_deg=tuple(
                float(x) for x in data.get("corner_angle_deg", CORNER_KNOTS_DEG)
            ),
            corner_speed_ratio=None if ratio is None else tuple(float(x) for x in ratio),
            corner_speed_cap_mps=None if cap is None else tuple(float(x) for x in cap),
            waypoint_overhead_s=float(data.get("waypoint_overhead_s", 0.0)),
            time_error_rel=float(data.get("time_error_rel", 0.1)),
            vertical_speed_commands=_flag(data.get("vertical_speed_commands", True)),
            jerk_mps3=opt("jerk_mps3"),
            residuals=dict(data.get("residuals") or {}),
            source=dict(data.get("source") or {}),
        )


def _flag(value: Any) -> bool:
    if not isinstance(value, bool):  # "false" is truthy: refuse, do not guess
        raise ValueError(
            f"flight model: vertical_speed_commands must be true or false, got {value!r}"
        )
    return value


def apply_flight_model(
    legs: Sequence[Leg], nav: NavigationLimits, model: FlightModel | None
) -> tuple[tuple[Leg, ...], NavigationLimits]:
    """Legs with the speeds this vehicle reaches, and its effective accelerations.

    Horizontal speeds scale by ``speed_ratio``. Vertical limits at the profile's defaults
    become the fitted rates (takeoff legs the takeoff rate, landing legs the descent rate
    and their slow part, commanded at the profile's land speed, the land rate); a rate the
    plan commanded (DO_CHANGE_SPEED types 2 and 3, a ``plan-from-log`` route's measured
    climb and descent steps) is flown as commanded by a vehicle that follows vertical speed
    commands, and replaced by the fitted rate for one that does not
    (``vertical_speed_commands``). Rates the model lacks keep the profile's. (Until issue 21
    a commanded rate was scaled by the fitted rate over the profile's default, which flew a
    route read from a track, whose commands are the vehicle's own rates, twice as fast down.)
    """
    if model is None:
        return tuple(legs), nav

    def commanded(value: float, default: float) -> bool:
        return model.vertical_speed_commands and abs(value - default) > 1e-9

    def scaled(value: float, fitted: float | None, default: float) -> float:
        if not model.vertical_speed_commands:
            return fitted or default
        if fitted is None or commanded(value, default):
            return value  # a rate the plan commanded (DO_CHANGE_SPEED 2/3) is flown
        return fitted

    out = []
    for lg in legs:
        climb = scaled(lg.climb_speed_mps, model.climb_speed_mps, nav.climb_speed_mps)
        descent = scaled(lg.descent_speed_mps, model.descent_speed_mps, nav.descent_speed_mps)
        if lg.kind == "takeoff" and model.takeoff_speed_mps is not None:
            # the plan's own take-off rate (a DO_CHANGE_SPEED 2 before it), else the vehicle's
            if not commanded(lg.climb_speed_mps, nav.takeoff_speed_mps):
                climb = model.takeoff_speed_mps
        if lg.kind == "land":
            slow = lg.descent_speed_mps <= nav.land_speed_mps + 1e-9
            fitted = model.land_speed_mps if slow else model.descent_speed_mps
            if fitted is not None and (
                slow or not commanded(lg.descent_speed_mps, nav.descent_speed_mps)
            ):
                descent = fitted
        out.append(
            replace(
                lg,
                horizontal_speed_mps=lg.horizontal_speed_mps * model.speed_ratio,
                climb_speed_mps=climb,
                descent_speed_mps=descent,
            )
        )
    eff = nav
    if model.horizontal_accel_mps2 is not None:
        eff = replace(eff, horizontal_accel_mps2=model.horizontal_accel_mps2)
    if model.vertical_accel_mps2 is not None:
        eff = replace(
            eff, up_accel_mps2=model.vertical_accel_mps2, down_accel_mps2=model.vertical_accel_mps2
        )
    eff = replace(
        eff,
        cruise_speed_mps=nav.cruise_speed_mps * model.speed_ratio,
        max_horizontal_speed_mps=max(
            nav.max_horizontal_speed_mps * model.speed_ratio,
            nav.cruise_speed_mps * model.speed_ratio,
        ),
        climb_speed_mps=model.climb_speed_mps or nav.climb_speed_mps,
        descent_speed_mps=model.descent_speed_mps or nav.descent_speed_mps,
        land_speed_mps=model.land_speed_mps or nav.land_speed_mps,
    )
    return tuple(out), eff


# --------------------------------------------------------------------------- observing


@dataclass(frozen=True)
class FlightLog:
    """One flight to learn from.

    Attributes
    ----------
    record : FlightRecord
        With ``mission_seq``, ``in_air``, velocities, altitude and (for corners) lat/lon.
    legs : tuple of Leg, optional
        The mission's planned legs (:func:`app.core.mission.legs.plan_legs` with the
        profile's navigation limits): commanded speeds and hold times per item.
    seq_offset : int
        ``item_index - mission_seq`` (1 for PX4 and the simulator, 0 for ArduPilot).
    from_track : bool
        The legs and progress were read from the record's own track
        (:mod:`app.core.mission.track_fit`): their vertical rates are the vehicle's own, so
        they say nothing about whether it follows vertical speed commands.
    """

    record: FlightRecord
    legs: tuple[Leg, ...] | None = None
    seq_offset: int = 1
    from_track: bool = False


@dataclass(frozen=True, eq=False)
class ObservedLegs:
    """Pieces of one flight between ``mission_seq`` changes (arrays of shape (L,))."""

    seq: NDArray[np.int64]
    t0_s: FloatArray
    t1_s: FloatArray
    start_ned_m: FloatArray  # (L, 3)
    end_ned_m: FloatArray  # (L, 3)
    peak_speed_mps: FloatArray  # 3-D path speed, 1-s smoothed
    plateau_s: FloatArray  # time within 5 % of the peak speed
    entry_speed_mps: FloatArray
    exit_speed_mps: FloatArray
    hold_s: FloatArray
    commanded_speed_mps: FloatArray  # NaN without a mission
    takeoff: NDArray[np.bool_]

    @property
    def duration_s(self) -> FloatArray:
        return self.t1_s - self.t0_s

    @property
    def horizontal_m(self) -> FloatArray:
        d = self.end_ned_m - self.start_ned_m
        return np.asarray(np.hypot(d[:, 0], d[:, 1]))

    @property
    def vertical_m(self) -> FloatArray:
        """Change of down, m (positive descending)."""
        return np.asarray(self.end_ned_m[:, 2] - self.start_ned_m[:, 2])


def _smooth(y: FloatArray, n: int) -> FloatArray:
    if n <= 1 or y.size < n:
        return y
    k = np.ones(n) / n
    return np.convolve(np.nan_to_num(y), k, mode="same")


def observe_legs(flight: FlightLog) -> ObservedLegs | None:
    """Cut one record into observed legs (module notes); None without mission progress."""
    rec = flight.record
    air = np.asarray(rec["in_air"]) == 1
    seq_all = np.asarray(rec["mission_seq"], dtype=float)
    idx = np.flatnonzero(air)
    if idx.size < 10:
        return None
    lo, hi = int(idx[0]), int(idx[-1]) + 1
    t = np.asarray(rec["time_s"][lo:hi], dtype=float)
    seq = seq_all[lo:hi]
    if not np.any(seq >= 0):
        return None
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
    alt = np.asarray(rec["alt_m"][lo:hi], dtype=float)
    lat = np.asarray(rec["lat_deg"][lo:hi], dtype=float)
    lon = np.asarray(rec["lon_deg"][lo:hi], dtype=float)
    good = np.isfinite(lat) & np.isfinite(lon)
    if np.count_nonzero(good) > 1:
        k0 = int(np.flatnonzero(good)[0])
        n_m, e_m = local_ne_m(float(lat[k0]), float(lon[k0]), lat, lon)
        n_m = np.interp(t, t[good], n_m[good])
        e_m = np.interp(t, t[good], e_m[good])
    else:
        n_m = e_m = np.zeros_like(t)
    if not np.any(np.isfinite(alt)):
        return None
    alt = np.interp(t, t[np.isfinite(alt)], alt[np.isfinite(alt)])
    v_h = np.nan_to_num(np.asarray(rec["v_h_mps"][lo:hi], dtype=float))
    v_v = np.nan_to_num(np.asarray(rec["v_v_mps"][lo:hi], dtype=float))
    speed = _smooth(np.hypot(v_h, v_v), max(1, round(1.0 / dt)))

    # Pieces between seq changes; short ones (DO commands) join the next.
    valid = seq >= 0
    change = np.flatnonzero(np.concatenate([[True], seq[1:] != seq[:-1]]) & valid)
    starts = [*(int(c) for c in change), t.size - 1]
    pieces: list[tuple[int, int, int]] = []
    for a, b in itertools.pairwise(starts):
        if pieces and t[pieces[-1][1]] - t[pieces[-1][0]] < MIN_PIECE_S:
            pieces[-1] = (pieces[-1][0], b, int(seq[a]))
        else:
            pieces.append((a, b, int(seq[a])))
    if not pieces:
        return None
    pos = np.column_stack([n_m, e_m, -alt])
    by_item: dict[int, tuple[float, float]] = {}
    if flight.legs:
        for lg in flight.legs:
            speed_c, hold_c = by_item.get(lg.item_index, (0.0, 0.0))
            if lg.horizontal_m > 1.0:
                speed_c = max(speed_c, lg.horizontal_speed_mps)
            by_item[lg.item_index] = (speed_c, hold_c + lg.hold_s)
    n = len(pieces)
    out: dict[str, list[Any]] = {k: [] for k in ObservedLegs.__dataclass_fields__}
    for j, (a, b, s) in enumerate(pieces):
        sl = slice(a, b + 1)
        end = pos[b]
        out["seq"].append(s)
        out["t0_s"].append(t[a])
        out["t1_s"].append(t[b])
        out["start_ned_m"].append(pos[a])
        out["end_ned_m"].append(end)
        peak = float(np.max(speed[sl]))
        out["peak_speed_mps"].append(peak)
        out["plateau_s"].append(float(np.count_nonzero(speed[sl] >= 0.95 * peak) * dt))
        # Speed at the junctions: the slowest within CORNER_WINDOW_M of the switch point.
        near_end = np.linalg.norm(pos[sl] - end, axis=1) < CORNER_WINDOW_M
        after = slice(b, min(t.size, b + round(10.0 / dt)))
        near_after = np.linalg.norm(pos[after] - end, axis=1) < CORNER_WINDOW_M
        v_exit = min(
            float(np.min(speed[sl][near_end])) if near_end.any() else np.inf,
            float(np.min(speed[after][near_after])) if near_after.any() else np.inf,
        )
        out["exit_speed_mps"].append(0.0 if j == n - 1 or not math.isfinite(v_exit) else v_exit)
        item = s + flight.seq_offset
        if item in by_item:
            c_speed, hold = by_item[item]
            out["commanded_speed_mps"].append(c_speed if c_speed > 0 else np.nan)
        else:
            out["commanded_speed_mps"].append(np.nan)
            # No plan: a stationary stretch at the end of the piece longer than
            # HOLD_DETECT_S is taken as a hold.
            still = speed[sl][::-1] < STOP_SPEED_MPS
            run = int(np.argmin(still)) if not still.all() else still.size
            hold = run * dt if run * dt > HOLD_DETECT_S else 0.0
        out["hold_s"].append(hold)
        out["takeoff"].append(j == 0 and alt[a] < 1.5)
    exit_v = np.asarray(out["exit_speed_mps"], dtype=float)
    entry = np.concatenate([[0.0], exit_v[:-1]])
    return ObservedLegs(
        seq=np.asarray(out["seq"], dtype=np.int64),
        t0_s=np.asarray(out["t0_s"], dtype=float),
        t1_s=np.asarray(out["t1_s"], dtype=float),
        start_ned_m=np.asarray(out["start_ned_m"], dtype=float).reshape(n, 3),
        end_ned_m=np.asarray(out["end_ned_m"], dtype=float).reshape(n, 3),
        peak_speed_mps=np.asarray(out["peak_speed_mps"], dtype=float),
        plateau_s=np.asarray(out["plateau_s"], dtype=float),
        entry_speed_mps=entry,
        exit_speed_mps=exit_v,
        hold_s=np.asarray(out["hold_s"], dtype=float),
        commanded_speed_mps=np.asarray(out["commanded_speed_mps"], dtype=float),
        takeoff=np.asarray(out["takeoff"], dtype=bool),
    )


def _long_runs(mask: NDArray[np.bool_], min_len: int) -> NDArray[np.bool_]:
    """``mask`` keeping only runs of at least ``min_len`` consecutive True samples."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return m
    edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    out = np.zeros_like(m)
    for a, b in zip(starts, ends, strict=True):
        if b - a >= min_len:
            out[a:b] = True
    return out


def _vertical_rates(rec: FlightRecord, ob: ObservedLegs) -> dict[str, FloatArray]:
    """Steady vertical speeds (m/s, > 0) by kind, sample by sample.

    Steady: nearly vertical flight (horizontal < 0.5 m/s), vertical speed above 0.2 m/s
    and changing by less than 0.15 m/s^2 (1-s smoothed), for at least 2 s in a row (a
    slanted leg's slow corner is not a climb). ``takeoff``: climbing in the
    first leg from the ground; ``climb``: climbing elsewhere; ``descent``: descending
    above LAND_SLOW_ALT_M + 1 m; ``land``: descending between 0.5 m and
    LAND_SLOW_ALT_M - 0.5 m.
    """
    t = np.asarray(rec["time_s"], dtype=float)
    air = np.asarray(rec["in_air"]) == 1
    alt = np.asarray(rec["alt_m"], dtype=float)
    v_h = np.asarray(rec["v_h_mps"], dtype=float)
    v_v = np.asarray(rec["v_v_mps"], dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
    n = max(1, round(1.0 / dt))
    vs = _smooth(v_v, n)
    dv = np.gradient(vs, t) if t.size > 2 else np.zeros_like(vs)
    ok = air & np.isfinite(alt) & np.isfinite(v_h) & np.isfinite(v_v)
    steady = _long_runs(ok & (v_h < 0.5) & (np.abs(vs) > 0.2) & (np.abs(dv) < 0.15), 2 * n)
    first = np.zeros(t.size, dtype=bool)
    if ob.takeoff[0]:
        first = (t >= ob.t0_s[0]) & (t <= ob.t1_s[0])
    up, down = steady & (vs < 0), steady & (vs > 0)
    return {
        "takeoff": np.abs(vs[up & first]),
        "climb": np.abs(vs[up & ~first]),
        "descent": vs[down & (alt > LAND_SLOW_ALT_M + 1.0)],
        "land": vs[down & (alt > 0.5) & (alt < LAND_SLOW_ALT_M - 0.5)],
    }


def _fit_corners(
    corners: Sequence[tuple[float, float, float]],
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]] | None:
    """Corner table from (turn angle deg, junction speed, reference speed) observations.

    Two rules explain a corner: a ratio of the legs' speed (PX4: ``cos theta``) or an
    absolute cap (ArduPilot: lateral acceleration over the waypoint radius). Observations
    are grouped in 15-degree bins; per bin the rule with the smaller squared speed error
    is kept, with its median, at the bin's mean angle (the other is made non-binding).
    Angles between bins interpolate; 0 degrees (no slowing) and 180 (a stop) are added
    where no flight turned by them (fit on missions that turn by many angles); both
    columns are non-increasing in the angle (a sharper corner is never faster).

    Returns
    -------
    (angles_deg, ratio, cap_mps) or None with fewer than 3 corners.
    """
    if len(corners) < 3:
        return None
    ang = np.array([c[0] for c in corners])
    vj = np.array([c[1] for c in corners])
    ref = np.array([c[2] for c in corners])
    knots = np.asarray(CORNER_KNOTS_DEG)
    half = (knots[1] - knots[0]) / 2
    no_cap = 100.0
    rows: list[tuple[float, float, float]] = []
    for k in knots:
        sel = (ang >= k - half) & (ang < k + half) if k < 180 else ang >= k - half
        if not sel.any():
            continue
        r = float(np.median(vj[sel] / ref[sel]))
        c = float(np.median(vj[sel]))
        err_r = float(np.sum((r * ref[sel] - vj[sel]) ** 2))
        err_c = float(np.sum((np.minimum(c, ref[sel]) - vj[sel]) ** 2))
        at = float(np.mean(ang[sel]))
        rows.append((at, 1.0, c) if err_c < err_r else (at, r, no_cap))
    if rows[0][0] > 0.5:
        rows.insert(0, (0.0, 1.0, no_cap))
    if rows[-1][0] < 179.5:
        rows.append((180.0, 0.0, 0.0))
    rows = [r for i, r in enumerate(rows) if i == 0 or r[0] > rows[i - 1][0]]  # bins are disjoint
    angles = np.array([r[0] for r in rows])
    ratio = np.minimum.accumulate(np.clip([r[1] for r in rows], 0.0, 1.0))
    cap = np.minimum.accumulate(np.clip([r[2] for r in rows], 0.0, no_cap))
    return (
        tuple(float(x) for x in angles),
        tuple(float(x) for x in ratio),
        tuple(float(x) for x in cap),
    )


VERTICAL_COMMAND_MIN_M = 8.0
"""Vertical legs at least this long reach their rate; shorter ones say little about it."""


def _follows_vertical_commands(
    observed: Sequence[tuple[FlightLog, ObservedLegs]],
) -> bool | None:
    """Whether the vehicle climbs and descends at the speed each leg commands.

    Over the long vertical legs of flights with their missions, the peak vertical speed
    is compared with the leg's commanded climb or descent rate (which DO_CHANGE_SPEED
    types 2 and 3 set, :func:`app.core.mission.legs.plan_legs`). A vehicle that follows
    them keeps ``peak / commanded`` steady; one that flies its own rates (ArduCopter's
    WPNAV_SPEED_UP / _DN in the project's simulator) keeps ``peak`` steady. The smaller
    spread (log scale, about each direction's median) decides. None (not seen) when
    fewer than 4 such legs or commands that vary by less than 15 %.
    """
    peak: dict[bool, list[float]] = {True: [], False: []}  # climbing?
    cmd: dict[bool, list[float]] = {True: [], False: []}
    for f, ob in observed:
        if not f.legs or f.from_track:
            continue
        by_item = {lg.item_index: lg for lg in f.legs if lg.kind == "waypoint"}
        h, v = ob.horizontal_m, ob.vertical_m
        for j in range(ob.seq.size):
            lg = by_item.get(int(ob.seq[j]) + f.seq_offset)
            if lg is None or abs(v[j]) < VERTICAL_COMMAND_MIN_M or h[j] > 2.0 + 0.2 * abs(v[j]):
                continue
            up = bool(v[j] < 0)
            peak[up].append(float(ob.peak_speed_mps[j]))
            cmd[up].append(lg.climb_speed_mps if up else lg.descent_speed_mps)
    n = len(peak[True]) + len(peak[False])
    if n < 4:
        return None
    spread_follow, spread_own, spread_cmd = [], [], []
    for up in (True, False):
        if not peak[up]:
            continue
        lp, lc = np.log(np.maximum(peak[up], 1e-3)), np.log(np.maximum(cmd[up], 1e-3))
        spread_follow.append((lp - lc) - np.median(lp - lc))
        spread_own.append(lp - np.median(lp))
        spread_cmd.append(lc - np.median(lc))
    if float(np.std(np.concatenate(spread_cmd))) < 0.15:
        return None
    follow = float(np.sum(np.concatenate(spread_follow) ** 2))
    own = float(np.sum(np.concatenate(spread_own) ** 2))
    return follow <= own


ACCEL_GRID = np.geomspace(0.2, 10.0, 60)


def _fit_accelerations(
    observed: Sequence[tuple[FlightLog, ObservedLegs]],
    speed_ratio: float,
    takeoff: float | None,
    climb: float | None,
    descent: float | None,
    nav: NavigationLimits,
) -> tuple[float | None, float | None, float, int]:
    """Effective horizontal and vertical accelerations and the waypoint overhead.

    Each observed level or vertical leg (not the last, which may hold the landing) is
    timed by the profile's trapezoid (:func:`app.core.mission.profile.trapezoid`) from its
    observed entry and exit speeds up to its speed limit (commanded x ``speed_ratio``,
    else the fastest plateau seen; vertical: the fitted rate); the accelerations on a grid
    (0.2-10 m/s^2) and the overhead (legs ending at rest, least squares for each pair)
    minimise the squared leg-time error.
    """
    from app.core.mission.profile import trapezoid  # profile imports this module

    lv: dict[str, list[float]] = {k: [] for k in ("L", "vmax", "va", "vb", "y", "stop")}
    vv: dict[str, list[float]] = {k: [] for k in ("L", "vmax", "va", "vb", "y", "stop")}
    plateau: list[float] = []
    for _, ob in observed:
        long_level = (ob.horizontal_m > LEVEL_MIN_M) & (
            np.abs(ob.vertical_m) < 0.3 * ob.horizontal_m
        )
        plateau += list(ob.peak_speed_mps[long_level])
    v_plateau = float(np.percentile(plateau, 90)) if plateau else None
    for _, ob in observed:
        h, v = ob.horizontal_m, ob.vertical_m
        level = (h > 5.0) & (np.abs(v) < 0.5 * h)
        vertical = (np.abs(v) > 3.0) & (h < 2.0 + 0.2 * np.abs(v))
        for j in range(ob.seq.size - 1):
            if ob.peak_speed_mps[j] < 0.3 or not (level[j] or vertical[j]):
                continue
            if level[j]:
                c = ob.commanded_speed_mps[j]
                vmax = (
                    c * speed_ratio
                    if math.isfinite(c)
                    else max(ob.peak_speed_mps[j], v_plateau or 0)
                )
                dst = lv
            else:
                if v[j] < 0:
                    fitted = takeoff if ob.takeoff[j] else climb
                    vmax = fitted or (
                        nav.takeoff_speed_mps if ob.takeoff[j] else nav.climb_speed_mps
                    )
                else:
                    vmax = descent or nav.descent_speed_mps
                dst = vv
            vmax = max(vmax, 0.1)
            dst["L"].append(float(np.hypot(h[j], v[j])))
            dst["vmax"].append(vmax)
            dst["va"].append(min(float(ob.entry_speed_mps[j]), vmax))
            dst["vb"].append(min(float(ob.exit_speed_mps[j]), vmax))
            dst["y"].append(float(ob.duration_s[j] - ob.hold_s[j]))
            dst["stop"].append(float(ob.exit_speed_mps[j] < STOP_SPEED_MPS))
    n_legs = len(lv["L"]) + len(vv["L"])
    if n_legs < 3:
        return None, None, 0.0, n_legs

    def residuals(d: dict[str, list[float]]) -> tuple[FloatArray, FloatArray]:
        """Observed minus trapezoid time, shape (G, n), and the stop flags, shape (n,)."""
        if not d["L"]:
            return np.zeros((ACCEL_GRID.size, 0)), np.zeros(0)
        g = ACCEL_GRID[:, None]
        arr = {k: np.broadcast_to(np.asarray(v, dtype=float), (ACCEL_GRID.size, len(v)))
               for k, v in d.items()}  # fmt: skip
        shape = arr["L"].shape
        _, t, _ = trapezoid(
            arr["L"].ravel(), arr["vmax"].ravel(), np.broadcast_to(g, shape).ravel(),
            arr["va"].ravel(), arr["vb"].ravel(),
        )  # fmt: skip
        pred = t.sum(axis=1).reshape(shape)
        return arr["y"] - pred, np.asarray(d["stop"], dtype=float)

    r_h, s_h = residuals(lv)
    r_v, s_v = residuals(vv)
    # SSE(gh, gv, o) = sum (r - o s)^2, o the least-squares overhead (clipped) per pair.
    n_stop = float(s_h.sum() + s_v.sum())
    rs = (r_h @ s_h)[:, None] + (r_v @ s_v)[None, :]
    o = np.clip(rs / n_stop, *BOUNDS["waypoint_overhead_s"]) if n_stop > 0 else np.zeros_like(rs)
    rr = (r_h**2).sum(axis=1)[:, None] + (r_v**2).sum(axis=1)[None, :]
    sse = rr - 2 * o * rs + o**2 * n_stop
    gh, gv = np.unravel_index(int(np.argmin(sse)), sse.shape)
    a_h = float(ACCEL_GRID[gh]) if lv["L"] else None
    a_v = float(ACCEL_GRID[gv]) if vv["L"] else None
    return a_h, a_v, float(o[gh, gv]), n_legs


def _time_lost_x(v_p: FloatArray, v_a: FloatArray, v_b: FloatArray) -> FloatArray:
    va = np.minimum(v_a, v_p)
    vb = np.minimum(v_b, v_p)
    return np.asarray(((v_p - va) ** 2 + (v_p - vb) ** 2) / (2 * np.maximum(v_p, 1e-3)))


def fit_flight_model(
    flights: Sequence[FlightLog], nav: NavigationLimits | None = None, *, refine: bool = True
) -> FlightModel:
    """Fit a :class:`FlightModel` to flights with mission progress (module notes).

    Parameters
    ----------
    flights : sequence of FlightLog
    nav : NavigationLimits, optional
        The profile's limits (recorded in ``source`` for reference).
    refine : bool
        Tune the first estimates on the flights' item times (:func:`refine_on_missions`);
        False keeps the first estimates, each measured on its own (they are also in
        ``source["first_estimates"]``).

    Raises
    ------
    ValueError
        When no flight has mission progress with at least 3 legs.
    """
    nav = nav or NavigationLimits()
    observed: list[tuple[FlightLog, ObservedLegs]] = []
    skipped: list[str] = []
    for f in flights:
        ob = observe_legs(f)
        if ob is None or ob.seq.size < 3:
            skipped.append(f.record.source or "record")
            continue
        observed.append((f, ob))
    if not observed:
        raise ValueError(
            "no flight with mission progress (mission_seq changing in the air over at least "
            f"3 legs): {', '.join(skipped) or 'none given'}"
        )

    # --- speed reached vs commanded, and the legs' kinds
    ratios: list[float] = []
    corners: list[tuple[float, float, float]] = []
    for _, ob in observed:
        h, v = ob.horizontal_m, ob.vertical_m
        level = (h > LEVEL_MIN_M) & (np.abs(v) < 0.3 * h)
        # Only legs that held their speed for a while reached what was commanded.
        ok = level & np.isfinite(ob.commanded_speed_mps) & (ob.plateau_s >= PLATEAU_MIN_S)
        ratios += list(ob.peak_speed_mps[ok] / ob.commanded_speed_mps[ok])
        chord = ob.end_ned_m - ob.start_ned_m
        for j in range(ob.seq.size - 1):
            if not (h[j] > 5.0 and h[j + 1] > 5.0 and ob.hold_s[j] == 0.0):
                continue
            if abs(v[j]) > 0.5 * h[j] or abs(v[j + 1]) > 0.5 * h[j + 1]:
                continue
            c1, c2 = chord[j], chord[j + 1]
            cos_t = float(np.dot(c1, c2) / (np.linalg.norm(c1) * np.linalg.norm(c2)))
            ref = min(ob.peak_speed_mps[j], ob.peak_speed_mps[j + 1])
            if ref < 0.5:
                continue
            angle = math.degrees(math.acos(float(np.clip(cos_t, -1.0, 1.0))))
            corners.append((angle, min(float(ob.exit_speed_mps[j]), ref), ref))
    speed_ratio = float(np.clip(np.median(ratios), *BOUNDS["speed_ratio"])) if ratios else 1.0

    table = _fit_corners(corners)

    rates: dict[str, list[FloatArray]] = {"takeoff": [], "climb": [], "descent": [], "land": []}
    for f, ob in observed:
        for which, values in _vertical_rates(f.record, ob).items():
            rates[which].append(values)

    # Peak vertical speeds of vertical legs: the fallback where no steady climb or
    # descent was long enough (a 10 m takeoff at 1 m/s^2 never settles).
    peaks: dict[str, list[float]] = {"takeoff": [], "climb": [], "descent": [], "land": []}
    for _, ob in observed:
        h, v = ob.horizontal_m, ob.vertical_m
        for j in range(ob.seq.size):
            if abs(v[j]) < 3.0 or h[j] > 2.0 + 0.2 * abs(v[j]) or ob.peak_speed_mps[j] < 0.2:
                continue
            kind = ("takeoff" if ob.takeoff[j] else "climb") if v[j] < 0 else "descent"
            peaks[kind].append(float(ob.peak_speed_mps[j]))

    def rate(which: str) -> float | None:
        vals = np.concatenate(rates[which]) if rates[which] else np.zeros(0)
        if vals.size >= 20:  # at least 2 s of steady flight at 10 Hz
            return float(np.clip(np.median(vals), 0.05, 20.0))
        if peaks[which]:
            return float(np.clip(np.median(peaks[which]), 0.05, 20.0))
        return None

    follows = _follows_vertical_commands(observed)
    # --- accelerations and overhead: the profile's trapezoid fitted to the leg times
    a_h, a_v, overhead, n_accel_legs = _fit_accelerations(
        observed, speed_ratio, rate("takeoff"), rate("climb"), rate("descent"), nav
    )

    piecewise = FlightModel(
        speed_ratio=speed_ratio,
        takeoff_speed_mps=rate("takeoff"),
        climb_speed_mps=rate("climb"),
        descent_speed_mps=rate("descent"),
        land_speed_mps=rate("land"),
        horizontal_accel_mps2=a_h,
        vertical_accel_mps2=a_v,
        corner_angle_deg=CORNER_KNOTS_DEG if table is None else table[0],
        corner_speed_ratio=None if table is None else table[1],
        corner_speed_cap_mps=None if table is None else table[2],
        waypoint_overhead_s=overhead,
        vertical_speed_commands=follows is not False,
    )
    # The fastest vertical flight of each kind the logs show: a rate tuned on leg times
    # never goes beyond it (otherwise a low acceleration and an unreached rate can trade
    # off, which times short legs and misses long ones).
    seen_max = {
        k: max([float(np.max(v)) for v in rates[k] if v.size] + peaks[k], default=0.0)
        for k in rates
    }
    model, refined = (
        refine_on_missions(
            piecewise,
            observed,
            nav,
            rate_max_mps={f"{k}_speed_mps": v for k, v in seen_max.items() if v > 0},
        )
        if refine
        else (piecewise, {"refined": False})
    )
    first = {
        k: v for k, v in piecewise.to_dict().items() if k not in ("kind", "residuals", "source")
    }
    res = _residuals(model, observed, nav)
    errs = np.asarray(res["flight_time_rel_errors"], dtype=float)
    time_err = max(float(np.sqrt(np.mean(errs**2))) if errs.size else 0.1, TIME_ERROR_FLOOR_REL)
    return replace(
        model,
        time_error_rel=min(time_err, 1.0),
        residuals=res,
        source={
            "n_flights": len(observed),
            "skipped": skipped,
            "with_mission": sum(1 for f, _ in observed if f.legs),
            "from_track": sum(1 for f, _ in observed if f.from_track),
            "n_level_legs_for_speed": len(ratios),
            "n_corners": len(corners),
            "n_legs_for_accel": n_accel_legs,
            "n_vertical_samples": {k: int(sum(v.size for v in vs)) for k, vs in rates.items()},
            "refined": refined,
            "first_estimates": first,
            "vertical_speed_commands_seen": follows is not None,
            "profile_navigation": {
                "cruise_speed_mps": nav.cruise_speed_mps,
                "climb_speed_mps": nav.climb_speed_mps,
                "descent_speed_mps": nav.descent_speed_mps,
                "horizontal_accel_mps2": nav.horizontal_accel_mps2,
            },
        },
    )


REFINE_SCALE_S = 1.0
"""Soft-L1 scale of the item-time residuals (s): beyond about a second an item's error
counts linearly, so one odd item (a gust, a late switch) does not pull every parameter."""
REFINE_MIN_ITEMS = 8
REFINE_MAX_FLIGHTS = 12
"""At most this many flights' item times are refined on (evenly chosen among those given)."""
JERK_START_MPS3 = 2.0
"""Where the jerk-limited starts begin (between ArduCopter's 1 and PX4's 4 m/s^3)."""
_RATES = ("takeoff_speed_mps", "climb_speed_mps", "descent_speed_mps", "land_speed_mps")
_CORNER_SCALE_BOUNDS = (0.2, 5.0)


def _observed_items(f: FlightLog, ob: ObservedLegs) -> tuple[NDArray[np.int64], FloatArray]:
    """Mission items in the order flown and the seconds each took in the log.

    An item is over when the autopilot switches away from it. After a jump back (DO_JUMP)
    the items flown again are not counted on their own: their time goes to the first item
    beyond the furthest one reached, as :func:`_item_ends` counts it in the prediction.
    """
    items = ob.seq + f.seq_offset
    reached = np.maximum.accumulate(np.concatenate([[np.iinfo(np.int64).min], items[:-1]]))
    keep = items > reached  # one end per item, in increasing order
    return items[keep], np.diff((ob.t1_s - ob.t0_s[0])[keep], prepend=0.0)


def _item_ends(
    legs: Sequence[Leg], nav: NavigationLimits, model: FlightModel, items: NDArray[np.int64]
) -> FloatArray:
    """Time from takeoff at which the velocity profile finishes each of ``items`` (s)."""
    from app.core.mission.profile import velocity_profile  # profile imports this module

    prof = velocity_profile(legs, nav, model)
    cum = np.cumsum(prof.duration_s)
    order = np.maximum.accumulate(prof.item_index) if prof.item_index.size else prof.item_index
    k = np.searchsorted(order, items, side="right") - 1
    return np.asarray(np.where(k >= 0, cum[np.maximum(k, 0)], 0.0))


def refine_on_missions(
    model: FlightModel,
    observed: Sequence[tuple[FlightLog, ObservedLegs]],
    nav: NavigationLimits,
    rate_max_mps: dict[str, float] | None = None,
) -> tuple[FlightModel, dict[str, Any]]:
    """Tune the model's numbers so that the velocity profile times each flown item.

    The first estimates above come one piece at a time (a median speed, the slowest
    speed near a switch point, a trapezoid fitted to each leg's own entry and exit
    speeds), and their small biases add up when ``evaluate`` flies a whole mission with
    them: on simulated PX4-like vehicles every training flight was predicted 4-10 % long
    in-sample. Here the numbers are fitted to what ``evaluate`` actually computes: for
    every flight with its mission's legs, the time at which the velocity profile
    (:func:`app.core.mission.profile.velocity_profile`) finishes each mission item
    against the time the log shows (residuals in seconds, soft-L1 beyond
    :data:`REFINE_SCALE_S`; a Cauchy loss and plain least squares, also tried, timed the
    held-out missions of ``bench/bench_flight_time.py`` no better).

    Free: the speed ratio, the rates the logs showed, both accelerations, the waypoint
    overhead, a jerk limit (:func:`app.core.mission.profile.trapezoid`), a scale on the
    corner ratios' angle (so 0 degrees stays unslowed) and one on the caps (the table's
    shape is kept). Every value stays inside :data:`BOUNDS`, and a rate within 5 % of the
    fastest the logs show of its kind (``rate_max_mps``). Four starts, the first
    estimates and the profile's own navigation limits (PX4-like corners), each with
    constant accelerations and with :data:`JERK_START_MPS3`; the best end is kept.
    Nothing changes with fewer than two flights with legs or :data:`REFINE_MIN_ITEMS`
    items; beyond :data:`REFINE_MAX_FLIGHTS` flights, that many evenly chosen are used.

    Returns
    -------
    (model, summary) : the refined model, and ``{"refined", "items", "rms_s_before",
    "rms_s_after", "start"}`` for its ``source``.
    """
    from scipy.optimize import least_squares

    flights = []
    for f, ob in observed:
        if not f.legs:
            continue
        items, durations = _observed_items(f, ob)
        flights.append((tuple(f.legs), items, durations))
    if len(flights) > REFINE_MAX_FLIGHTS:
        # evenly through the given order: the cost grows with every flight, and this many
        # flights' items already pin the dozen numbers (a fleet's logs, dates in order)
        pick = np.unique(np.linspace(0, len(flights) - 1, REFINE_MAX_FLIGHTS).round())
        flights = [flights[int(k)] for k in pick]
    n_items = sum(fl[1].size for fl in flights)
    summary: dict[str, Any] = {"refined": False, "items": n_items, "flights": len(flights)}
    if len(flights) < 2 or n_items < REFINE_MIN_ITEMS:
        return model, summary

    # Routes read from tracks command every climb and descent (the vehicle's own rates, flown
    # as commanded): only the landing's slow part flies a fitted rate, so the others are not
    # free (nothing in those flights would hold them; a plan without commands flies them).
    track_only = all(f.from_track for f, _ in observed if f.legs)
    rates = ("land_speed_mps",) if track_only else _RATES
    names = ["speed_ratio", *(r for r in rates if getattr(model, r) is not None)]
    names += [a for a in ("horizontal_accel_mps2", "vertical_accel_mps2") if getattr(model, a)]
    corners = model.corner_speed_ratio is not None
    base_ratio = np.asarray(model.corner_speed_ratio or (), dtype=float)
    angles = np.asarray(model.corner_angle_deg, dtype=float)
    base_cap = np.asarray(model.corner_speed_cap_mps or (), dtype=float)
    lo = [math.log(BOUNDS[n][0]) for n in names] + [BOUNDS["waypoint_overhead_s"][0]]
    caps = rate_max_mps or {}
    hi = [
        math.log(min(BOUNDS[n][1], max(1.05 * caps.get(n, math.inf), 1.001 * getattr(model, n))))
        for n in names
    ] + [BOUNDS["waypoint_overhead_s"][1]]
    if corners:
        lo += [math.log(_CORNER_SCALE_BOUNDS[0])] * 2
        hi += [math.log(_CORNER_SCALE_BOUNDS[1])] * 2
    lo += [math.log(BOUNDS["jerk_mps3"][0])]
    hi += [math.log(BOUNDS["jerk_mps3"][1])]
    lo_a, hi_a = np.array(lo), np.array(hi)

    def build(x: FloatArray, ratio: FloatArray, cap: FloatArray) -> FlightModel:
        fields: dict[str, Any] = {n: float(math.exp(v)) for n, v in zip(names, x, strict=False)}
        fields["waypoint_overhead_s"] = float(x[len(names)])
        fields["jerk_mps3"] = float(math.exp(x[-1]))
        if corners:
            # The ratio's angle is scaled, not its value: a waypoint straight ahead
            # (0 degrees) is never slowed for, and the table keeps its shape.
            k_a, k_c = math.exp(x[-3]), math.exp(x[-2])
            fields["corner_speed_ratio"] = tuple(
                float(v) for v in np.interp(np.minimum(angles * k_a, 180.0), angles, ratio)
            )
            fields["corner_speed_cap_mps"] = tuple(
                float(v) for v in np.where(cap >= 100.0, 100.0, np.clip(cap * k_c, 0, 100))
            )
        return replace(model, **fields)

    def residuals(x: FloatArray, ratio: FloatArray, cap: FloatArray) -> FloatArray:
        m = build(np.clip(x, lo_a, hi_a), ratio, cap)
        out = [
            np.diff(_item_ends(legs, nav, m, items), prepend=0.0) - obs
            for legs, items, obs in flights
        ]
        return np.concatenate(out)

    def start(values: dict[str, float], overhead: float, jerk: float) -> FloatArray:
        x = [math.log(values[n]) for n in names] + [overhead] + ([0.0, 0.0] if corners else [])
        x.append(math.log(jerk))
        eps = 1e-6
        return np.clip(np.array(x), lo_a + eps, hi_a - eps)

    fitted = {n: float(getattr(model, n)) for n in names}
    profile = {
        "speed_ratio": 1.0,
        "takeoff_speed_mps": nav.takeoff_speed_mps,
        "climb_speed_mps": nav.climb_speed_mps,
        "descent_speed_mps": nav.descent_speed_mps,
        "land_speed_mps": nav.land_speed_mps,
        "horizontal_accel_mps2": nav.horizontal_accel_mps2,
        "vertical_accel_mps2": nav.up_accel_mps2,
    }
    px4_ratio = np.clip(np.cos(np.radians(np.asarray(model.corner_angle_deg))), 0.0, 1.0)
    no_jerk = BOUNDS["jerk_mps3"][1]  # a / J negligible: constant accelerations
    starts = {}
    for jerk, name in ((no_jerk, ""), (JERK_START_MPS3, ", jerk-limited")):
        starts["first estimates" + name] = (
            start(fitted, model.waypoint_overhead_s, jerk),
            base_ratio,
            base_cap,
        )
        starts["profile" + name] = (
            start({n: profile[n] for n in names}, 0.0, jerk),
            px4_ratio if corners else base_ratio,
            np.full_like(base_cap, 100.0),
        )

    def cost(r: FloatArray) -> float:
        z = (r / REFINE_SCALE_S) ** 2
        return float(np.sum(2 * (np.sqrt(1 + z) - 1)))  # least_squares' soft_l1 rho

    before = residuals(*starts["first estimates"])
    best: tuple[float, str, FloatArray, FloatArray, FloatArray, FloatArray] | None = None
    for label, (x0, ratio, cap) in starts.items():
        sol = least_squares(
            residuals,
            x0,
            bounds=(lo_a, hi_a),
            loss="soft_l1",
            f_scale=REFINE_SCALE_S,
            diff_step=0.02,
            max_nfev=60 * x0.size,
            args=(ratio, cap),
        )
        c = cost(sol.fun)  # sol.fun: the residuals at sol.x, inside the bounds
        if best is None or c < best[0]:
            best = (c, label, sol.x, ratio, cap, sol.fun)
    assert best is not None
    _, label, x, ratio, cap, after = best
    if cost(before) <= best[0]:
        return model, {**summary, "rms_s_before": _rms_s(before), "rms_s_after": _rms_s(before)}
    refined = build(np.clip(x, lo_a, hi_a), ratio, cap)
    if (refined.jerk_mps3 or 0.0) >= no_jerk / 2:
        refined = replace(refined, jerk_mps3=None)  # no jerk limit found
    return refined, {
        **summary,
        "refined": True,
        "start": label,
        "rms_s_before": _rms_s(before),
        "rms_s_after": _rms_s(after),
    }


def _rms_s(r: FloatArray) -> float:
    return float(np.sqrt(np.mean(r**2))) if r.size else 0.0


def predict_leg_times(model: FlightModel, ob: ObservedLegs, nav: NavigationLimits) -> FloatArray:
    """Time of each observed leg as the fitted model flies it (its trapezoid + hold)."""
    h, v = ob.horizontal_m, ob.vertical_m
    length = np.hypot(h, v)
    a_h = model.horizontal_accel_mps2 or nav.horizontal_accel_mps2
    a_v = model.vertical_accel_mps2 or nav.up_accel_mps2
    safe = np.maximum(length, 1e-9)
    cos_phi, sin_a = h / safe, np.abs(v) / safe
    with np.errstate(divide="ignore"):
        acc = np.minimum(
            np.where(cos_phi > 1e-6, a_h / np.maximum(cos_phi, 1e-6), np.inf),
            np.where(sin_a > 1e-6, a_v / np.maximum(sin_a, 1e-6), np.inf),
        )
    vp = np.maximum(ob.peak_speed_mps, 1e-3)
    # The peak speed the model would reach on this leg's length (triangle when short).
    va, vb = np.minimum(ob.entry_speed_mps, vp), np.minimum(ob.exit_speed_mps, vp)
    v_tri = np.sqrt(np.maximum((2 * acc * length + va**2 + vb**2) / 2, 1e-6))
    vp = np.minimum(vp, v_tri)
    t = length / vp + _time_lost_x(vp, va, vb) / acc
    stop = ob.exit_speed_mps < STOP_SPEED_MPS
    return np.asarray(t + ob.hold_s + np.where(stop, model.waypoint_overhead_s, 0.0))


def _residuals(
    model: FlightModel, observed: Sequence[tuple[FlightLog, ObservedLegs]], nav: NavigationLimits
) -> dict[str, Any]:
    """Leg-time residuals, and each flight's time error.

    A flight with its mission's legs is predicted whole, by the velocity profile with this
    model (what ``evaluate`` will do): each item's time against the log's, and the
    airborne time. Without them, each observed leg by its own trapezoid
    (:func:`predict_leg_times`, from its observed entry and exit speeds), and the sum of
    its observed legs except the first and last (which may hold several planned legs).
    """
    from app.core.mission.profile import velocity_profile  # profile imports this module

    rel: list[float] = []
    flight_err: list[float] = []
    for f, ob in observed:
        if f.legs:
            items, obs = _observed_items(f, ob)
            pred = np.diff(_item_ends(f.legs, nav, model, items), prepend=0.0)
        else:
            pred = predict_leg_times(model, ob, nav)
            obs = ob.duration_s
        ok = obs > MIN_PIECE_S
        rel += list((obs[ok] - pred[ok]) / obs[ok])
        if f.legs:
            air = np.flatnonzero(np.asarray(f.record["in_air"]) == 1)
            t = np.asarray(f.record["time_s"], dtype=float)
            flown = float(t[air[-1]] - t[air[0]])
            predicted = velocity_profile(f.legs, nav, model).total_time_s
            flight_err.append((flown - predicted) / flown)
        else:
            inner = ok.copy()
            inner[0] = inner[-1] = False
            if inner.any():
                flight_err.append(
                    float((np.sum(obs[inner]) - np.sum(pred[inner])) / np.sum(obs[inner]))
                )
    r = np.asarray(rel)
    return {
        "n_legs": int(r.size),
        "leg_time_rel_mean": float(np.mean(r)) if r.size else None,
        "leg_time_rel_std": float(np.std(r)) if r.size else None,
        "leg_time_rel_p90_abs": float(np.percentile(np.abs(r), 90)) if r.size else None,
        "flight_time_rel_errors": flight_err,
    }
