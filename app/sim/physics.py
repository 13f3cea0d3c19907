"""Truth power physics of a multirotor: momentum theory in forward flight plus motor model.

All functions take arrays of samples and return arrays (no per-sample loops). The model,
per rotor, with thrust T_r, air density rho, disc area A, radius R:

1. Vehicle force balance (NED, z down): the rotors supply
   ``T_vec = m a - m g e_z - D`` with the body's parasitic drag on the **airspeed**
   ``v_air = v_ground - v_wind``: ``D = -1/2 rho |v_air| (CdS_xy v_x, CdS_xy v_y, CdS_z v_z)``.
   The rotor discs tilt with ``T_vec``, so the disc angle of attack is found, not assumed.
2. Airflow relative to the disc: ``V_n = v_air . t_hat`` through the disc (climb
   inflow, which includes the tilt into the relative wind) and ``V_p`` in the disc plane.
3. Glauert's induced velocity (Leishman, *Principles of Helicopter Aerodynamics*,
   2nd ed., Eq. 2.126 / 5.x): ``v_i = v_h^2 / sqrt(V_p^2 + (V_n + v_i)^2)``,
   ``v_h^2 = T_r / (2 rho A)``, solved by Newton iteration on the whole array.
4. Induced + climb + parasitic power: ``P_i = T_r (kappa v_i + V_n)``; ``T_r V_n`` is the
   work against gravity, drag and acceleration, because the disc is tilted (so drag power
   appears through the disc angle, and is not added a second time).
5. Rotor speed from blade-element thrust (Leishman Eq. 3.62, uniform inflow):
   ``T_r = rho A (Omega R)^2 (sigma a / 2) (theta_0 / 3 - lambda / 2)``,
   ``lambda = (V_n + v_i) / (Omega R)`` -- a quadratic in Omega R.
6. Profile power with the advance-ratio term (Leishman Eq. 5.x):
   ``P_0 = rho A (Omega R)^3 sigma C_d0 / 8 (1 + K mu^2)``, ``mu = V_p / (Omega R)``.
7. DC motor with ESC: ``Q = P_shaft / Omega``, ``I_m = Q / K_t + I_0``,
   ``V_m = Omega / K_v + I_m R_m``, battery-side power ``V_m I_m / eta_esc``; the thrust
   command is the ESC duty ``delta_T = V_m / V_b`` (Eqs. 31-32: the force depends on the
   motor voltage ``V_m = V_b u_d``, so the duty rises as ``V_b`` sags and saturates at 1).
8. Plus avionics power.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.sim.atmosphere import G0_MPS2, isa_density
from app.sim.vehicle import RotorParams, TruthVehicle

FloatArray = NDArray[np.float64]

_NEWTON_ITERATIONS = 12


@dataclass(frozen=True, eq=False)
class RotorState:
    """Per-rotor aerodynamic and electrical state, arrays of shape (N,)."""

    induced_velocity_mps: FloatArray
    rotor_speed_rad_s: FloatArray
    induced_power_w: FloatArray
    profile_power_w: FloatArray
    shaft_power_w: FloatArray
    motor_voltage_v: FloatArray
    motor_current_a: FloatArray
    electrical_power_w: FloatArray  # battery side of the ESC


@dataclass(frozen=True, eq=False)
class FlightPower:
    """Power and thrust of the whole vehicle, arrays of shape (N,) unless noted.

    Attributes
    ----------
    electrical_power_w : battery-side power including avionics.
    thrust_n : total rotor thrust.
    thrust_dir_ned : shape (N, 3), unit vector of the thrust (pointing up: z < 0).
    motor_voltage_v : mean motor voltage the rotors need (Eq. 32, V_m); the thrust
        command is ``motor_voltage_v / V_b``.
    max_motor_voltage_v : the highest of the rotors (a faulty rotor needs more).
    induced_power_w, profile_power_w, shaft_power_w : totals over the rotors.
    airspeed_mps : |v_air|.
    """

    electrical_power_w: FloatArray
    thrust_n: FloatArray
    thrust_dir_ned: FloatArray
    motor_voltage_v: FloatArray
    max_motor_voltage_v: FloatArray
    induced_power_w: FloatArray
    profile_power_w: FloatArray
    shaft_power_w: FloatArray
    airspeed_mps: FloatArray


def glauert_induced_velocity(
    thrust_n: FloatArray, rho: FloatArray, area_m2: float, v_n: FloatArray, v_p: FloatArray
) -> FloatArray:
    """Solve ``v_i sqrt(V_p^2 + (V_n + v_i)^2) = T / (2 rho A)`` for v_i (Newton).

    Parameters
    ----------
    thrust_n, rho, v_n, v_p : ndarray, shape (N,)
        Rotor thrust, air density, inflow through the disc (positive in climb) and
        edgewise airspeed.
    area_m2 : float

    Returns
    -------
    ndarray, shape (N,)
        Induced velocity at the disc, m/s (>= 0).
    """
    vh2 = np.maximum(thrust_n, 0.0) / (2.0 * rho * area_m2)
    vh = np.sqrt(vh2)
    v = vh.copy()
    vp2 = v_p * v_p
    for _ in range(_NEWTON_ITERATIONS):
        s = np.sqrt(vp2 + (v_n + v) ** 2)
        f = v * s - vh2
        df = s + v * (v_n + v) / np.maximum(s, 1e-9)
        v = v - f / np.where(np.abs(df) < 1e-9, 1e-9, df)
        # The momentum solution of interest is the one near the hover value; keep the
        # iterate away from zero, where mild descents could jump to another branch.
        v = np.maximum(v, 0.05 * vh)
    return np.asarray(v, dtype=float)


def rotor_state(
    thrust_n: FloatArray,
    v_n: FloatArray,
    v_p: FloatArray,
    rho: FloatArray,
    vehicle: TruthVehicle,
    efficiency: ArrayLike = 1.0,
) -> RotorState:
    """Power and motor state of one rotor for arrays of flight conditions.

    Parameters
    ----------
    thrust_n, v_n, v_p, rho : ndarray, shape (N,)
        Rotor thrust, inflow through the disc, edgewise airspeed, air density.
    vehicle : TruthVehicle
    efficiency : float or ndarray, shape (N,)
        1 for a healthy rotor; a damaged propeller with efficiency eta makes only eta
        of the thrust per blade loading and needs 1/eta of the aerodynamic power.

    Returns
    -------
    RotorState
    """
    rp: RotorParams = vehicle.rotor
    mp = vehicle.motor
    area = rp.disc_area_m2
    eta = np.asarray(efficiency, dtype=float)
    v_i = glauert_induced_velocity(thrust_n, rho, area, v_n, v_p)
    p_ind = np.maximum(thrust_n * (rp.induced_factor * v_i + v_n), 0.0)
    # Blade-element thrust, quadratic in the tip speed x = Omega R.
    k = rho * area * rp.solidity * rp.lift_slope_per_rad * eta / 2.0
    qa = k * rp.collective_rad / 3.0
    qb = -k * (v_n + v_i) / 2.0
    x = (-qb + np.sqrt(qb * qb + 4.0 * qa * np.maximum(thrust_n, 0.0))) / (2.0 * qa)
    x = np.maximum(x, 1.0)
    mu = v_p / x
    p0 = (
        rho
        * area
        * x**3
        * rp.solidity
        * rp.profile_drag_coeff
        / 8.0
        * (1.0 + rp.advance_ratio_k * mu * mu)
    )
    p_shaft = (p_ind + p0) / eta
    omega = x / rp.radius_m
    current = p_shaft / omega / mp.torque_constant_nm_per_a + mp.no_load_current_a
    v_m = omega / mp.kv_rad_per_s_per_v + current * mp.resistance_ohm
    p_el = v_m * current / mp.esc_efficiency
    return RotorState(
        induced_velocity_mps=v_i,
        rotor_speed_rad_s=omega,
        induced_power_w=p_ind,
        profile_power_w=p0,
        shaft_power_w=p_shaft,
        motor_voltage_v=v_m,
        motor_current_a=current,
        electrical_power_w=p_el,
    )


def flight_power(
    vel_ned_mps: ArrayLike,
    acc_ned_mps2: ArrayLike,
    wind_ned_mps: ArrayLike,
    alt_amsl_m: ArrayLike,
    vehicle: TruthVehicle,
    *,
    mass_kg: ArrayLike | None = None,
    faulty_rotor_efficiency: ArrayLike = 1.0,
    in_air: ArrayLike = True,
    armed: ArrayLike = True,
) -> FlightPower:
    """Electrical power and thrust for arrays of flight states.

    Parameters
    ----------
    vel_ned_mps, acc_ned_mps2, wind_ned_mps : array_like, shape (N, 3)
        Ground velocity, acceleration and wind velocity (air motion), NED.
    alt_amsl_m : array_like, shape (N,)
        Altitude above mean sea level (for ISA density).
    vehicle : TruthVehicle
    mass_kg : array_like, shape (N,) or scalar, optional
        Mass including any payload (default ``vehicle.mass_kg``).
    faulty_rotor_efficiency : array_like, shape (N,) or scalar
        Efficiency of rotor 1 (the others are healthy); 1 means no fault.
    in_air, armed : array_like of bool, shape (N,) or scalar
        On the ground the rotors idle when armed and stop when disarmed.

    Returns
    -------
    FlightPower
    """
    vel = np.atleast_2d(np.asarray(vel_ned_mps, dtype=float))
    n = vel.shape[0]
    acc = np.broadcast_to(np.asarray(acc_ned_mps2, dtype=float), (n, 3))
    wind = np.broadcast_to(np.asarray(wind_ned_mps, dtype=float), (n, 3))
    rho = np.broadcast_to(isa_density(alt_amsl_m), (n,))
    mass = np.broadcast_to(
        np.asarray(vehicle.mass_kg if mass_kg is None else mass_kg, dtype=float), (n,)
    )
    eta = np.broadcast_to(np.asarray(faulty_rotor_efficiency, dtype=float), (n,))
    flying = np.broadcast_to(np.asarray(in_air, dtype=bool), (n,))
    on = np.broadcast_to(np.asarray(armed, dtype=bool), (n,))

    v_air = vel - wind
    speed_air = np.sqrt(np.einsum("ij,ij->i", v_air, v_air))
    cds = np.array([vehicle.drag_area_xy_m2, vehicle.drag_area_xy_m2, vehicle.drag_area_z_m2])
    drag = -0.5 * rho[:, None] * speed_air[:, None] * cds[None, :] * v_air
    gravity = np.array([0.0, 0.0, G0_MPS2])
    t_vec = mass[:, None] * (acc - gravity[None, :]) - drag
    thrust = np.sqrt(np.einsum("ij,ij->i", t_vec, t_vec))
    t_hat = t_vec / np.maximum(thrust, 1e-9)[:, None]
    v_n = np.einsum("ij,ij->i", v_air, t_hat)
    v_p = np.sqrt(np.maximum(speed_air**2 - v_n**2, 0.0))

    n_rotors = vehicle.rotors
    t_r = thrust / n_rotors
    healthy = rotor_state(t_r, v_n, v_p, rho, vehicle)
    if np.all(eta == 1.0):
        faulty = healthy
    else:
        faulty = rotor_state(t_r, v_n, v_p, rho, vehicle, efficiency=eta)
    rotors_w = (n_rotors - 1) * healthy.electrical_power_w + faulty.electrical_power_w
    v_m_mean = ((n_rotors - 1) * healthy.motor_voltage_v + faulty.motor_voltage_v) / n_rotors
    v_m_max = np.maximum(healthy.motor_voltage_v, faulty.motor_voltage_v)
    induced = (n_rotors - 1) * healthy.induced_power_w + faulty.induced_power_w
    profile = (n_rotors - 1) * healthy.profile_power_w + faulty.profile_power_w
    shaft = (n_rotors - 1) * healthy.shaft_power_w + faulty.shaft_power_w

    # On the ground: idle spin when armed (PX4 idle throttle), nothing when disarmed.
    idle_w = vehicle.rotors * 1.5
    ground = ~flying
    electrical = np.where(ground, np.where(on, idle_w, 0.0), rotors_w) + vehicle.avionics_power_w
    zero = np.zeros(n)
    return FlightPower(
        electrical_power_w=electrical,
        thrust_n=np.where(ground, zero, thrust),
        thrust_dir_ned=np.where(ground[:, None], np.array([0.0, 0.0, -1.0]), t_hat),
        motor_voltage_v=np.where(ground, np.nan, v_m_mean),
        max_motor_voltage_v=np.where(ground, np.nan, v_m_max),
        induced_power_w=np.where(ground, zero, induced),
        profile_power_w=np.where(ground, zero, profile),
        shaft_power_w=np.where(ground, zero, shaft),
        airspeed_mps=speed_air,
    )


def hover_power_w(vehicle: TruthVehicle, alt_amsl_m: float, mass_kg: float | None = None) -> float:
    """Electrical power of a still-air hover (a convenience for checks and calibration)."""
    p = flight_power(
        np.zeros((1, 3)), np.zeros(3), np.zeros(3), [alt_amsl_m], vehicle, mass_kg=mass_kg
    )
    return float(p.electrical_power_w[0])
