"""A PX4-like AUTO.MISSION navigator flying the legs of :func:`app.core.mission.legs.plan_legs`.

Model (a kinematic point mass with PX4's cascaded position/velocity loop and limits):

* Along each leg the desired velocity points at the leg's target, with path speed
  ``min(s_lim, sqrt(v_exit^2 + 2 a_path d), v_exit + K_p d)``: the leg's horizontal and
  vertical limits (``s_lim``: each component within its own limit, so the line is kept),
  a braking curve to the exit speed, and a position gain ``K_p`` (PX4 MPC_XY_P ~ 0.95)
  that stops it smoothly at a target.
* The exit speed at a junction is ``min(v_in, v_out) max(0, cos turn)``; zero before and
  after takeoff and landing legs, at holds and at the end (the rule of the velocity
  profile, app.core.mission.profile, so both read a mission alike).
* A velocity loop (gain ``K_v``) commands acceleration, limited to MPC_ACC_HOR,
  MPC_ACC_UP_MAX and MPC_ACC_DOWN_MAX, and the acceleration slews at most MPC_JERK_AUTO.
* A target is reached inside the leg's acceptance radius (NAV_ACC_RAD) horizontally and
  NAV_MC_ALT_RAD (0.8 m) vertically; then the hold (loiter) time runs while the vehicle
  holds the target. The last landing leg ends at touchdown; PX4 disarms 2 s later
  (COM_DISARM_LAND). A mission that ends in the air holds the last target.
* Yaw turns toward the direction of travel at up to MPC_YAWRAUTO_MAX (45 deg/s).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.core.mission.legs import Leg
from app.core.vehicle import NavigationLimits

ALT_RADIUS_M = 0.8  # NAV_MC_ALT_RAD
POS_GAIN = 0.95  # MPC_XY_P
VEL_GAIN = 1.8  # velocity loop bandwidth, 1/s
JERK_MPS3 = 4.0  # MPC_JERK_AUTO
YAW_RATE_RAD_S = math.radians(45.0)  # MPC_YAWRAUTO_MAX
DISARM_AFTER_LAND_S = 2.0  # COM_DISARM_LAND
ARMED_IDLE_S = 2.0  # armed on the ground before takeoff


@dataclass(frozen=True, eq=False)
class NavChunk:
    """Navigation output for N steps (arrays of shape (N,) or (N, 3))."""

    pos_ned_m: NDArray[np.float64]
    vel_ned_mps: NDArray[np.float64]
    acc_ned_mps2: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    leg_index: NDArray[np.int64]
    mission_seq: NDArray[np.int64]
    in_air: NDArray[np.bool_]
    armed: NDArray[np.bool_]


def exit_speeds(
    legs: Sequence[Leg], nav: NavigationLimits, start_ned: Sequence[float] = (0.0, 0.0, 0.0)
) -> list[float]:
    """Speed with which each leg's target is passed (see module notes)."""
    n = len(legs)
    pts = [tuple(start_ned)] + [(lg.north_m, lg.east_m, lg.down_m) for lg in legs]
    out = [0.0] * n
    for k in range(n - 1):
        a, b = legs[k], legs[k + 1]
        d1 = [pts[k + 1][i] - pts[k][i] for i in range(3)]
        d2 = [pts[k + 2][i] - pts[k + 1][i] for i in range(3)]
        n1, n2 = math.sqrt(sum(x * x for x in d1)), math.sqrt(sum(x * x for x in d2))
        stops = {"takeoff", "land", "hold"}
        if n1 < 1e-6 or n2 < 1e-6 or a.hold_s > 0 or a.kind in stops or b.kind in stops:
            continue
        cos_t = sum(x * y for x, y in zip(d1, d2, strict=True)) / (n1 * n2)
        v1 = _path_limit(d1, a, nav)[0]
        v2 = _path_limit(d2, b, nav)[0]
        acc = min(_path_limit(d1, a, nav)[1], _path_limit(d2, b, nav)[1])
        out[k] = min(min(v1, v2) * max(cos_t, 0.0), math.sqrt(acc * min(n1, n2)))
    return out


def _path_limit(d: Sequence[float], leg: Leg, nav: NavigationLimits) -> tuple[float, float]:
    """Path speed and acceleration limits along direction ``d`` for ``leg``."""
    norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if norm < 1e-9:
        return 0.0, nav.horizontal_accel_mps2
    ch = math.hypot(d[0], d[1]) / norm
    sz = d[2] / norm
    vz = leg.descent_speed_mps if sz > 0 else leg.climb_speed_mps
    az = nav.down_accel_mps2 if sz > 0 else nav.up_accel_mps2
    s = math.inf
    a = math.inf
    if ch > 1e-6:
        s = leg.horizontal_speed_mps / ch
        a = nav.horizontal_accel_mps2 / ch
    if abs(sz) > 1e-6:
        s = min(s, vz / abs(sz))
        a = min(a, az / abs(sz))
    return s, a


class LegFollower:
    """What every navigator shares: arming, idle, touchdown, disarm, yaw, the output.

    A subclass flies the legs in :meth:`_fly`, one step of ``dt_s`` in the air; this
    class runs the ground phases around it and records each step in :meth:`run`.

    Parameters
    ----------
    legs : sequence of Leg
        From :func:`app.core.mission.legs.plan_legs`.
    nav : NavigationLimits
    dt_s : float
    start_ned, start_vel_ned : sequence of 3 floats
        Start position (home on the ground by default) and velocity, NED.
    airborne : bool
        Start in the air (a mission uploaded in flight): takeoff legs are skipped.
    yaw_rad : float
    idle_s : float
        Seconds armed on the ground before take-off (a vehicle waiting for its operator).
    """

    def __init__(
        self,
        legs: Sequence[Leg],
        nav: NavigationLimits,
        dt_s: float,
        *,
        start_ned: Sequence[float] = (0.0, 0.0, 0.0),
        start_vel_ned: Sequence[float] = (0.0, 0.0, 0.0),
        airborne: bool = False,
        yaw_rad: float = 0.0,
        idle_s: float = ARMED_IDLE_S,
    ) -> None:
        self.legs = tuple(legs)
        self.nav = nav
        self.dt_s = dt_s
        self.start_ned = tuple(float(x) for x in start_ned)
        self.p = [float(x) for x in start_ned]
        self.v = [float(x) for x in start_vel_ned]
        self.a = [0.0, 0.0, 0.0]
        self.yaw = yaw_rad
        self.leg = 0
        if airborne:
            while self.leg < len(self.legs) and self.legs[self.leg].kind == "takeoff":
                self.leg += 1
        self.hold_left_s: float | None = None
        self.in_air = airborne
        self.armed = True
        self.time_s = 0.0
        self._idle_left = 0.0 if airborne else float(idle_s)
        self._landed_at: float | None = None
        self.mission_complete_time_s: float | None = None if self.legs else 0.0
        self.last_seq = self.legs[0].item_index - 1 if self.legs else -1

    @property
    def finished(self) -> bool:
        """Landed and disarmed after the mission (nothing more will happen)."""
        return not self.armed

    def current_seq(self) -> int:
        """MAVLink sequence number of the current item (PX4: item_index - 1)."""
        if self.leg < len(self.legs):
            self.last_seq = self.legs[self.leg].item_index - 1
        return self.last_seq

    def run(self, n: int) -> NavChunk:
        """Advance ``n`` steps."""
        pos = np.empty((n, 3))
        vel = np.empty((n, 3))
        acc = np.empty((n, 3))
        yaw = np.empty(n)
        legi = np.empty(n, dtype=np.int64)
        seq = np.empty(n, dtype=np.int64)
        air = np.empty(n, dtype=bool)
        arm = np.empty(n, dtype=bool)
        for k in range(n):
            self._step()
            pos[k] = self.p
            vel[k] = self.v
            acc[k] = self.a
            yaw[k] = self.yaw
            legi[k] = self.leg
            seq[k] = self.current_seq()
            air[k] = self.in_air
            arm[k] = self.armed
        return NavChunk(pos, vel, acc, yaw, legi, seq, air, arm)

    def _step(self) -> None:
        self.time_s += self.dt_s
        if not self.armed:
            return
        if self._landed_at is not None:  # on the ground after the mission: disarm
            if self.time_s - self._landed_at >= DISARM_AFTER_LAND_S:
                self.armed = False
            return
        if not self.in_air:  # armed on the ground before takeoff
            self._idle_left -= self.dt_s
            if self._idle_left > 0 or not self.legs:
                return
            self.in_air = True
        self._fly()

    def _fly(self) -> None:
        """One step in the air (the subclass's navigation)."""
        raise NotImplementedError

    def _touchdown(self) -> None:
        self.in_air = False
        self._landed_at = self.time_s
        self.leg = len(self.legs)
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]
        if self.mission_complete_time_s is None:
            self.mission_complete_time_s = self.time_s

    def _yaw_step(self, dt: float) -> None:
        sh = math.hypot(self.v[0], self.v[1])
        if sh < 1.0:
            return
        want = math.atan2(self.v[1], self.v[0])
        err = (want - self.yaw + math.pi) % (2 * math.pi) - math.pi
        step = max(-YAW_RATE_RAD_S * dt, min(YAW_RATE_RAD_S * dt, err))
        self.yaw = (self.yaw + step + math.pi) % (2 * math.pi) - math.pi


class Navigator(LegFollower):
    """Flies a tuple of legs step by step, PX4-like (the simulator's integrator; recursive
    by nature). Parameters as :class:`LegFollower`.
    """

    @functools.cached_property
    def v_exit(self) -> list[float]:
        """Exit speed of each leg (:func:`exit_speeds`, from the start position)."""
        return exit_speeds(self.legs, self.nav, self.start_ned)

    # ------------------------------------------------------------------ internals

    def _fly(self) -> None:
        dt = self.dt_s
        target, leg, v_exit = self._target()
        d = [target[i] - self.p[i] for i in range(3)]
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        v_des = [0.0, 0.0, 0.0]
        if dist > 1e-6:
            s_lim, a_path = _path_limit(d, leg, self.nav)
            s = min(
                s_lim, math.sqrt(v_exit * v_exit + 1.4 * a_path * dist), v_exit + POS_GAIN * dist
            )
            v_des = [s * x / dist for x in d]
        self._velocity_loop(v_des)
        # Touchdown and ground contact.
        if self.p[2] >= 0.0 and self.v[2] > 0.0:
            self.p[2] = 0.0
            self.v = [0.0, 0.0, 0.0]
            self.a = [0.0, 0.0, 0.0]
            if (leg.kind == "land" and self.leg >= len(self.legs) - 1) or (
                leg.kind == "land" and leg.down_m >= 0.0
            ):
                self._touchdown()
                return
        self._advance_leg(d)
        self._yaw_step(dt)

    def _target(self) -> tuple[list[float], Leg, float]:
        if self.leg >= len(self.legs):
            last = self.legs[-1]
            return [last.north_m, last.east_m, last.down_m], last, 0.0
        leg = self.legs[self.leg]
        return [leg.north_m, leg.east_m, leg.down_m], leg, self.v_exit[self.leg]

    def _velocity_loop(self, v_des: list[float]) -> None:
        dt = self.dt_s
        nav = self.nav
        a_cmd = [VEL_GAIN * (v_des[i] - self.v[i]) for i in range(3)]
        ah = math.hypot(a_cmd[0], a_cmd[1])
        if ah > nav.horizontal_accel_mps2:
            f = nav.horizontal_accel_mps2 / ah
            a_cmd[0] *= f
            a_cmd[1] *= f
        a_cmd[2] = min(max(a_cmd[2], -nav.up_accel_mps2), nav.down_accel_mps2)
        dj = [a_cmd[i] - self.a[i] for i in range(3)]
        jn = math.sqrt(dj[0] * dj[0] + dj[1] * dj[1] + dj[2] * dj[2])
        lim = JERK_MPS3 * dt
        if jn > lim:
            dj = [x * lim / jn for x in dj]
        for i in range(3):
            self.a[i] += dj[i]
            self.v[i] += self.a[i] * dt
            self.p[i] += self.v[i] * dt

    def _advance_leg(self, d: list[float]) -> None:
        if self.leg >= len(self.legs):
            return
        leg = self.legs[self.leg]
        if leg.kind == "land" and leg.down_m >= 0.0:
            return  # ends at touchdown
        reached = math.hypot(d[0], d[1]) <= leg.acceptance_radius_m and abs(d[2]) <= ALT_RADIUS_M
        if leg.kind == "takeoff":
            reached = abs(d[2]) <= ALT_RADIUS_M * 0.5
        if not reached:
            return
        if leg.hold_s > 0:
            if self.hold_left_s is None:
                self.hold_left_s = leg.hold_s
            self.hold_left_s -= self.dt_s
            if self.hold_left_s > 0:
                return
        self.hold_left_s = None
        self.leg += 1
        if self.leg >= len(self.legs):
            self.mission_complete_time_s = self.time_s
