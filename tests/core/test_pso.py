import numpy as np
import pytest

from app.core.pso import constriction_factor, pso_minimize


def shifted_rosenbrock(p):
    x, y = p[:, 0] - 0.5, p[:, 1] + 1.0
    return (1 - x) ** 2 + 100 * (y - x**2) ** 2


def test_constriction_factor_eq11_is_clerc_0_7298():
    assert constriction_factor(2.05, 2.05) == pytest.approx(0.729844, abs=1e-6)
    with pytest.raises(ValueError, match="c1 \\+ c2 > 4"):
        constriction_factor(2.0, 2.0)


def test_pso_finds_a_known_minimum_and_reports_progress():
    calls = []
    result = pso_minimize(
        shifted_rosenbrock,
        [-5.0, -5.0],
        [5.0, 5.0],
        np.random.default_rng(0),
        n_particles=30,
        n_iterations=150,
        progress=lambda it, n, cost, pos: calls.append((it, n, cost)),
    )
    np.testing.assert_allclose(result.best_position, [1.5, 0.0], atol=1e-3)
    assert result.best_cost < 1e-6
    assert [c[0] for c in calls] == list(range(1, 151))
    assert np.all(np.diff(result.history) <= 0)  # the global best never gets worse
    assert result.n_evaluations == 30 * 151


def test_pso_is_reproducible_from_the_generator_and_stays_in_bounds():
    seen = []

    def cost(p):
        seen.append(p.copy())
        return np.sum((p - 3.0) ** 2, axis=1)  # minimum outside the box: at the bound

    a = pso_minimize(cost, [0.0, 0.0], [2.0, 1.0], np.random.default_rng(4), n_iterations=30)
    b = pso_minimize(
        lambda p: np.sum((p - 3.0) ** 2, axis=1),
        [0.0, 0.0],
        [2.0, 1.0],
        np.random.default_rng(4),
        n_iterations=30,
    )
    np.testing.assert_array_equal(a.best_position, b.best_position)
    allp = np.vstack(seen)
    assert allp.min() >= 0.0 and allp[:, 0].max() <= 2.0 and allp[:, 1].max() <= 1.0
    np.testing.assert_allclose(a.best_position, [2.0, 1.0], atol=1e-9)


def test_chunks_are_evaluated_together():
    sizes = []

    def cost(p):
        sizes.append(len(p))
        return np.sum(p**2, axis=1)

    pso_minimize(cost, [-1.0], [1.0], np.random.default_rng(0), n_particles=5, n_iterations=2,
                 chunk_size=2)  # fmt: skip
    assert sizes == [5, 2, 2, 1, 2, 2, 1]


def test_prefetch_sees_the_positions_the_swarm_then_takes() -> None:
    """Speculation changes what is evaluated early, never the swarm's path."""

    def sphere(p):  # type: ignore[no-untyped-def]
        return np.sum((np.asarray(p) - 0.3) ** 2, axis=1)

    plain = pso_minimize(sphere, [-1, -1], [1, 1], np.random.default_rng(5), n_particles=8,
                         n_iterations=5, chunk_size=2)  # fmt: skip
    told: list[tuple[float, ...]] = []
    asked: list[tuple[float, ...]] = []

    def cost(p):  # type: ignore[no-untyped-def]
        asked.extend(map(tuple, p))
        return sphere(p)

    spec = pso_minimize(cost, [-1, -1], [1, 1], np.random.default_rng(5), n_particles=8,
                        n_iterations=5, chunk_size=2,
                        prefetch=lambda p: told.extend(map(tuple, p)), lookahead=6)  # fmt: skip
    np.testing.assert_array_equal(plain.history, spec.history)
    np.testing.assert_array_equal(plain.best_position, spec.best_position)
    assert len(told) > len(asked) - 8  # up to 6 per chunk told ahead
    hits = len(set(asked[8:]) & set(told))
    assert hits == len(asked) - 8  # every moved position was told before it was asked
