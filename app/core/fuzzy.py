"""Takagi-Sugeno machinery of Section 3.1: trapezoid premises and least-squares consequents.

A T-S system is a set of rules "if x is A_i then y_i = a_i x + b_i" (Eq. (1)) whose output
is the membership-weighted mean of the rule outputs (Eq. (2)). The premises are either
trapezoids (Eq. (3), used by the battery's OCV models) or fuzzy C-means clusters (Eq. (5),
used by the power model, see :mod:`app.core.fcm`). The consequents are fitted globally by
least squares, Eqs. (6)-(9).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def trapezoid_membership(x: ArrayLike, points: ArrayLike) -> FloatArray:
    """Membership of ``x`` in trapezoids, Eq. (3), evaluated literally.

    ``u = max(min((x - a) / (b - a), 1, (d - x) / (d - c)), 0)``

    The formula is applied as printed even when the points are not ordered (the paper's
    Table 3 rule 1 has c < b, see ERRATA 1). A vertical edge (``a == b`` or ``c == d``)
    is a crisp step: the edge term is 1 on the inside (``x >= a`` or ``x <= d``) and 0
    outside.

    Parameters
    ----------
    x : array_like, shape (N,)
        Inputs.
    points : array_like, shape (R, 4)
        Rows ``[a, b, c, d]``, one per rule.

    Returns
    -------
    ndarray, shape (N, R)
        Membership of each input in each rule's set, in [0, 1].
    """
    xs = np.asarray(x, dtype=float).reshape(-1, 1)
    p = np.atleast_2d(np.asarray(points, dtype=float))
    a, b, c, d = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        rising = np.where(b != a, (xs - a) / (b - a), np.where(xs >= a, 1.0, 0.0))
        falling = np.where(d != c, (d - xs) / (d - c), np.where(xs <= d, 1.0, 0.0))
    return np.maximum(np.minimum(np.minimum(rising, 1.0), falling), 0.0)


def ts_output(memberships: ArrayLike, rule_outputs: ArrayLike) -> FloatArray:
    """Weighted mean of the rule outputs, Eq. (2).

    Parameters
    ----------
    memberships : array_like, shape (N, R)
    rule_outputs : array_like, shape (N, R)

    Returns
    -------
    ndarray, shape (N,)
        NaN where every membership is zero (the input is outside all premises).
    """
    u = np.asarray(memberships, dtype=float)
    y = np.asarray(rule_outputs, dtype=float)
    total = u.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, (u * y).sum(axis=1) / total, np.nan)


def normalise_memberships(memberships: ArrayLike) -> FloatArray:
    """Rows scaled to sum to one, so that Eq. (2) is linear in the consequents.

    Fuzzy C-means memberships already sum to one; trapezoid memberships do not, and the
    least-squares problem of Eqs. (6)-(9) must use the same weights as Eq. (2) for the
    fitted consequents to minimise the error of the model's actual output.
    Rows of zeros stay zero.
    """
    u = np.asarray(memberships, dtype=float)
    total = u.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, u / total, 0.0)


@dataclass(frozen=True, eq=False)
class ConsequentFit:
    """Result of the global least-squares fit, Eqs. (6)-(9).

    Attributes
    ----------
    consequents : ndarray, shape (R, n + 1)
        Row i is ``[a_i1 ... a_in, b_i]``: slopes for the n inputs, then the intercept.
    condition_number : float
        2-norm condition number of X' (Eq. (7)); large values mean a poorly determined fit.
    rank : int
        Numerical rank of X'.
    rmse : float
        Root-mean-square residual on the training data, in the output's units.
    """

    consequents: FloatArray
    condition_number: float
    rank: int
    rmse: float


def fit_consequents(x: ArrayLike, memberships: ArrayLike, y: ArrayLike) -> ConsequentFit:
    """Global least-squares consequents, Eqs. (6)-(9).

    Builds ``X_e = [X 1]`` (Eq. (6)) and ``X' = [diag(U_1) X_e ... diag(U_M) X_e]``
    (Eq. (7)) with the memberships normalised per sample (so the fit minimises the
    error of Eq. (2) also for trapezoids), and solves Eq. (8) with an SVD-based
    ``lstsq`` instead of the explicit inverse of the normal equations: at m = 3.5 and
    M = 20 the normal matrix has a condition number near 1e11 and Cholesky fails.

    Parameters
    ----------
    x : array_like, shape (N, n) or (N,)
    memberships : array_like, shape (N, R)
    y : array_like, shape (N,)
    """
    xs = np.asarray(x, dtype=float)
    if xs.ndim == 1:
        xs = xs[:, None]
    ys = np.asarray(y, dtype=float).ravel()
    u = normalise_memberships(memberships)
    n_samples, n_inputs = xs.shape
    n_rules = u.shape[1]
    if u.shape[0] != n_samples or ys.shape[0] != n_samples:
        raise ValueError(
            f"x has {n_samples} rows, memberships {u.shape[0]}, y {ys.shape[0]}: they must agree"
        )
    x_e = np.hstack([xs, np.ones((n_samples, 1))])  # Eq. (6)
    x_prime = (u[:, :, None] * x_e[:, None, :]).reshape(n_samples, n_rules * (n_inputs + 1))
    theta, _, rank, sv = np.linalg.lstsq(x_prime, ys, rcond=None)  # Eq. (8), stably
    residual = x_prime @ theta - ys
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else float("inf")
    return ConsequentFit(
        consequents=theta.reshape(n_rules, n_inputs + 1),  # Eq. (9)
        condition_number=cond,
        rank=int(rank),
        rmse=float(np.sqrt(np.mean(residual**2))) if n_samples else float("nan"),
    )


def rule_outputs(x: ArrayLike, consequents: ArrayLike) -> FloatArray:
    """Each rule's linear consequent ``y_i = a_i . x + b_i`` (Eqs. (1), (13), (16)).

    Parameters
    ----------
    x : array_like, shape (N, n) or (N,)
    consequents : array_like, shape (R, n + 1)

    Returns
    -------
    ndarray, shape (N, R)
    """
    xs = np.asarray(x, dtype=float)
    if xs.ndim == 1:
        xs = xs[:, None]
    theta = np.asarray(consequents, dtype=float)
    return xs @ theta[:, :-1].T + theta[:, -1]


@dataclass(frozen=True, eq=False)
class TrapezoidTS:
    """A one-input T-S model with trapezoid premises (the paper's Tables 3 and 4).

    Attributes
    ----------
    points : ndarray, shape (R, 4)
        Trapezoid points ``[a, b, c, d]`` per rule, Eq. (3).
    slopes, intercepts : ndarray, shape (R,)
        Consequents ``y_i = slope_i * x + intercept_i``.
    """

    points: FloatArray
    slopes: FloatArray
    intercepts: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", np.atleast_2d(np.asarray(self.points, dtype=float)))
        object.__setattr__(self, "slopes", np.asarray(self.slopes, dtype=float).ravel())
        object.__setattr__(self, "intercepts", np.asarray(self.intercepts, dtype=float).ravel())
        n = self.points.shape[0]
        if self.points.shape[1] != 4 or self.slopes.size != n or self.intercepts.size != n:
            raise ValueError("a TrapezoidTS needs R x 4 points and R slopes and intercepts")

    @property
    def n_rules(self) -> int:
        return int(self.points.shape[0])

    @property
    def domain(self) -> tuple[float, float]:
        """Where at least one premise can be non-zero: [min a, max d]."""
        return float(self.points[:, 0].min()), float(self.points[:, 3].max())

    def memberships(self, x: ArrayLike) -> FloatArray:
        """Eq. (3) for every rule, shape (N, R).

        Outside every support (all memberships zero), the rule whose core is nearest
        gets membership 1, so that the model extrapolates with its end rules instead of
        returning NaN; callers that care check :attr:`domain`.
        """
        xs = np.asarray(x, dtype=float).ravel()
        u = trapezoid_membership(xs, self.points)
        empty = u.sum(axis=1) == 0
        if np.any(empty):
            lo = np.minimum(self.points[:, 1], self.points[:, 2])
            hi = np.maximum(self.points[:, 1], self.points[:, 2])
            gap = np.maximum(lo - xs[empty, None], 0) + np.maximum(xs[empty, None] - hi, 0)
            fallback = np.zeros_like(gap)
            fallback[np.arange(gap.shape[0]), np.argmin(gap, axis=1)] = 1.0
            u[empty] = fallback
        return u

    def __call__(self, x: ArrayLike) -> FloatArray:
        """Model output, Eq. (2), shape (N,) (or a 0-d array for a scalar input)."""
        xs = np.asarray(x, dtype=float)
        u = self.memberships(xs.ravel())
        y = ts_output(u, xs.reshape(-1, 1) * self.slopes + self.intercepts)
        return y.reshape(xs.shape)

    def slope(self, x: ArrayLike) -> FloatArray:
        """Membership-weighted consequent slope, the paper's dV_oc/dSoC for the EKF.

        Section 3.3.2 takes the derivative "of its consequent": the memberships are held
        fixed, so this is ``sum u_i a_i / sum u_i`` and ignores the derivative of the
        memberships themselves.
        """
        xs = np.asarray(x, dtype=float)
        u = self.memberships(xs.ravel())
        return ts_output(u, np.broadcast_to(self.slopes, u.shape)).reshape(xs.shape)

    def to_dict(self) -> dict[str, Any]:
        return {
            "rules": [
                {"trapezoid": [float(v) for v in p], "slope": float(s), "intercept": float(i)}
                for p, s, i in zip(self.points, self.slopes, self.intercepts, strict=True)
            ]
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrapezoidTS:
        rules = data["rules"] if isinstance(data, dict) else data
        return cls(
            points=np.array([r["trapezoid"] for r in rules], dtype=float),
            slopes=np.array([r["slope"] for r in rules], dtype=float),
            intercepts=np.array([r["intercept"] for r in rules], dtype=float),
        )
