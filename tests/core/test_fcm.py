import numpy as np
import pytest
import skfuzzy

from app.core.fcm import fcm, fcm_memberships, fcm_objective, kmeanspp_centers


def blobs(rng, centers, n_each=300, spread=0.3):
    return np.vstack([rng.normal(c, spread, size=(n_each, len(c))) for c in centers])


def test_fcm_recovers_known_clusters():
    rng = np.random.default_rng(0)
    truth = np.array([[0.0, 0.0], [5.0, 1.0], [1.0, 6.0]])
    x = blobs(rng, truth)
    result = fcm(x, 3, 2.0, rng)
    assert result.converged
    order = [int(np.argmin(np.linalg.norm(result.centers - t, axis=1))) for t in truth]
    assert sorted(order) == [0, 1, 2]
    np.testing.assert_allclose(result.centers[order], truth, atol=0.1)
    np.testing.assert_allclose(result.memberships.sum(axis=1), 1.0, atol=1e-12)
    # Samples of the first blob belong mostly to the first cluster.
    assert np.mean(result.memberships[:300, order[0]] > 0.8) > 0.9


def test_fcm_matches_scikit_fuzzy_cmeans_from_the_same_start():
    rng = np.random.default_rng(7)
    x = blobs(rng, [[0.0, 0.0, 0.0], [3.0, 3.0, 0.0], [0.0, 4.0, 2.0], [4.0, 0.0, 4.0]], 200, 1.0)
    u0 = rng.random((x.shape[0], 4))
    u0 /= u0.sum(axis=1, keepdims=True)
    maxiter = 40
    cntr, u, _, _, _, n_iter, _ = skfuzzy.cmeans(
        x.T, 4, 1.7, error=0.0, maxiter=maxiter, init=u0.T.copy()
    )
    ours = fcm(x, 4, 1.7, rng, max_iter=n_iter, tol=0.0, init_memberships=u0)
    assert ours.n_iter == n_iter
    np.testing.assert_allclose(ours.centers, cntr, atol=1e-9)
    np.testing.assert_allclose(ours.memberships, u.T, atol=1e-9)
    assert ours.objective == pytest.approx(fcm_objective(x, cntr, u.T, 1.7), rel=1e-10)


def test_memberships_near_m_equal_one_do_not_overflow():
    x = np.array([[0.0], [0.9], [2.0], [1000.0]])
    u = fcm_memberships(x, np.array([[0.0], [2.0]]), 1.01)
    assert np.all(np.isfinite(u))
    np.testing.assert_allclose(u.sum(axis=1), 1.0)
    assert u[0, 0] == pytest.approx(1.0)
    assert u[1, 0] > 0.99  # closer to 0 than to 2: near-crisp at m=1.01


def test_fcm_rejects_bad_arguments():
    x = np.zeros((10, 2))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="m must be > 1"):
        fcm(x, 2, 1.0, rng)
    with pytest.raises(ValueError, match="n_clusters"):
        fcm(x, 11, 2.0, rng)
    with pytest.raises(ValueError, match="NaN"):
        fcm(np.full((10, 2), np.nan), 2, 2.0, rng)


def test_kmeanspp_seeding_is_reproducible_and_spreads_centres():
    rng_data = np.random.default_rng(1)
    x = blobs(rng_data, [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]], 100, 0.2)
    a = kmeanspp_centers(x, 3, np.random.default_rng(5))
    b = kmeanspp_centers(x, 3, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    d = np.linalg.norm(a[:, None] - a[None], axis=2)
    assert d[np.triu_indices(3, 1)].min() > 5.0
