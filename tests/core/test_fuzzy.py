import numpy as np
import pytest

from app.core.fuzzy import (
    TrapezoidTS,
    fit_consequents,
    rule_outputs,
    trapezoid_membership,
    ts_output,
)


def test_trapezoid_membership_follows_eq3_on_a_proper_trapezoid():
    u = trapezoid_membership([0.0, 0.5, 1.0, 2.5, 3.5, 4.0, 5.0], [[0.0, 1.0, 3.0, 4.0]])
    np.testing.assert_allclose(u[:, 0], [0.0, 0.5, 1.0, 1.0, 0.5, 0.0, 0.0])


def test_trapezoid_with_vertical_edges_is_a_crisp_step():
    u = trapezoid_membership([-1.0, 0.0, 0.5, 1.0, 1.01], [[0.0, 0.0, 1.0, 1.0]])
    np.testing.assert_allclose(u[:, 0], [0.0, 1.0, 1.0, 1.0, 0.0])


def test_paper_table3_rule1_is_evaluated_literally_errata1():
    # a=-0.2073, b=-0.1045, c=-0.2485, d=0.1568: c < b, so at SoC=0 the falling edge
    # (d - x)/(d - c) = 0.1568/0.4053 governs: 0.387 (ERRATA 1 says 0.39).
    u = trapezoid_membership([0.0], [[-0.2073, -0.1045, -0.2485, 0.1568]])
    assert u[0, 0] == pytest.approx(0.1568 / 0.4053, rel=1e-12)


def test_ts_output_is_the_weighted_mean_eq2_and_nan_outside_all_sets():
    y = ts_output([[0.25, 0.75], [0.0, 0.0]], [[10.0, 20.0], [1.0, 2.0]])
    assert y[0] == pytest.approx(17.5)
    assert np.isnan(y[1])


def test_least_squares_recovers_known_consequents():
    rng = np.random.default_rng(3)
    x = rng.uniform(-2, 2, size=(500, 2))
    u = np.column_stack([np.exp(-((x[:, 0] - 1) ** 2)), np.exp(-((x[:, 0] + 1) ** 2))])
    theta = np.array([[2.0, -1.0, 5.0], [-3.0, 0.5, 1.0]])
    un = u / u.sum(axis=1, keepdims=True)
    y = ts_output(un, rule_outputs(x, theta))
    fit = fit_consequents(x, u, y)
    np.testing.assert_allclose(fit.consequents, theta, atol=1e-9)
    assert fit.rank == 6
    assert fit.rmse < 1e-9
    assert 1 < fit.condition_number < 1e6


def test_least_squares_stays_finite_when_the_normal_equations_are_singular():
    # Two identical rules: X'^T X' is exactly singular; lstsq still returns a fit.
    x = np.linspace(0, 1, 50)
    u = np.ones((50, 2))
    fit = fit_consequents(x, u, 3 * x + 1)
    assert np.all(np.isfinite(fit.consequents))
    assert fit.rank == 2
    assert fit.rmse < 1e-12


def test_fit_consequents_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="must agree"):
        fit_consequents(np.zeros((5, 1)), np.ones((4, 2)), np.zeros(5))


def test_trapezoid_ts_round_trips_through_dict_and_extrapolates_with_end_rules():
    model = TrapezoidTS(
        points=[[0.0, 0.0, 1.0, 2.0], [1.0, 2.0, 3.0, 3.0]],
        slopes=[1.0, 2.0],
        intercepts=[0.0, -2.0],
    )
    again = TrapezoidTS.from_dict(model.to_dict())
    x = np.array([-1.0, 0.5, 1.5, 2.5, 10.0])
    np.testing.assert_allclose(again(x), model(x))
    # In the overlap [1, 2] both rules weigh in: at 1.5 memberships are 0.5 and 0.5.
    assert model(1.5) == pytest.approx(0.5 * 1.5 + 0.5 * (2 * 1.5 - 2))
    # Outside every support the nearest rule's consequent is used.
    assert model(10.0) == pytest.approx(18.0)
    assert model(-1.0) == pytest.approx(-1.0)
    assert model.slope(0.5) == pytest.approx(1.0)
