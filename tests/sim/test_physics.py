import numpy as np
import pytest

from app.sim.atmosphere import isa_density
from app.sim.physics import flight_power, glauert_induced_velocity, hover_power_w
from app.sim.vehicle import TruthVehicle

V = TruthVehicle()


def test_isa_density_sea_level_and_site():
    assert isa_density(0.0) == pytest.approx(1.225, abs=1e-3)
    assert float(isa_density(2245.0)) == pytest.approx(0.982, abs=2e-3)
    with pytest.raises(ValueError, match="troposphere"):
        isa_density(20_000.0)


def test_hover_draws_250_to_270_w_at_2245_m():
    p = hover_power_w(V, 2245.0)
    assert 250.0 <= p <= 270.0
    # Thinner air needs more power for the same thrust (momentum theory).
    assert p > hover_power_w(V, 0.0) + 15.0


def test_forward_flight_at_5_mps_draws_less_than_hover():
    vel = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [12.0, 0.0, 0.0]])
    p = flight_power(vel, np.zeros(3), np.zeros(3), np.full(3, 2245.0), V).electrical_power_w
    assert p[1] < p[0] - 10.0  # translational lift
    assert p[2] > p[1]  # parasitic drag wins at high speed (the bucket)


def test_climb_costs_descent_saves_and_drag_uses_airspeed():
    vel = np.array([[0.0, 0.0, -2.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.5]])
    p = flight_power(vel, np.zeros(3), np.zeros(3), np.full(3, 2245.0), V).electrical_power_w
    assert p[0] > p[1] + 30.0 > p[2] + 30.0
    # Hovering in a 5 m/s wind is aerodynamically the same as flying at 5 m/s in still air.
    wind = flight_power(np.zeros((1, 3)), np.zeros(3), np.array([5.0, 0, 0]), [2245.0], V)
    fwd = flight_power(np.array([[-5.0, 0, 0]]), np.zeros(3), np.zeros(3), [2245.0], V)
    assert wind.electrical_power_w[0] == pytest.approx(fwd.electrical_power_w[0], rel=1e-9)


def test_glauert_matches_hover_closed_form_and_is_vectorised():
    t = np.array([3.0, 3.0])
    v = glauert_induced_velocity(t, np.array([1.0, 1.0]), 0.05, np.zeros(2), np.array([0.0, 10.0]))
    assert v[0] == pytest.approx(np.sqrt(3.0 / (2 * 1.0 * 0.05)), rel=1e-9)
    # High-speed limit: v_i ~ T / (2 rho A V).
    assert v[1] == pytest.approx(3.0 / (2 * 0.05 * 10.0), rel=0.05)


def test_payload_and_rotor_fault_raise_power_and_motor_voltage():
    base = flight_power(np.zeros((1, 3)), np.zeros(3), np.zeros(3), [2245.0], V)
    heavy = flight_power(np.zeros((1, 3)), np.zeros(3), np.zeros(3), [2245.0], V, mass_kg=2.3)
    bad = flight_power(
        np.zeros((1, 3)), np.zeros(3), np.zeros(3), [2245.0], V, faulty_rotor_efficiency=0.8
    )
    assert heavy.electrical_power_w[0] > base.electrical_power_w[0] * 1.3
    assert bad.electrical_power_w[0] > base.electrical_power_w[0] + 5.0
    assert bad.max_motor_voltage_v[0] > base.motor_voltage_v[0]
    vm = base.motor_voltage_v[0]
    assert 0.45 < vm / 12.0 < 0.65


def test_simulated_duty_rises_as_the_pack_sags() -> None:
    """Eq. (32): the logged thrust is delta_T = V_m / V_b, so it rises as V_b falls."""
    from app.sim.training import training_flights

    r = training_flights(1, np.random.default_rng(0), patterns=("hover",), duration_s=60.0)[0]
    rec = r.record
    air = (rec["in_air"] == 1) & np.isfinite(rec["thrust"]) & np.isfinite(rec["voltage_v"])
    thrust, volt = rec["thrust"][air], rec["voltage_v"][air]
    assert volt.max() - volt.min() > 0.5  # the pack sags over the flight
    # measured -0.69; a duty computed from a fixed pack voltage would not correlate
    assert np.corrcoef(thrust, volt)[0, 1] < -0.4
    # V_m = delta_T V_b follows the flight state, not the pack: its spread (measured 6.9 %)
    # is the manoeuvres', smaller than the duty's own
    vm = thrust * volt
    assert np.std(vm) / np.mean(vm) < np.std(thrust) / np.mean(thrust)
