"""ECM, Eqs. (20)-(24): discretisation, step response, Coulomb counting."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.core.battery.ecm import (
    coulomb_count,
    discretise,
    linear_recursion,
    simulate_ecm,
)
from app.core.battery.model import EcmParameters
from tests.core.battery.conftest import PAPER_ECM, PAPER_JSON, PAPER_OCV_RULES, paper_battery

ECM = EcmParameters(**PAPER_ECM)  # tau = 0.0096 * 1016 = 9.75 s


def test_paper_constants_are_the_published_tables() -> None:
    data = json.loads(PAPER_JSON.read_text())["battery"] if PAPER_JSON.exists() else None
    if data is not None:
        assert data["ocv_of_soc_rules"] == PAPER_OCV_RULES
        assert data["ecm"] == PAPER_ECM
    # ERRATA 1: Table 3 evaluated literally gives 10.76 V at SoC 0.
    assert float(paper_battery().ocv_of_soc(0.0)) == pytest.approx(10.76, abs=0.005)


def test_discretise_exact_and_euler() -> None:
    d = discretise(ECM, 0.5)
    tau = 0.0096 * 1016
    np.testing.assert_allclose(d.A, [[1, 0], [0, np.exp(-0.5 / tau)]], rtol=1e-12)
    np.testing.assert_allclose(d.B, [-0.5 / 14400, 0.0096 * (1 - np.exp(-0.5 / tau))])
    e = discretise(ECM, 0.5, method="euler")  # Eq. (24) as printed
    np.testing.assert_allclose(e.A, [[1, 0], [0, 1 - 0.5 / tau]])
    np.testing.assert_allclose(e.B, [-0.5 / 14400, 0.5 / 1016])
    # They agree to first order in dt / tau.
    assert abs(d.A[1, 1] - e.A[1, 1]) < (0.5 / tau) ** 2
    with pytest.raises(ValueError, match="dt_s"):
        discretise(ECM, -1.0)


def test_step_response_matches_the_analytic_solution(paper) -> None:
    """Constant current I from rest: V_d = I R_d (1 - e^{-t/tau}), SoC linear, Eq. (23)."""
    rng = np.random.default_rng(3)
    t = np.sort(np.concatenate([[0.0], rng.uniform(0, 120, 500)]))  # irregular sampling
    current = np.full(t.size, 20.0)
    trace = simulate_ecm(paper, t, current, soc0=0.9)
    tau = ECM.tau_s
    v_d = 20.0 * ECM.r_d_ohm * (1 - np.exp(-t / tau))
    soc = 0.9 - 20.0 * t / ECM.c_t_f
    np.testing.assert_allclose(trace.v_d_v, v_d, atol=1e-12)
    np.testing.assert_allclose(trace.soc, soc, atol=1e-12)
    np.testing.assert_allclose(
        trace.voltage_v, paper.ocv_of_soc(soc) - 20.0 * ECM.r_i_ohm - v_d, atol=1e-12
    )
    assert trace.v_d_v[-1] == pytest.approx(20.0 * 0.0096, rel=1e-4)  # settled after 12 tau


def test_hold_conventions_differ_by_one_sample() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    i = np.array([0.0, 36.0, 36.0, 0.0])
    prev = coulomb_count(t, i, 1.0, 1.0, hold="previous")
    nxt = coulomb_count(t, i, 1.0, 1.0, hold="next")
    np.testing.assert_allclose(prev, [1.0, 1.0, 0.99, 0.98])
    np.testing.assert_allclose(nxt, [1.0, 0.99, 0.98, 0.98])


def test_coulomb_count_is_exact_for_constant_current() -> None:
    t = np.linspace(0, 1800, 1801)
    soc = coulomb_count(t, np.full(t.size, 8.0), 0.95, 4.0)  # 8 A for 0.5 h from 4 Ah
    assert soc[-1] == pytest.approx(0.95 - 4.0 / 4.0, abs=1e-12)
    np.testing.assert_allclose(np.diff(soc), -8.0 / 14400, rtol=1e-9)
    with pytest.raises(ValueError, match="capacity_ah"):
        coulomb_count(t, t, 1.0, 0.0)
    with pytest.raises(ValueError, match="decreases at sample 2"):
        coulomb_count([0.0, 2.0, 1.0], [1.0, 1.0, 1.0], 1.0, 1.0)


def test_linear_recursion_matches_a_loop_over_long_irregular_traces() -> None:
    rng = np.random.default_rng(0)
    n = 30_000
    a = np.exp(-rng.uniform(0, 3, n))  # total decay e^-45000: many log-domain chunks
    f = rng.normal(size=n)
    ref = np.empty(n)
    ref[0] = 0.3
    for k in range(1, n):
        ref[k] = a[k] * ref[k - 1] + f[k]
    np.testing.assert_allclose(linear_recursion(a, f, 0.3), ref, atol=1e-10)
    const = np.full(n, 0.97)
    ref2 = np.empty(n)
    ref2[0] = -1.0
    for k in range(1, n):
        ref2[k] = 0.97 * ref2[k - 1] + f[k]
    np.testing.assert_allclose(linear_recursion(const, f, -1.0), ref2, atol=1e-10)


def test_linear_recursion_rows_are_independent_recursions() -> None:
    # The margins solve one recursion per instance at once: each row must be its own
    # loop, with its own start, also when one row decays fast enough to need chunks and
    # the others hardly decay.
    rng = np.random.default_rng(1)
    n = 5_000
    a = np.exp(-np.vstack([rng.uniform(0, 1e-3, n), rng.uniform(0, 3, n), rng.uniform(0, 0.1, n)]))
    f = rng.normal(size=(3, n))
    x0 = np.array([0.3, -2.0, 5.0])
    ref = np.empty((3, n))
    ref[:, 0] = x0
    for k in range(1, n):
        ref[:, k] = a[:, k] * ref[:, k - 1] + f[:, k]
    np.testing.assert_allclose(linear_recursion(a, f, x0), ref, rtol=1e-9, atol=1e-9)
    for row in range(3):  # and the same as the 1-D call
        np.testing.assert_allclose(linear_recursion(a[row], f[row], x0[row]), ref[row], atol=1e-9)
    const = np.full((3, n), 0.97)
    ref2 = np.empty((3, n))
    ref2[:, 0] = x0
    for k in range(1, n):
        ref2[:, k] = 0.97 * ref2[:, k - 1] + f[:, k]
    np.testing.assert_allclose(linear_recursion(const, f, x0), ref2, atol=1e-10)


def test_euler_and_exact_agree_for_small_steps(paper) -> None:
    t = np.arange(0, 60, 0.01)
    i = 15 + 5 * np.sin(t)
    exact = simulate_ecm(paper, t, i, 0.8)
    euler = simulate_ecm(paper, t, i, 0.8, method="euler")
    assert np.max(np.abs(exact.voltage_v - euler.voltage_v)) < 2e-4
