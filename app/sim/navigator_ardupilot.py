"""An ArduCopter-like AUTO navigator (AC_WPNav with S-curves, 4.x) flying the same legs.

The project's other navigator (:mod:`app.sim.navigator`) is PX4-like. This one flies the
legs of :func:`app.core.mission.legs.plan_legs` the way ArduCopter does, so that the
project's own simulated flights are not all flown one way:

* **Path following, not a position loop.** The vehicle moves along the straight line of
  each leg with a jerk-limited along-track speed (WPNAV_JERK, 1 m/s^3 by default, against
  PX4's 4 m/s^3), accelerations WPNAV_ACCEL (2.5 m/s^2) horizontally and WPNAV_ACCEL_Z
  (1 m/s^2) vertically, climb WPNAV_SPEED_UP (2.5 m/s) and descent WPNAV_SPEED_DN
  (1.5 m/s) whatever the profile's climb/descent limits, and the leg's horizontal speed
  (the mission's speed, WPNAV_SPEED).
* **Corners.** Where the vehicle flows through a waypoint it turns on a circular arc
  tangent to both legs, at the corner speed
  ``v_c = min(v_in, v_out, sqrt(a_lat R / tan(theta / 2)))``: the lateral acceleration
  of a fillet whose tangent length is the waypoint radius ``R`` (WPNAV_RADIUS, the
  leg's acceptance radius) stays at ``a_lat`` (WPNAV_ACCEL). So a 30-degree turn at
  8 m/s is flown at ~4.3 m/s, a 90-degree one at ~2.2 m/s and a reversal at 0
  (PX4-like: ``v cos theta``, 0 at 90 degrees). A vehicle that arrives faster than
  planned turns on a wider arc (same lateral acceleration) and flies on from its end.
* **Stops** before and after takeoff/landing legs, at holds and at the end, coming to
  rest on the target (no acceptance-radius shortcut).
* **Landing** descends at WPNAV_SPEED_DN above ``LAND_ALT_LOW`` and at LAND_SPEED
  (0.5 m/s) below it; the plan's landing legs split at 5 m (PX4's MPC_LAND_ALT2) and are
  kept, so only the speeds differ.
* The mission sequence number changes when the vehicle enters the corner (or reaches a
  stop target); the simulator speaks PX4 MAVLink, so ``seq = item_index - 1`` as for
  the PX4-like navigator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.core.mission.legs import Leg
from app.core.vehicle import NavigationLimits
from app.sim.navigator import ARMED_IDLE_S, LegFollower

_STOP_KINDS = ("takeoff", "land", "hold")
_STRAIGHT_RAD = math.radians(1.0)


@dataclass(frozen=True)
class ArduPilotParams:
    """ArduCopter 4.x defaults (parameter names given), SI units."""

    speed_up_mps: float = 2.5  # WPNAV_SPEED_UP
    speed_dn_mps: float = 1.5  # WPNAV_SPEED_DN
    accel_mps2: float = 2.5  # WPNAV_ACCEL
    accel_z_mps2: float = 1.0  # WPNAV_ACCEL_Z
    jerk_mps3: float = 1.0  # WPNAV_JERK
    land_speed_mps: float = 0.5  # LAND_SPEED
    speed_gain: float = 2.0  # along-track speed loop, 1/s
    brake_fraction: float = 0.75  # share of the acceleration planned for braking (jerk lag)

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if not getattr(self, name) > 0:
                raise ValueError(f"ArduPilot navigator: {name} must be positive")


def _unit(d: np.ndarray) -> tuple[np.ndarray, float]:
    n = float(np.linalg.norm(d))
    return (d / n if n > 1e-9 else np.zeros(3)), n


def corner_speed_mps(
    turn_rad: float, v_in_mps: float, v_out_mps: float, radius_m: float, accel_mps2: float
) -> float:
    """``min(v_in, v_out, sqrt(a R / tan(theta / 2)))`` (module notes); 0 for a reversal."""
    if turn_rad < _STRAIGHT_RAD:
        return min(v_in_mps, v_out_mps)
    half = math.tan(min(turn_rad, math.pi - 1e-6) / 2)
    return min(v_in_mps, v_out_mps, math.sqrt(accel_mps2 * radius_m / half))


def stopping_distance_m(
    v_mps: float, a_mps2: float, v_end_mps: float, decel_mps2: float, jerk_mps3: float
) -> float:
    """Distance to slow from ``v`` (acceleration ``a``) to ``v_end`` with a jerk-limited
    ramp to ``-decel``, constant deceleration, and a ramp back to 0 (an S-curve)."""
    j, d = jerk_mps3, decel_mps2
    t1 = (a_mps2 + d) / j
    v1 = v_mps + a_mps2 * t1 - j * t1 * t1 / 2
    s1 = v_mps * t1 + a_mps2 * t1 * t1 / 2 - j * t1**3 / 6
    t3 = d / j
    t2 = max((v1 - v_end_mps - d * t3 / 2) / d, 0.0)
    s2 = v1 * t2 - d * t2 * t2 / 2
    v2 = v1 - d * t2
    s3 = v2 * t3 - d * t3 * t3 / 2 + j * t3**3 / 6
    return s1 + s2 + max(s3, 0.0)


class ArduPilotNavigator(LegFollower):
    """Flies a tuple of legs step by step, ArduCopter-like (see the module notes).

    Same interface as :class:`app.sim.navigator.Navigator` (both are
    :class:`~app.sim.navigator.LegFollower`): ``run(n)``, ``finished``, ``current_seq()``,
    ``mission_complete_time_s``, ``p``, ``v``, ``yaw``, ``in_air``.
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
        params: ArduPilotParams | None = None,
        idle_s: float = ARMED_IDLE_S,
    ) -> None:
        super().__init__(
            legs, nav, dt_s, start_ned=start_ned, start_vel_ned=start_vel_ned,
            airborne=airborne, yaw_rad=yaw_rad, idle_s=idle_s,
        )  # fmt: skip
        self.params = params or ArduPilotParams()
        self._plan(np.asarray(start_ned, dtype=float))
        # Along-track state of the current leg.
        self._s = 0.0
        self._speed = float(np.dot(np.asarray(start_vel_ned, float), self._u[self.leg]))
        self._speed = max(self._speed, 0.0) if self.leg < len(self.legs) else 0.0
        self._acc = 0.0
        self._braking = False
        self._arc: tuple[np.ndarray, np.ndarray, np.ndarray, float, float] | None = None
        self._phi = 0.0

    # ------------------------------------------------------------------ planning

    def _plan(self, start: np.ndarray) -> None:
        n = len(self.legs)
        pts = [start] + [np.array([lg.north_m, lg.east_m, lg.down_m]) for lg in self.legs]
        self._p0 = pts[:-1]
        self._p1 = pts[1:]
        self._u = []
        self._len = []
        self._vlim = []
        self._alim = []
        for k in range(n):
            u, length = _unit(pts[k + 1] - pts[k])
            self._u.append(u)
            self._len.append(length)
            v_lim, a_lim = self._limits(u, self.legs[k])
            self._vlim.append(v_lim)
            self._alim.append(a_lim)
        self._u.append(np.zeros(3))  # sentinel for "past the last leg"
        self._corner_v = [0.0] * n
        self._corner_d = [0.0] * n
        par = self.params
        for k in range(n - 1):
            leg_a, leg_b = self.legs[k], self.legs[k + 1]
            if (
                self._len[k] < 1e-6
                or self._len[k + 1] < 1e-6
                or leg_a.hold_s > 0
                or leg_a.kind in _STOP_KINDS
                or leg_b.kind in _STOP_KINDS
            ):
                continue
            cos_t = float(np.clip(np.dot(self._u[k], self._u[k + 1]), -1.0, 1.0))
            theta = math.acos(cos_t)
            v_c = corner_speed_mps(
                theta, self._vlim[k], self._vlim[k + 1], leg_a.acceptance_radius_m, par.accel_mps2
            )
            if v_c <= 0.05:
                continue
            if theta < _STRAIGHT_RAD:
                self._corner_v[k] = v_c
                continue
            half = math.tan(theta / 2)
            d = v_c * v_c * half / par.accel_mps2
            d_max = min(leg_a.acceptance_radius_m, 0.45 * self._len[k], 0.45 * self._len[k + 1])
            if d > d_max:
                d = d_max
                v_c = math.sqrt(par.accel_mps2 * d / half)
            self._corner_v[k] = v_c
            self._corner_d[k] = d
        # Backward pass: never arrive at a corner faster than the next leg can shed
        # before its own end (half the S-curve's deceleration, for the jerk ramps).
        for k in range(n - 2, -1, -1):
            room = 0.5 * par.brake_fraction * self._alim[k + 1] * self._len[k + 1]
            cap = math.sqrt(self._corner_v[k + 1] ** 2 + room)
            if self._corner_v[k] > cap:
                self._corner_v[k] = cap
                if self._corner_d[k] > 0:
                    turn = math.acos(float(np.clip(np.dot(self._u[k], self._u[k + 1]), -1, 1)))
                    self._corner_d[k] = min(
                        self._corner_d[k], cap * cap * math.tan(turn / 2) / par.accel_mps2
                    )

    def _limits(self, u: np.ndarray, leg: Leg) -> tuple[float, float]:
        par = self.params
        ch = math.hypot(float(u[0]), float(u[1]))
        sz = float(u[2])
        if leg.kind == "land":
            vz = (
                par.land_speed_mps
                if leg.descent_speed_mps <= self.nav.land_speed_mps
                else (par.speed_dn_mps)
            )
        elif sz > 0:
            vz = par.speed_dn_mps
        else:
            vz = par.speed_up_mps
        s, a = math.inf, math.inf
        if ch > 1e-6:
            s = leg.horizontal_speed_mps / ch
            a = par.accel_mps2 / ch
        if abs(sz) > 1e-6:
            s = min(s, vz / abs(sz))
            a = min(a, par.accel_z_mps2 / abs(sz))
        if not math.isfinite(s):
            s, a = 0.0, par.accel_mps2
        return s, a

    # ------------------------------------------------------------------ stepping

    def _fly(self) -> None:
        dt = self.dt_s
        if self.leg >= len(self.legs):
            self._set_motion(np.asarray(self.p), np.zeros(3))  # holding the last target
            return
        if self.hold_left_s is not None:
            self.hold_left_s -= dt
            self._set_motion(np.asarray(self.p), np.zeros(3))
            if self.hold_left_s <= 0:
                self.hold_left_s = None
                self._next_leg()
            self._yaw_step(dt)
            return
        k = self.leg
        leg = self.legs[k]
        if self._arc is not None:
            self._arc_step(k)
        else:
            self._straight_step(k, leg)
        self._yaw_step(dt)

    def _speed_control(self, v_des: float, a_max: float, a_cmd: float | None = None) -> None:
        par = self.params
        dt = self.dt_s
        if a_cmd is None:
            # Square-root controller (ArduPilot's sqrt_controller): the acceleration
            # shrinks as the speed error does, so the jerk limit can unwind it in time.
            err = v_des - self._speed
            a_cmd = math.copysign(
                min(par.speed_gain * abs(err), math.sqrt(par.jerk_mps3 * abs(err))), err
            )
        a_cmd = min(max(a_cmd, -a_max), a_max)
        jerk = par.jerk_mps3 * dt
        self._acc += min(max(a_cmd - self._acc, -jerk), jerk)
        self._speed = max(self._speed + self._acc * dt, 0.0)
        if self._speed == 0.0 and self._acc < 0:
            self._acc = 0.0

    def _straight_step(self, k: int, leg: Leg) -> None:
        par = self.params
        length = self._len[k]
        landing = leg.kind == "land" and leg.down_m >= 0.0
        v_end = self._corner_v[k]
        d_end = self._corner_d[k]
        end_s = length - d_end
        rem = end_s - self._s
        a_max = self._alim[k]
        v = self._speed
        if landing:
            self._speed_control(self._vlim[k], a_max)  # down to the ground at land speed
        else:
            # Brake when the rest of the leg is the jerk-limited stopping distance at
            # ``brake_fraction`` of the acceleration limit (the rest is margin).
            a_b = par.brake_fraction * a_max
            if v > v_end and rem <= stopping_distance_m(v, self._acc, v_end, a_b, par.jerk_mps3):
                self._braking = True
            if v_end == 0.0 and rem < 0.3:
                self._speed_control(min(self._vlim[k], par.speed_gain * rem + 0.05), a_max)
            elif self._braking and (
                v > 0.3 if v_end == 0.0 else v - v_end > self._acc**2 / (2 * par.jerk_mps3) + 0.02
            ):
                a_req = (v * v - v_end * v_end) / (2 * max(rem, 0.05))
                # Ramp into the deceleration as fast as the jerk allows, then follow it.
                a_cmd = -a_max if self._acc > -a_req else -a_req
                self._speed_control(v_end, a_max, a_cmd=a_cmd)
            elif self._braking:
                # Near the end speed: unwind the deceleration (jerk-limited) and hold it,
                # or creep onto a stop target.
                creep = 0.5 * math.sqrt(2 * a_b * max(rem, 0.0)) if v_end == 0.0 else 0.0
                self._speed_control(max(v_end, min(self._vlim[k], creep), 0.05), a_max)
            else:
                self._speed_control(self._vlim[k], a_max)
        self._s += self._speed * self.dt_s
        u = self._u[k]
        p0 = self._p0[k]
        if landing and p0[2] + u[2] * self._s >= 0.0:
            self._set_motion(np.array([p0[0] + u[0] * length, p0[1] + u[1] * length, 0.0]),
                             np.zeros(3))  # fmt: skip
            self._touchdown()
            return
        if v_end == 0.0 and self._s >= end_s and self._speed >= 0.3:
            # Overshot a stop target: brake hard along the line, then come to rest there.
            self._braking = True
            self._speed_control(0.0, a_max, a_cmd=-a_max)
            self._set_motion(p0 + u * self._s, u * self._speed)
            return
        if self._s >= end_s or (v_end == 0.0 and rem < 0.05 and self._speed < 0.2):
            if v_end > 0.0 and k + 1 < len(self.legs):
                self._s = end_s
                pos = p0 + u * self._s
                self._set_motion(pos, u * self._speed)
                self._start_next(k, pos, self._speed)
                return
            self._set_motion(p0 + u * max(self._s, length), np.zeros(3))
            self._speed = self._acc = 0.0
            self._arrived(k)
            return
        self._set_motion(p0 + u * self._s, u * self._speed)

    def _start_next(self, k: int, pos: np.ndarray, speed: float) -> None:
        d = self._corner_d[k]
        self.leg = k + 1
        if self.leg >= len(self.legs):
            self.mission_complete_time_s = self.time_s
            return
        self._speed = speed
        self._braking = False
        if d <= 0.0:
            self._s = 0.0
            return
        # Circular arc tangent to the leg here; its radius keeps the lateral acceleration
        # at WPNAV_ACCEL even when the vehicle arrives faster than planned.
        u_in, u_out = self._u[k], self._u[k + 1]
        theta = math.acos(float(np.clip(np.dot(u_in, u_out), -1.0, 1.0)))
        r = max(d / math.tan(theta / 2), speed * speed / self.params.accel_mps2)
        normal, _ = _unit(u_out - float(np.dot(u_out, u_in)) * u_in)
        centre = pos + normal * r
        self._arc = (centre, -normal, u_in, r, theta)
        self._phi = 0.0

    def _arc_step(self, k: int) -> None:
        assert self._arc is not None
        centre, e1, u_in, r, theta = self._arc
        v_c = self._corner_v[k - 1]
        self._speed_control(v_c, min(self._alim[k - 1], self._alim[k]))
        self._phi += self._speed * self.dt_s / r
        c, s = math.cos(min(self._phi, theta)), math.sin(min(self._phi, theta))
        pos = centre + r * (c * e1 + s * u_in)
        if self._phi >= theta:
            # Fly on from the end of the arc straight to the leg's target.
            self._arc = None
            self._p0[k] = pos
            u, length = _unit(self._p1[k] - pos)
            self._u[k] = u
            self._len[k] = length
            self._vlim[k], self._alim[k] = self._limits(u, self.legs[k])
            self._s = 0.0
            self._set_motion(pos, u * self._speed)
            return
        self._set_motion(pos, (-s * e1 + c * u_in) * self._speed)

    def _set_motion(self, pos: np.ndarray, vel: np.ndarray) -> None:
        v_new = [float(x) for x in vel]
        self.a = [(v_new[i] - self.v[i]) / self.dt_s for i in range(3)]
        self.v = v_new
        self.p = [float(x) for x in pos]

    def _arrived(self, k: int) -> None:
        leg = self.legs[k]
        if leg.hold_s > 0:
            self.hold_left_s = leg.hold_s
            return
        self._next_leg()

    def _next_leg(self) -> None:
        self.leg += 1
        self._braking = False
        self._s = 0.0
        self._speed = 0.0
        self._acc = 0.0
        if self.leg >= len(self.legs):
            self.mission_complete_time_s = self.time_s
            return
        # A stop: the next leg starts where the vehicle is.
        start = np.asarray(self.p, dtype=float)
        self._p0[self.leg] = start
        u, length = _unit(self._p1[self.leg] - start)
        self._u[self.leg] = u
        self._len[self.leg] = length
        self._vlim[self.leg], self._alim[self.leg] = self._limits(u, self.legs[self.leg])
