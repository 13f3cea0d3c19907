"""Fuzzy C-means, Eqs. (4)-(5), vectorised.

The iteration is Bezdek's alternating optimisation, the one scikit-fuzzy's ``cmeans``
implements; ``tests/core/test_fcm.py`` checks that both give the same centres and
objective from the same initial memberships. Differences from ``cmeans`` that matter:

* data are samples x features (``cmeans`` wants the transpose and silently accepts
  either);
* randomness comes from the caller's ``np.random.Generator`` (``cmeans(seed=...)``
  resets numpy's global state);
* the stopping rule is the largest change of any membership (``cmeans`` uses the
  unscaled Frobenius norm, which grows with N, so large data sets never stop early);
* ``objective`` is Eq. (4) for the returned (centres, memberships) pair.

Speed comes from squared distances computed as ``|x|^2 - 2 x.v + |v|^2`` with one matrix
product, and one ``pow`` per element for Eq. (5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

_TINY = 1e-300


@dataclass(frozen=True, eq=False)
class FcmResult:
    """Clusters found by :func:`fcm`.

    Attributes
    ----------
    centers : ndarray, shape (M, n)
    memberships : ndarray, shape (N, M)
        Eq. (5) for ``centers``; rows sum to one.
    objective : float
        J_m of Eq. (4) for (centers, memberships).
    n_iter : int
    converged : bool
        True when the membership change fell below ``tol`` before ``max_iter``.
    """

    centers: FloatArray
    memberships: FloatArray
    objective: float
    n_iter: int
    converged: bool


def squared_distances(x: FloatArray, centers: FloatArray) -> FloatArray:
    """``||x_k - v_i||^2`` for all pairs, shape (N, M), clipped at zero."""
    d2 = (
        np.einsum("ij,ij->i", x, x)[:, None]
        - 2.0 * (x @ centers.T)
        + np.einsum("ij,ij->i", centers, centers)[None, :]
    )
    return np.maximum(d2, 0.0)


def _memberships_from_d2(d2: FloatArray, m: float) -> FloatArray:
    """Eq. (5) from squared distances.

    ``u_ik = 1 / sum_j (d_ik / d_jk)^(2/(m-1)) = d_ik^(-2/(m-1)) / sum_j d_jk^(-2/(m-1))``.
    A sample sitting on a centre gets membership 1 there (the limit of Eq. (5)).
    Distances are scaled per row by their minimum first, so that the power cannot
    overflow for exponents near m = 1 (2/(m-1) = 200 at m = 1.01).
    """
    d2 = np.maximum(d2, _TINY)
    ratio = d2 / d2.min(axis=1, keepdims=True)  # >= 1, exact zero handled by _TINY
    w = ratio ** (-1.0 / (m - 1.0))  # (d^2)^(-1/(m-1)) = d^(-2/(m-1))
    return w / w.sum(axis=1, keepdims=True)


def fcm_memberships(x: ArrayLike, centers: ArrayLike, m: float) -> FloatArray:
    """Membership of each sample in each cluster, Eq. (5) (with x_k for x_i, ERRATA 5).

    Parameters
    ----------
    x : array_like, shape (N, n)
    centers : array_like, shape (M, n)
    m : float, > 1

    Returns
    -------
    ndarray, shape (N, M), rows summing to one.
    """
    xs = np.atleast_2d(np.asarray(x, dtype=float))
    v = np.atleast_2d(np.asarray(centers, dtype=float))
    if m <= 1.0:
        raise ValueError(f"the FCM exponent m must be > 1, got {m}")
    return _memberships_from_d2(squared_distances(xs, v), m)


def fcm_objective(x: ArrayLike, centers: ArrayLike, memberships: ArrayLike, m: float) -> float:
    """J_m = sum_k sum_i u_ik^m ||x_k - v_i||^2, Eq. (4)."""
    xs = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.asarray(memberships, dtype=float)
    return float(np.sum(u**m * squared_distances(xs, np.atleast_2d(centers))))


def fcm(
    x: ArrayLike,
    n_clusters: int,
    m: float,
    rng: np.random.Generator,
    *,
    max_iter: int = 300,
    tol: float = 1e-5,
    init_memberships: ArrayLike | None = None,
    init_centers: ArrayLike | None = None,
) -> FcmResult:
    """Fuzzy C-means clustering minimising Eq. (4).

    Alternates the centre update ``v_i = sum_k u_ik^m x_k / sum_k u_ik^m`` and the
    membership update of Eq. (5) until the largest membership change is below ``tol``.

    Parameters
    ----------
    x : array_like, shape (N, n)
        Samples in rows.
    n_clusters : int
        M >= 1 (and <= N).
    m : float
        Weighting exponent, > 1.
    rng : numpy.random.Generator
        Draws the initial memberships (rows of a uniform matrix, normalised, as
        ``cmeans`` does) when neither ``init_memberships`` nor ``init_centers`` is given.
    max_iter, tol
        Stopping rule.
    init_memberships : array_like, shape (N, M), optional
    init_centers : array_like, shape (M, n), optional
        Warm start; takes precedence over ``init_memberships``.
    """
    xs = np.atleast_2d(np.asarray(x, dtype=float))
    n_samples = xs.shape[0]
    if not 1 <= n_clusters <= n_samples:
        raise ValueError(f"n_clusters must be in [1, {n_samples}], got {n_clusters}")
    if m <= 1.0:
        raise ValueError(f"the FCM exponent m must be > 1, got {m}")
    if not np.all(np.isfinite(xs)):
        raise ValueError("FCM data contain NaN or infinite values")

    if init_centers is not None:
        u = fcm_memberships(xs, init_centers, m)
    elif init_memberships is not None:
        u = np.asarray(init_memberships, dtype=float)
        u = u / u.sum(axis=1, keepdims=True)
    else:
        u = rng.random((n_samples, n_clusters))
        u /= u.sum(axis=1, keepdims=True)

    converged = False
    n_iter = 0
    x_sq = np.einsum("ij,ij->i", xs, xs)[:, None]
    inv = -1.0 / (m - 1.0)
    um = u**m
    for n_iter in range(1, max_iter + 1):  # noqa: B007 - n_iter is reported
        centers = (um.T @ xs) / np.maximum(um.sum(axis=0)[:, None], _TINY)
        d2 = x_sq - 2.0 * (xs @ centers.T) + np.einsum("ij,ij->i", centers, centers)[None, :]
        d2 = np.maximum(d2, _TINY)
        ratio = d2 / d2.min(axis=1, keepdims=True)
        w = ratio**inv  # Eq. (5) numerators: the one pow per element
        total = w.sum(axis=1, keepdims=True)
        u_new = w / total
        # u^m = w^m / total^m and w^m = w * w^(m-1) = w / ratio: no second pow per element.
        um = (w / ratio) / total**m
        change = float(np.max(np.abs(u_new - u)))
        u = u_new
        if change < tol:
            converged = True
            break
    # (centers, u) is a consistent pair: u is Eq. (5) for these centres.
    return FcmResult(
        centers=centers,
        memberships=u,
        objective=fcm_objective(xs, centers, u, m),
        n_iter=n_iter,
        converged=converged,
    )


def kmeanspp_centers(
    x: ArrayLike, n_clusters: int, rng: np.random.Generator, *, max_samples: int = 4000
) -> FloatArray:
    """Initial centres by k-means++ seeding (Arthur and Vassilvitskii, 2007).

    Used as a warm start for :func:`fcm`: compared with random initial memberships it
    starts near a good partition, so FCM needs far fewer iterations on large data sets.
    Seeding runs on a random subsample of at most ``max_samples`` points.

    Returns
    -------
    ndarray, shape (n_clusters, n)
    """
    xs = np.atleast_2d(np.asarray(x, dtype=float))
    if xs.shape[0] > max_samples:
        xs = xs[rng.choice(xs.shape[0], size=max_samples, replace=False)]
    centers = np.empty((n_clusters, xs.shape[1]))
    centers[0] = xs[rng.integers(xs.shape[0])]
    closest = squared_distances(xs, centers[:1])[:, 0]
    for i in range(1, n_clusters):  # n_clusters <= 20: a loop over clusters, not samples
        total = closest.sum()
        if total > 0:
            pick = int(rng.choice(xs.shape[0], p=closest / total))
        else:
            pick = int(rng.integers(xs.shape[0]))
        centers[i] = xs[pick]
        closest = np.minimum(closest, squared_distances(xs, centers[i : i + 1])[:, 0])
    return centers
