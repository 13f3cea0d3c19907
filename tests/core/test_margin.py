import dataclasses

import numpy as np
import pytest

from app.core.battery.model import BatteryModel, EcmParameters, ResistanceScale
from app.core.fuzzy import TrapezoidTS
from app.core.margin import (
    MarginSettings,
    RecursiveLeastSquares,
    circuit_flight_time_margin,
    flight_time_margin,
    hover_time_to_limit_s,
    rls_fit,
)


def linear_battery() -> BatteryModel:
    """The paper's 4 Ah 3S pack and ECM, with a one-rule SoC(OCV) = 0.5 V - 5 (10-12 V)."""
    one_rule = {"rules": [{"trapezoid": [9.0, 9.0, 13.0, 13.0], "slope": 0.5, "intercept": -5.0}]}
    inverse = {"rules": [{"trapezoid": [-1.0, -1.0, 2.0, 2.0], "slope": 2.0, "intercept": 10.0}]}
    return BatteryModel(
        name="linear test pack",
        capacity_ah=4.0,
        nominal_voltage_v=11.1,
        ecm=EcmParameters(r_i_ohm=0.0416, r_d_ohm=0.0096, c_d_f=1016.0, c_t_f=14400.0),
        ocv_of_soc=TrapezoidTS.from_dict(inverse),
        soc_of_ocv=TrapezoidTS.from_dict(one_rule),
    )


def test_hand_computed_margin_reproduces_eqs_34_to_39():
    # alpha = (-5 V, 14 V): V_b,delta(0.78) = 14 - 3.9 = 10.1 V > V_b,s = 9.6 V      (34)
    # V_oc,min = 10.1 + 250 / 10.1 * (0.0416 + 0.0096) = 11.367327 V                (35)
    # SoC_min = max(0.1, 0.5 * 11.367327 - 5) = 0.683663                           (36)
    # E_T = 4 Ah * 11.1 V * 3600 = 159840 J                                        (38)
    # SoC_f = 1 - 40000 / 159840 = 0.749750                                        (37)
    # t_m = (0.749750 - 0.683663) * 159840 / 250 = 42.253 s                        (39)
    r = flight_time_margin(
        battery=linear_battery(),
        settings=MarginSettings(delta_t_max=0.78, v_b_s_v=9.6, soc_s=0.10),
        soc0=1.0,
        energy_required_j=40000.0,
        mean_power_w=250.0,
        alpha=[-5.0, 14.0],
    )
    assert r.v_b_delta_v == pytest.approx(10.1)
    assert r.v_b_min_v == pytest.approx(10.1)
    assert r.v_oc_min_v == pytest.approx(11.3673267, abs=1e-6)
    assert r.soc_min == pytest.approx(0.6836634, abs=1e-6)
    assert r.energy_total_j == pytest.approx(159840.0)
    assert r.soc_final == pytest.approx(0.7497497, abs=1e-6)
    assert bool(r.feasible) is True
    assert r.flight_time_margin_s == pytest.approx(42.25299, abs=1e-4)


def test_without_a_thrust_fit_the_operator_voltage_limit_applies_and_soc_s_floors():
    # V_b,min = 9.6 V; V_oc,min = 9.6 + 250/9.6*0.0512 = 10.9333 V; SoC = 0.4667.
    battery = linear_battery()
    r = flight_time_margin(
        battery=battery, settings=MarginSettings(soc_s=0.5), soc0=[1.0, 0.55],
        energy_required_j=[0.0, 20000.0], mean_power_w=250.0,
    )  # fmt: skip
    np.testing.assert_allclose(r.v_b_min_v, 9.6)
    np.testing.assert_allclose(r.v_oc_min_v, 10.933333, atol=1e-6)
    np.testing.assert_allclose(r.soc_min, 0.5)  # SoC_s = 0.5 > 0.4667
    # Manual flight (E_R = 0) from full: t_m = 0.5 * 159840 / 250 = 319.68 s.
    assert r.flight_time_margin_s[0] == pytest.approx(319.68)
    # Second case: SoC_f = 0.55 - 0.125125 = 0.424875 < 0.5: infeasible, negative margin.
    assert list(r.feasible) == [True, False]
    assert r.flight_time_margin_s[1] == pytest.approx((0.55 - 20000 / 159840 - 0.5) * 639.36)


def test_one_alpha_prior_with_a_band_of_powers_gives_one_v_b_min_per_power():
    # A profile's thrust_voltage_alpha prior is one (2,) alpha while evaluate passes the
    # band's three powers: every output must have shape (3,) (it was 0-d for V_b,min and
    # V_b,delta, and evaluate crashed indexing it). Values by hand as in the test above:
    # V_b,min = 10.1 V for all three; V_oc,min = 10.1 + P / 10.1 * 0.0512.
    p_m = np.array([300.0, 250.0, 200.0])
    r = flight_time_margin(
        battery=linear_battery(), settings=MarginSettings(), soc0=1.0,
        energy_required_j=np.array([48000.0, 40000.0, 32000.0]), mean_power_w=p_m,
        alpha=np.array([-5.0, 14.0]),
    )  # fmt: skip
    for name in ("v_b_delta_v", "v_b_min_v", "v_oc_min_v", "soc_min", "soc_final", "feasible",
                 "flight_time_margin_s"):  # fmt: skip
        assert getattr(r, name).shape == (3,), name
    np.testing.assert_allclose(r.v_b_min_v, 10.1)
    v_oc = 10.1 + p_m / 10.1 * 0.0512
    np.testing.assert_allclose(r.v_oc_min_v, v_oc)
    np.testing.assert_allclose(r.soc_min, 0.5 * v_oc - 5.0)
    assert r.flight_time_margin_s[1] == pytest.approx(42.25299, abs=1e-4)  # the case above
    with pytest.raises(ValueError, match="alpha must have shape"):
        flight_time_margin(battery=linear_battery(), settings=MarginSettings(), soc0=1.0,
                           energy_required_j=0.0, mean_power_w=250.0,
                           alpha=[1.0, 2.0, 3.0])  # fmt: skip


def test_evaluate_with_a_thrust_voltage_alpha_prior_does_not_crash():
    import dataclasses
    from pathlib import Path

    from app.core.mission.evaluate import evaluate_mission
    from app.core.mission.parse import read_mission_file
    from app.profiles import load_vehicle

    plan = Path(__file__).parents[1] / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
    base = load_vehicle("paper-hexarotor")
    mission = read_mission_file(plan)
    plain = evaluate_mission(mission, base, 1.0)
    # A prior whose V_b,delta(0.78) = 14.0 - 5 * 0.78 = 10.1 V lies above V_b,s = 9.6 V:
    # SoC_min can only rise and t_m only fall against the profile without it.
    with_prior = evaluate_mission(
        mission, dataclasses.replace(base, thrust_voltage_alpha=(-5.0, 14.0)), 1.0
    )
    assert with_prior.energy_required_j == pytest.approx(plain.energy_required_j)
    assert with_prior.soc_min >= plain.soc_min
    assert with_prior.flight_time_margin_s <= plain.flight_time_margin_s
    lo, hi = with_prior.flight_time_margin_band_s
    assert lo <= with_prior.flight_time_margin_s <= hi


def test_margin_rejects_non_positive_mean_power():
    with pytest.raises(ValueError, match="P_m must be positive"):
        flight_time_margin(battery=linear_battery(), settings=MarginSettings(), soc0=1.0,
                           energy_required_j=0.0, mean_power_w=0.0)  # fmt: skip


def test_rls_recovers_the_coefficients_of_a_line_in_noise():
    rng = np.random.default_rng(2)
    delta_t = rng.uniform(0.4, 0.8, 3000)
    v_b = -4.0 * delta_t + 13.5 + rng.normal(0, 0.05, delta_t.size)
    fit = rls_fit(np.column_stack([delta_t, np.ones_like(delta_t)]), v_b, forgetting=1.0)
    np.testing.assert_allclose(fit.theta, [-4.0, 13.5], atol=0.03)
    # With lambda = 1 RLS equals batch least squares.
    batch = np.linalg.lstsq(np.column_stack([delta_t, np.ones_like(delta_t)]), v_b, rcond=None)[0]
    np.testing.assert_allclose(fit.theta, batch, atol=1e-3)  # P_0 = 1e4 I: a weak prior
    assert fit.history.shape == (3000, 2)
    np.testing.assert_allclose(fit.covariance, fit.covariance.T)
    assert np.all(np.linalg.eigvalsh(fit.covariance) > 0)


def test_rls_with_forgetting_tracks_a_drifting_line():
    rls = RecursiveLeastSquares(2, forgetting=0.99)
    rng = np.random.default_rng(0)
    for k in range(4000):
        intercept = 12.0 if k < 2000 else 11.0  # the pack sags: the line moves down
        dt = rng.uniform(0.5, 0.7)
        rls.update([dt, 1.0], -3.0 * dt + intercept + rng.normal(0, 0.01))
    np.testing.assert_allclose(rls.theta, [-3.0, 11.0], atol=0.1)
    with pytest.raises(ValueError, match="forgetting"):
        RecursiveLeastSquares(2, forgetting=1.5)


def flat_battery(ocv_v: float = 12.0) -> BatteryModel:
    flat = {"rules": [{"trapezoid": [-1.0, -1.0, 2.0, 2.0], "slope": 0.0, "intercept": ocv_v}]}
    b = linear_battery()
    return BatteryModel(
        name="flat", capacity_ah=4.0, nominal_voltage_v=ocv_v, ecm=b.ecm,
        ocv_of_soc=TrapezoidTS.from_dict(flat), soc_of_ocv=b.soc_of_ocv,
    )  # fmt: skip


def step_circuit(
    b: BatteryModel, soc0: float, v_d0_v: float, power_w: float, *, soc_s: float,
    v_b_min_v: float, dt_s: float = 0.05, max_s: float = 20_000.0,
) -> float:  # fmt: skip
    """The 1-RC circuit (Eqs. (21)-(23)) stepped in time at constant power: seconds to a limit.

    An independent reference for the grid of app.core.margin: small explicit steps in
    time, the current solved each step from P = (V_oc - V_d - I R_i) I.
    """
    e = b.ecm
    soc, v_d, t = soc0, v_d0_v, 0.0
    decay = float(np.exp(-dt_s / e.tau_s))
    while t < max_s:
        f = float(b.resistance_factor(soc))
        r_i, r_d = e.r_i_ohm * f, e.r_d_ohm * f
        emf = float(b.ocv_of_soc([soc])[0]) - v_d
        disc = emf * emf - 4 * r_i * power_w
        if disc < 0:
            return t
        i = (emf - np.sqrt(disc)) / (2 * r_i)
        if emf - i * r_i < v_b_min_v or soc <= soc_s:
            return t
        soc -= i * dt_s / e.c_t_f
        v_d = decay * v_d + (1 - decay) * i * r_d
        t += dt_s
    return t


def test_polarisation_builds_up_from_rest_as_the_circuit_stepped_in_time():
    # A rested pack sags by R_i I at once and by R_d I only over R_d C_d: from rest the
    # hover lasts longer than from the steady state, and as long as the circuit stepped in
    # time says, with and without a resistance that rises toward empty.
    lin = linear_battery()
    scaled = dataclasses.replace(
        lin, resistance_scale=ResistanceScale(soc=(0.0, 0.1, 0.3), factor=(2.0, 1.3, 1.0))
    )
    for b in (lin, scaled):
        for v_d0, v_min in ((0.0, 10.0), (0.15, 10.0), (0.0, 9.0)):
            t = float(hover_time_to_limit_s(
                battery=b, settings=MarginSettings(soc_s=0.05), soc_start=0.6, power_w=200.0,
                v_b_min_v=v_min, v_d0_v=v_d0,
            ))  # fmt: skip
            ref = step_circuit(b, 0.6, v_d0, 200.0, soc_s=0.05, v_b_min_v=v_min)
            assert ref > 60.0
            assert t == pytest.approx(ref, rel=5e-3), (b.resistance_scale, v_d0, v_min)
    # the rising resistance ends a voltage-limited hover sooner
    kw = {"settings": MarginSettings(soc_s=0.0), "soc_start": 0.6, "power_w": 200.0,
          "v_b_min_v": 9.3}  # fmt: skip
    assert float(hover_time_to_limit_s(battery=scaled, **kw)) < float(
        hover_time_to_limit_s(battery=lin, **kw)
    )


def test_hover_time_on_a_flat_ocv_is_charge_over_the_constant_power_current():
    b = flat_battery(12.0)
    r = b.ecm.r_i_ohm + b.ecm.r_d_ohm
    current = (12.0 - np.sqrt(144.0 - 4 * r * 250.0)) / (2 * r)  # P = (V_oc - I R) I
    # polarised at the steady state of this current already (V_d = I R_d): it stays there
    t = hover_time_to_limit_s(
        battery=b, settings=MarginSettings(soc_s=0.1), soc_start=[0.9, 0.1, 0.05],
        power_w=250.0, v_b_min_v=9.6, v_d0_v=current * b.ecm.r_d_ohm,
    )  # fmt: skip
    assert t[0] == pytest.approx(0.8 * b.ecm.c_t_f / current, rel=1e-9)
    assert t[1] == 0.0 and t[2] == 0.0  # already at SoC_s


def test_hover_time_stops_where_the_terminal_voltage_reaches_v_b_min():
    # OCV(SoC) = 10 + 2 SoC; at 250 W the terminal voltage V_oc - I R reaches 10 V at a
    # SoC found by bisection of the same relation; the time is int C_T / I dSoC above it.
    b = linear_battery()
    r = b.ecm.r_i_ohm + b.ecm.r_d_ohm
    s = np.linspace(0.0, 1.0, 200001)
    voc = 10.0 + 2.0 * s
    i = (voc - np.sqrt(voc**2 - 4 * r * 250.0)) / (2 * r)
    above = (voc - i * r >= 10.0) & (s <= 0.9)
    expected = np.trapezoid(b.ecm.c_t_f / i[above], s[above])
    # from the steady state of the first current: V_d then follows I R_d within a part
    # in a thousand (the current changes over minutes, R_d C_d is 100 s)
    t = hover_time_to_limit_s(
        battery=b, settings=MarginSettings(soc_s=0.0), soc_start=0.9, power_w=250.0,
        v_b_min_v=10.0, n_grid=20001, v_d0_v=float(i[s <= 0.9][-1]) * b.ecm.r_d_ohm,
    )  # fmt: skip
    assert 100.0 < expected < 0.9 * b.ecm.c_t_f / i[0]  # the voltage limit ends it first
    assert float(t) == pytest.approx(expected, rel=2e-3)
    # the default grid places the limit inside its step: as close as the fine grid,
    # where a grid that stopped at its last point would be off by up to one step
    v_min = np.linspace(9.2, 10.6, 13)
    fine, coarse = (
        hover_time_to_limit_s(
            battery=b, settings=MarginSettings(soc_s=0.0), soc_start=0.9, power_w=250.0,
            v_b_min_v=v_min, n_grid=n,
        )
        for n in (20001, 400)
    )  # fmt: skip
    flown = fine > 0
    assert flown.sum() >= 8
    # (1e-3: the polarisation's recursion on 1.4 s grid steps against R_d C_d = 9.8 s)
    assert np.max(np.abs(coarse[flown] / fine[flown] - 1.0)) < 1e-3
    with pytest.raises(ValueError, match="positive"):
        hover_time_to_limit_s(battery=b, settings=MarginSettings(), soc_start=0.9,
                              power_w=0.0, v_b_min_v=9.6)  # fmt: skip


def test_circuit_margin_on_a_flat_ocv_by_hand():
    # Flat OCV 12 V: at constant power the current is constant, P = (V_oc - I R) I, and a
    # unit of SoC holds C_T coulomb, i.e. C_T V_b joule at the terminals (V_b = P / I).
    b = flat_battery(12.0)
    r = b.ecm.r_i_ohm + b.ecm.r_d_ohm

    def current(p: float) -> float:
        return float((12.0 - np.sqrt(144.0 - 4 * r * p)) / (2 * r))

    p_m, p_h, e_r = 200.0, 250.0, 60e3
    # the mission from the steady state of its own current (V_d = I R_d stays there)
    res = circuit_flight_time_margin(
        battery=b, settings=MarginSettings(soc_s=0.1), soc0=[0.9, 0.4], energy_required_j=e_r,
        mean_power_w=p_m, hover_power_w=p_h, v_b_min_v=9.6,
        v_d0_v=current(p_m) * b.ecm.r_d_ohm,
    )  # fmt: skip
    j_per_soc = b.ecm.c_t_f * p_m / current(p_m)
    soc_f = 0.9 - e_r / j_per_soc
    assert res.soc_final[0] == pytest.approx(soc_f, rel=1e-9)
    assert res.energy_available_j[0] == pytest.approx(0.8 * j_per_soc, rel=1e-9)
    assert res.feasible[0]
    # the hover's V_d moves from the mission's I R_d to the hover's over R_d C_d: the
    # circuit stepped in time says how long it lasts
    hover = step_circuit(b, soc_f, current(p_m) * b.ecm.r_d_ohm, p_h, soc_s=0.1, v_b_min_v=9.6)
    assert res.flight_time_margin_s[0] == pytest.approx(hover, rel=2e-3)
    assert res.flight_time_margin_s[0] > (soc_f - 0.1) * b.ecm.c_t_f / current(p_h)
    assert res.hover_time_s[0] == res.flight_time_margin_s[0]
    # from SoC 0.4 the 60 kJ are more than the 0.3 * j_per_soc the pack gives: the time
    # missing is the energy short at the mission's mean power
    assert not res.feasible[1] and res.hover_time_s[1] == 0.0
    assert res.flight_time_margin_s[1] == pytest.approx(-(e_r - 0.3 * j_per_soc) / p_m, rel=1e-9)


def test_circuit_margin_is_below_eq39_from_a_partly_charged_pack():
    # OCV(SoC) = 10 + 2 SoC less the 1.3 V its 25 A cost in R_i + R_d is below V_nom = 11.1 V
    # R I^2: Eq. (37)-(39), linear in SoC at V_nom, promise more than the circuit delivers.
    b = linear_battery()
    s = MarginSettings(soc_s=0.1)
    paper = flight_time_margin(battery=b, settings=s, soc0=0.8, energy_required_j=30e3,
                               mean_power_w=250.0)  # fmt: skip
    res = circuit_flight_time_margin(
        battery=b, settings=s, soc0=0.8, energy_required_j=30e3, mean_power_w=250.0,
        hover_power_w=250.0, v_b_min_v=9.6,
    )  # fmt: skip
    assert bool(paper.feasible) and bool(res.feasible)
    assert float(res.soc_final) < float(paper.soc_final)
    assert 0.0 < float(res.flight_time_margin_s) < 0.9 * float(paper.flight_time_margin_s)
    # a terminal-voltage limit reached before SoC_s ends the mission's energy earlier
    tight = circuit_flight_time_margin(
        battery=b, settings=s, soc0=0.8, energy_required_j=30e3, mean_power_w=250.0,
        hover_power_w=250.0, v_b_min_v=10.0,
    )  # fmt: skip
    assert float(tight.energy_available_j) < float(res.energy_available_j)
    assert float(tight.flight_time_margin_s) < float(res.flight_time_margin_s)


def test_many_instances_use_an_ocv_table_that_agrees_with_the_model():
    # 12 instances x 2000 points go through a 4001-point OCV table (linear interpolation),
    # one instance through the fuzzy model itself: the same times within 1e-5 (a 1/4000
    # step on a curve whose second derivative is small against its slope).
    b = linear_battery()
    quad = {
        "rules": [
            {"trapezoid": [-1.0, -1.0, 0.5, 0.6], "slope": 3.0, "intercept": 9.6},
            {"trapezoid": [0.5, 0.6, 2.0, 2.0], "slope": 1.0, "intercept": 10.8},
        ]
    }
    b = BatteryModel(
        name="two rules",
        capacity_ah=4.0,
        nominal_voltage_v=11.1,
        ecm=b.ecm,
        ocv_of_soc=TrapezoidTS.from_dict(quad),
        soc_of_ocv=b.soc_of_ocv,
    )
    s = MarginSettings(soc_s=0.1)
    soc0 = np.linspace(0.3, 1.0, 12)
    p = np.linspace(150.0, 400.0, 12)
    many = hover_time_to_limit_s(battery=b, settings=s, soc_start=soc0, power_w=p, v_b_min_v=9.6)
    one = [
        float(hover_time_to_limit_s(battery=b, settings=s, soc_start=a, power_w=w, v_b_min_v=9.6))
        for a, w in zip(soc0, p, strict=True)
    ]
    assert np.all(many > 0)
    np.testing.assert_allclose(many, one, rtol=1e-5)
