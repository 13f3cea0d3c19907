"""Velocity profile: legs turned into constant-velocity segments ``(v_v, v_h, T_i)``, Eq. (17).

Model (PX4-like, documented so that it can be checked by hand):

* Each leg is a straight 3-D line of length ``L = hypot(H, V)`` (``H`` horizontal,
  ``V`` vertical). The vehicle moves along it, so the horizontal and vertical components
  start and arrive together. With ``cos_phi = H / L`` and ``sin_phi = |V| / L`` the
  path speed is limited to ``v_max = min(v_h,max / cos_phi, v_z,max / sin_phi)`` and the
  path acceleration to ``a = min(a_h / cos_phi, a_z / sin_phi)``, so that each component
  stays within its own limit (``v_z,max`` and ``a_z`` are the climb or the descent
  values, as the leg climbs or descends).
* Speed along the leg is a trapezoid (or a triangle when the leg is too short):
  acceleration from the entry speed ``v_a`` to the peak ``v_p``, cruise at ``v_p``,
  deceleration to the exit speed ``v_b``. Each phase is a segment of its own; an
  acceleration or deceleration phase is represented by its mean speed
  ``(v_a + v_p) / 2``, which gives its exact duration and distance.
* Between two consecutive moving legs the vehicle keeps
  ``v_j = min(v_max,in, v_max,out) * max(0, cos theta)`` (``theta``: the turn angle),
  capped at ``sqrt(a L)`` of both legs so that each leg can always reach its exit speed.
  It stops (``v_j = 0``) before and after a takeoff or landing leg, at a target with a
  hold time, at the start and at the end. So a straight line of waypoints is flown
  without stopping and a 90-degree corner with a stop, as PX4's trajectory generator
  roughly does.
* A hold is a segment at ``v_v = v_h = 0`` (hover) of the hold time.

With a vehicle's fitted :class:`app.core.mission.flight_model.FlightModel` (``flight=``)
the same model runs on the speeds and accelerations that vehicle reaches
(:func:`app.core.mission.flight_model.apply_flight_model`), the junction speed is
``min(r(theta) min(v_max,in, v_max,out), cap(theta))`` with the fitted corner ratio
and cap instead of ``cos theta``, and every stop before the last leg adds the fitted
waypoint overhead as hover (to the hold segment).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.core.mission.flight_model import FlightModel, apply_flight_model
from app.core.mission.legs import Leg
from app.core.vehicle import NavigationLimits

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

PHASES = ("accel", "cruise", "decel", "hold")
_EPS = 1e-9


@dataclass(frozen=True, eq=False)
class VelocityProfile:
    """Segments of constant velocity, in flight order. All arrays have shape (S,).

    Attributes
    ----------
    v_v_mps : vertical velocity, NED (positive down, climbing < 0).
    v_h_mps : horizontal speed (>= 0).
    duration_s : T_i of Eq. (17).
    distance_m : 3-D path length flown in the segment.
    horizontal_m : horizontal distance flown in the segment.
    leg_index : index into the legs the profile was built from.
    item_index : mission item (sequence number) the segment belongs to.
    phase : ``"accel"``, ``"cruise"``, ``"decel"`` or ``"hold"``.
    n_legs : number of legs the profile was built from.
    """

    v_v_mps: FloatArray
    v_h_mps: FloatArray
    duration_s: FloatArray
    distance_m: FloatArray
    horizontal_m: FloatArray
    leg_index: IntArray
    item_index: IntArray
    phase: NDArray[np.str_]
    n_legs: int

    @property
    def total_time_s(self) -> float:
        return float(np.sum(self.duration_s))

    @property
    def end_time_s(self) -> FloatArray:
        """Time at the end of each segment from the start, s, shape (S,)."""
        return np.cumsum(self.duration_s)


@dataclass(frozen=True, eq=False)
class LegKinematics:
    """Per-leg trapezoid (shape (L,) each): speeds along the path and phase durations/lengths."""

    v_entry_mps: FloatArray
    v_peak_mps: FloatArray
    v_exit_mps: FloatArray
    cos_phi: FloatArray
    sin_phi_signed: FloatArray
    """``V / L``: positive when descending (NED)."""
    duration_s: FloatArray
    """Shape (L, 3): accel, cruise, decel."""
    length_m: FloatArray
    """Shape (L, 3): path length of each phase."""


def path_limits(
    horizontal_m: FloatArray,
    vertical_m: FloatArray,
    v_h_max: FloatArray,
    v_climb: FloatArray,
    v_descent: FloatArray,
    nav: NavigationLimits,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    length = np.hypot(horizontal_m, vertical_m)
    safe = np.where(length > _EPS, length, 1.0)
    cos_phi = np.where(length > _EPS, horizontal_m / safe, 1.0)
    sin_s = np.where(length > _EPS, vertical_m / safe, 0.0)
    sin_a = np.abs(sin_s)
    descending = sin_s > 0
    v_z = np.where(descending, v_descent, v_climb)
    a_z = np.where(descending, nav.down_accel_mps2, nav.up_accel_mps2)
    with np.errstate(divide="ignore"):
        v_max = np.minimum(
            np.where(cos_phi > _EPS, v_h_max / np.maximum(cos_phi, _EPS), np.inf),
            np.where(sin_a > _EPS, v_z / np.maximum(sin_a, _EPS), np.inf),
        )
        acc = np.minimum(
            np.where(cos_phi > _EPS, nav.horizontal_accel_mps2 / np.maximum(cos_phi, _EPS), np.inf),
            np.where(sin_a > _EPS, a_z / np.maximum(sin_a, _EPS), np.inf),
        )
    return length, cos_phi, sin_s, v_max, acc


def speed_change_s(dv_mps: FloatArray, accel_mps2: FloatArray, jerk_mps3: float) -> FloatArray:
    """Time of a jerk-limited (S-curve) speed change by ``dv`` at most ``a``, shape of ``dv``.

    ``dv / a + a / J`` when the acceleration limit is reached (``dv >= a^2 / J``), else
    ``2 sqrt(dv / J)``; the profile is symmetric, so the distance flown is the mean of the
    two speeds times this time, as for a constant acceleration.
    """
    dv = np.maximum(dv_mps, 0.0)
    a = accel_mps2
    return np.asarray(
        np.where(dv >= a * a / jerk_mps3, dv / a + a / jerk_mps3, 2 * np.sqrt(dv / jerk_mps3))
    )


def trapezoid(
    length_m: FloatArray,
    v_max_mps: FloatArray,
    accel_mps2: FloatArray,
    v_a: FloatArray,
    v_b: FloatArray,
    jerk_mps3: float | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Peak speed, phase durations and phase lengths of a trapezoidal speed profile.

    Parameters
    ----------
    length_m, v_max_mps, accel_mps2, v_a, v_b : ndarray, shape (L,)
        Path length, speed limit, acceleration limit, entry and exit speeds. Requires
        ``|v_a^2 - v_b^2| <= 2 a L`` (guaranteed by the junction-speed cap).
    jerk_mps3 : float, optional
        A jerk limit: each speed change is an S-curve (:func:`speed_change_s`) and the peak
        speed of a leg too short for its limit is found by bisection. None: constant
        accelerations (the PX4-like default).

    Returns
    -------
    v_peak : ndarray, shape (L,)
    duration_s, phase_length_m : ndarray, shape (L, 3)
        Accel, cruise, decel.
    """
    if jerk_mps3 is not None:
        return _s_curve(length_m, v_max_mps, accel_mps2, v_a, v_b, jerk_mps3)
    a = accel_mps2
    d_acc = (v_max_mps**2 - v_a**2) / (2 * a)
    d_dec = (v_max_mps**2 - v_b**2) / (2 * a)
    full = d_acc + d_dec <= length_m
    v_tri = np.sqrt(np.maximum((2 * a * length_m + v_a**2 + v_b**2) / 2, 0.0))
    v_p = np.where(full, v_max_mps, np.minimum(v_tri, v_max_mps))
    v_p = np.maximum(v_p, np.maximum(v_a, v_b))
    l_acc = np.clip((v_p**2 - v_a**2) / (2 * a), 0.0, length_m)
    l_dec = np.clip((v_p**2 - v_b**2) / (2 * a), 0.0, length_m - l_acc)
    l_cru = np.maximum(length_m - l_acc - l_dec, 0.0)
    t_acc = (v_p - v_a) / a
    t_dec = (v_p - v_b) / a
    # A cruise at (near) zero speed takes (near) forever, never no time: a leg's time is
    # only zero when it has no length left to cruise.
    t_cru = np.where(l_cru > 0, l_cru / np.maximum(v_p, _EPS), 0.0)
    return v_p, np.column_stack([t_acc, t_cru, t_dec]), np.column_stack([l_acc, l_cru, l_dec])


def _s_curve(
    length_m: FloatArray,
    v_max_mps: FloatArray,
    accel_mps2: FloatArray,
    v_a: FloatArray,
    v_b: FloatArray,
    jerk_mps3: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`trapezoid` with jerk-limited speed changes (same returns)."""
    a = np.broadcast_to(accel_mps2, np.shape(length_m))
    v_a, v_b = np.broadcast_to(v_a, a.shape), np.broadcast_to(v_b, a.shape)

    def phases(v_p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        t_acc = speed_change_s(v_p - v_a, a, jerk_mps3)
        t_dec = speed_change_s(v_p - v_b, a, jerk_mps3)
        return t_acc, t_dec, (v_a + v_p) / 2 * t_acc, (v_p + v_b) / 2 * t_dec

    lo = np.maximum(v_a, v_b)
    top = hi = np.maximum(v_max_mps, lo)
    _, _, la, ld = phases(top)
    full = la + ld <= length_m
    for _ in range(30):  # the distance grows with the peak: bisection on it (1e-9 of it)
        mid = (lo + hi) / 2
        _, _, la, ld = phases(mid)
        over = la + ld > length_m
        hi = np.where(over, mid, hi)
        lo = np.where(over, lo, mid)
    v_p = np.where(full, top, lo)
    t_acc, t_dec, l_acc, l_dec = phases(v_p)
    # A leg too short even for the entry-to-exit change (the junction cap is a constant-
    # acceleration one): the phases keep their mean speeds and shrink to the leg.
    squeeze = np.where(l_acc + l_dec > length_m, length_m / np.maximum(l_acc + l_dec, _EPS), 1.0)
    t_acc, t_dec, l_acc, l_dec = t_acc * squeeze, t_dec * squeeze, l_acc * squeeze, l_dec * squeeze
    l_cru = np.maximum(length_m - l_acc - l_dec, 0.0)
    # A cruise at (near) zero speed takes (near) forever, never no time: a leg's time is
    # only zero when it has no length left to cruise.
    t_cru = np.where(l_cru > 0, l_cru / np.maximum(v_p, _EPS), 0.0)
    return v_p, np.column_stack([t_acc, t_cru, t_dec]), np.column_stack([l_acc, l_cru, l_dec])


def leg_kinematics(
    legs: Sequence[Leg], nav: NavigationLimits, flight: FlightModel | None = None
) -> LegKinematics:
    """Entry/peak/exit speeds and phase durations of every leg (see the module notes)."""
    legs, nav = apply_flight_model(legs, nav, flight)
    n = len(legs)
    h = np.fromiter((lg.horizontal_m for lg in legs), float, n)
    v = np.fromiter((lg.vertical_m for lg in legs), float, n)
    vh_max = np.fromiter((lg.horizontal_speed_mps for lg in legs), float, n)
    v_cl = np.fromiter((lg.climb_speed_mps for lg in legs), float, n)
    v_de = np.fromiter((lg.descent_speed_mps for lg in legs), float, n)
    hold = np.fromiter((lg.hold_s for lg in legs), float, n)
    kinds = np.array([lg.kind for lg in legs], dtype="<U10")
    dn = np.fromiter((lg.north_m for lg in legs), float, n)
    de = np.fromiter((lg.east_m for lg in legs), float, n)
    dd = np.fromiter((lg.down_m for lg in legs), float, n)

    length, cos_phi, sin_s, v_max, acc = path_limits(h, v, vh_max, v_cl, v_de, nav)

    # Junction speeds between leg k and k + 1 (k = 0..n-2).
    d = np.column_stack(
        [np.diff(dn, prepend=0.0), np.diff(de, prepend=0.0), np.diff(dd, prepend=0.0)]
    )
    dnorm = np.linalg.norm(d, axis=1)
    moving = length > _EPS
    v_exit = np.zeros(n)
    if n > 1:
        cos_turn = np.sum(d[:-1] * d[1:], axis=1) / np.maximum(dnorm[:-1] * dnorm[1:], _EPS)
        stop_kinds = (kinds == "takeoff") | (kinds == "land") | (kinds == "hold")
        can_flow = moving[:-1] & moving[1:] & (hold[:-1] <= 0) & ~stop_kinds[:-1] & ~stop_kinds[1:]
        v_in_out = np.minimum(v_max[:-1], v_max[1:])
        fitted = (
            None
            if flight is None
            else flight.corner_speed(np.arccos(np.clip(cos_turn, -1.0, 1.0)), v_in_out)
        )
        v_j = v_in_out * np.maximum(cos_turn, 0.0) if fitted is None else fitted
        v_j = np.minimum(v_j, np.sqrt(np.minimum(acc[:-1] * length[:-1], acc[1:] * length[1:])))
        v_exit[:-1] = np.where(can_flow, v_j, 0.0)
    v_entry = np.concatenate([[0.0], v_exit[:-1]])
    safe_acc = np.where(np.isfinite(acc), acc, 1.0)
    safe_vmax = np.where(np.isfinite(v_max), v_max, 0.0)
    jerk = None if flight is None else flight.jerk_mps3
    v_p, t, ln = trapezoid(length, safe_vmax, safe_acc, v_entry, v_exit, jerk)
    t = np.where(moving[:, None], t, 0.0)
    ln = np.where(moving[:, None], ln, 0.0)
    return LegKinematics(v_entry, v_p, v_exit, cos_phi, sin_s, t, ln)


def velocity_profile(
    legs: Sequence[Leg], nav: NavigationLimits, flight: FlightModel | None = None
) -> VelocityProfile:
    """Segments ``(v_v, v_h, T_i)`` the vehicle flies for the given legs.

    Parameters
    ----------
    legs : sequence of Leg, length L
        From :func:`app.core.mission.legs.plan_legs`.
    nav : NavigationLimits
        Acceleration limits (speed limits come with each leg).
    flight : FlightModel, optional
        The vehicle's fitted flight behaviour (module notes); None: the PX4-like model.

    Returns
    -------
    VelocityProfile
        At most 4 segments per leg (accel, cruise, decel, hold); phases of zero duration
        are left out.
    """
    n = len(legs)
    if n == 0:
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return VelocityProfile(z, z, z, z, z, zi, zi, np.zeros(0, dtype="<U6"), 0)
    k = leg_kinematics(legs, nav, flight)
    hold = np.fromiter((lg.hold_s for lg in legs), float, n)
    if flight is not None and flight.waypoint_overhead_s > 0 and n > 1:
        stops = np.zeros(n, dtype=bool)
        stops[:-1] = (k.v_exit_mps[:-1] <= 1e-9) & (k.duration_s[:-1].sum(axis=1) > 0)
        hold = hold + np.where(stops, flight.waypoint_overhead_s, 0.0)
    items = np.fromiter((lg.item_index for lg in legs), np.int64, n)
    speed = np.column_stack(
        [
            (k.v_entry_mps + k.v_peak_mps) / 2,
            k.v_peak_mps,
            (k.v_peak_mps + k.v_exit_mps) / 2,
            np.zeros(n),
        ]
    )
    duration = np.column_stack([k.duration_s, hold])
    length = np.column_stack([k.length_m, np.zeros(n)])
    keep = (duration > _EPS).ravel()
    v_path = speed.ravel()[keep]
    cos_phi = np.repeat(k.cos_phi, 4)[keep]
    sin_s = np.repeat(k.sin_phi_signed, 4)[keep]
    dist = length.ravel()[keep]
    return VelocityProfile(
        v_v_mps=v_path * sin_s,
        v_h_mps=v_path * cos_phi,
        duration_s=duration.ravel()[keep],
        distance_m=dist,
        horizontal_m=dist * cos_phi,
        leg_index=np.repeat(np.arange(n, dtype=np.int64), 4)[keep],
        item_index=np.repeat(items, 4)[keep],
        phase=np.tile(np.array(PHASES, dtype="<U6"), n)[keep],
        n_legs=n,
    )
