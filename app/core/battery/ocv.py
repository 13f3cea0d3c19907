"""Fuzzy OCV(SoC) and SoC(OCV) models (Section 3.3.1, Fig. 5, Tables 3 and 4).

A model is a one-input T-S system with trapezoid premises, Eq. (3), and linear
consequents fitted by global least squares, Eqs. (6)-(9). Fitted trapezoids are always
proper (a <= b <= c <= d) and neighbouring rules overlap, so the model is smooth between
segments; the first and last rules are shoulders that extend past the data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.core.fuzzy import TrapezoidTS, fit_consequents


def trapezoid_partition(x: ArrayLike, n_rules: int, *, overlap: float = 0.25) -> np.ndarray:
    """Proper, overlapping trapezoids covering the range of ``x``.

    Edges are quantiles of ``x`` so that every rule sees data; each interior edge is
    blurred over ``overlap`` times the narrower neighbouring interval.

    Returns
    -------
    ndarray, shape (n_rules, 4)
    """
    xs = np.sort(np.asarray(x, dtype=float).ravel())
    if n_rules < 1:
        raise ValueError("n_rules must be >= 1")
    if xs.size < 2 * n_rules or xs[0] == xs[-1]:
        raise ValueError(f"need at least {2 * n_rules} distinct points for {n_rules} rules")
    edges = np.quantile(xs, np.linspace(0.0, 1.0, n_rules + 1))
    widths = np.diff(edges)
    if np.any(widths <= 0):
        edges = np.linspace(xs[0], xs[-1], n_rules + 1)
        widths = np.diff(edges)
    half = np.zeros(n_rules + 1)
    half[1:-1] = overlap * np.minimum(widths[:-1], widths[1:])
    span = xs[-1] - xs[0]
    points = np.column_stack(
        [edges[:-1] - half[:-1], edges[:-1] + half[:-1], edges[1:] - half[1:], edges[1:] + half[1:]]
    )
    # Shoulders: the end rules stay at full membership well beyond the data.
    points[0, 0], points[0, 1] = edges[0] - span, edges[0] - span
    points[-1, 2], points[-1, 3] = edges[-1] + span, edges[-1] + span
    return points


def fit_trapezoid_ts(
    x: ArrayLike, y: ArrayLike, n_rules: int = 5, *, overlap: float = 0.25
) -> TrapezoidTS:
    """Fit a one-input T-S model ``y(x)`` with trapezoid premises.

    Premises from :func:`trapezoid_partition`, consequents from Eqs. (6)-(9).

    Parameters
    ----------
    x, y : array_like, shape (N,)
    n_rules : int
    """
    xs = np.asarray(x, dtype=float).ravel()
    ys = np.asarray(y, dtype=float).ravel()
    ok = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = xs[ok], ys[ok]
    points = trapezoid_partition(xs, n_rules, overlap=overlap)
    model = TrapezoidTS(points=points, slopes=np.zeros(n_rules), intercepts=np.zeros(n_rules))
    fit = fit_consequents(xs, model.memberships(xs), ys)
    return TrapezoidTS(
        points=points, slopes=fit.consequents[:, 0], intercepts=fit.consequents[:, 1]
    )


def fit_inverse_ocv(
    soc: ArrayLike, ocv_v: ArrayLike, n_rules: int, *, overlap: float = 0.5
) -> TrapezoidTS:
    """SoC(OCV) fitted from samples of a curve OCV(SoC), SoC increasing.

    Where the curve is not increasing (the paper's Table 3 dips by 24 mV near SoC
    0.10-0.17 and by 9 mV near 0.35-0.41), only the samples that set a new running
    maximum of OCV are kept: the inverse then maps a voltage to the lowest SoC that
    reaches it, the conservative choice for a minimum-charge limit (Eq. (36)).
    """
    s = np.asarray(soc, dtype=float).ravel()
    v = np.asarray(ocv_v, dtype=float).ravel()
    keep = np.concatenate([[True], v[1:] > np.maximum.accumulate(v)[:-1]])
    if keep.sum() < 2 * n_rules:
        raise ValueError("the OCV curve barely increases: SoC(OCV) cannot be fitted")
    return fit_trapezoid_ts(v[keep], s[keep], n_rules, overlap=overlap)


def invert_ocv_model(
    ocv_of_soc: TrapezoidTS,
    n_rules: int = 8,
    *,
    soc_range: tuple[float, float] = (0.0, 1.0),
    overlap: float = 0.5,
) -> TrapezoidTS:
    """SoC(OCV) fitted from the forward model OCV(SoC) (ERRATA 2).

    Samples the forward model densely on ``soc_range``, resamples it by arc length
    (:func:`arc_length_samples`, so rules gather where the curve bends) and fits the
    inverse with :func:`fit_inverse_ocv`.
    """
    soc = np.linspace(soc_range[0], soc_range[1], 2001)
    xs, ys = arc_length_samples(soc, ocv_of_soc(soc))
    return fit_inverse_ocv(xs, ys, n_rules, overlap=overlap)


def arc_length_samples(
    x: ArrayLike, y: ArrayLike, n_samples: int = 400
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a curve ``y(x)`` uniformly in normalised arc length.

    Both axes are scaled to their ranges first, so a steep end (an OCV curve near empty)
    gets as many samples per unit of change as a flat middle. With the quantile edges of
    :func:`trapezoid_partition` this puts rules where the curve bends.

    Parameters
    ----------
    x, y : array_like, shape (N,)
        ``x`` increasing; linear interpolation between the points.
    n_samples : int

    Returns
    -------
    xs, ys : ndarray, shape (n_samples,)
    """
    xv = np.asarray(x, dtype=float).ravel()
    yv = np.asarray(y, dtype=float).ravel()
    if xv.size < 2 or np.any(np.diff(xv) <= 0):
        raise ValueError("arc_length_samples needs at least 2 points with increasing x")
    sx = max(float(np.ptp(xv)), 1e-12)
    sy = max(float(np.ptp(yv)), 1e-12)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xv) / sx, np.diff(yv) / sy))])
    xs = np.interp(np.linspace(0.0, s[-1], n_samples), s, xv)
    return xs, np.interp(xs, xv, yv)


@dataclass(frozen=True, eq=False)
class OcvFit:
    """Fuzzy OCV(SoC) and SoC(OCV) models fitted from one curve (:func:`fit_ocv_models`).

    Attributes
    ----------
    ocv_of_soc, soc_of_ocv : TrapezoidTS
    rmse_v, max_abs_error_v : float
        Error of ``ocv_of_soc`` against the reference curve.
    round_trip_max_abs_soc : float
        ``max |SoC(OCV(s)) - s|`` over the curve's SoC range.
    monotone : bool
        Whether ``ocv_of_soc`` increases over the curve's SoC range (1001 points).
    """

    ocv_of_soc: TrapezoidTS
    soc_of_ocv: TrapezoidTS
    rmse_v: float
    max_abs_error_v: float
    round_trip_max_abs_soc: float
    monotone: bool


def fit_ocv_models(
    soc: ArrayLike,
    ocv_v: ArrayLike,
    n_rules: int = 8,
    *,
    overlap: float = 0.5,
    n_samples: int = 400,
) -> OcvFit:
    """Fit fuzzy OCV(SoC) and SoC(OCV), Section 3.3.1 (Fig. 5), from a dense curve.

    Both models are one-input T-S systems with proper trapezoid premises (Eq. (3)) and
    least-squares consequents (Eqs. (6)-(9)), fitted to the same arc-length resampling
    of the curve (:func:`arc_length_samples`) so that rules gather where the curve bends
    (a Li-ion OCV falls steeply near empty). SoC(OCV) is fitted from the part of the
    curve where OCV sets a new running maximum (as :func:`invert_ocv_model`), not taken
    from a separate table (ERRATA 2).

    Parameters
    ----------
    soc, ocv_v : array_like, shape (N,)
        Reference curve, SoC increasing (e.g. an interpolant sampled densely).
    n_rules : int
    overlap : float
        Edge blur of :func:`trapezoid_partition`; 0.5 gives smoother, monotone blends.
    n_samples : int
    """
    s = np.asarray(soc, dtype=float).ravel()
    v = np.asarray(ocv_v, dtype=float).ravel()
    xs, ys = arc_length_samples(s, v, n_samples)
    forward = fit_trapezoid_ts(xs, ys, n_rules, overlap=overlap)
    inverse = fit_inverse_ocv(xs, ys, n_rules, overlap=overlap)
    grid = np.linspace(s[0], s[-1], 1001)
    err = forward(grid) - np.interp(grid, s, v)
    return OcvFit(
        ocv_of_soc=forward,
        soc_of_ocv=inverse,
        rmse_v=float(np.sqrt(np.mean(err**2))),
        max_abs_error_v=float(np.max(np.abs(err))),
        round_trip_max_abs_soc=float(np.max(np.abs(inverse(forward(grid)) - grid))),
        monotone=bool(np.all(np.diff(forward(grid)) > 0)),
    )


@dataclass(frozen=True, eq=False)
class MonotoneOcv:
    """The forward OCV(SoC) model as an increasing table, with the table's own slope.

    Beyond the paper: the EKF linearises Eq. (23) with ``C = [dV_oc/dSoC, -1]`` (Eq. (25)),
    and the paper takes the slope as the membership-weighted consequent slope. Where the
    fuzzy curve is not increasing (the paper's Table 3 dips by 24 mV near SoC 0.10-0.17 and
    by 9 mV near 0.35-0.41) or bends between rules, that slope is not the curve's: at SoC
    0.375 of the paper's model it is +1.48 V while the curve falls. The filter then moves
    the SoC the wrong way for the voltage it sees, and the innovation grows instead of
    shrinking: the run-away of issue 18 (SoC 0.388 -> 0.484 while the pack went from 0.35 to
    0.28). This table is the running maximum of the model on ``n`` + 1 points over [0, 1]
    (the same "lowest SoC that reaches the voltage" as SoC(OCV), :func:`fit_inverse_ocv`),
    linear between points, and its slope is the table's, so the prediction and its Jacobian
    are of one function. Where the table is flat the voltage carries no SoC information and
    the filter does not pretend otherwise. Beyond [0, 1] the end segments are extended.
    """

    ocv_v: tuple[float, ...]

    @classmethod
    def from_model(cls, ocv_of_soc: TrapezoidTS, n: int = 400) -> MonotoneOcv:
        grid = np.linspace(0.0, 1.0, n + 1)
        v = np.maximum.accumulate(np.asarray(ocv_of_soc(grid), dtype=float))
        return cls(ocv_v=tuple(float(x) for x in v))

    def value_and_slope(self, soc: float) -> tuple[float, float]:
        """``V_oc(soc)`` and ``dV_oc/dSoC`` of the table (V, V per unit SoC)."""
        v = self.ocv_v
        n = len(v) - 1
        x = soc * n
        i = min(max(math.floor(x), 0), n - 1)
        slope = (v[i + 1] - v[i]) * n
        return v[i] + (x - i) * (v[i + 1] - v[i]), slope

    def running_max_below(self, soc: float) -> float:
        """The highest table voltage at the grid points at or below ``soc``, V."""
        v = self.ocv_v
        n = len(v) - 1
        return v[min(max(math.floor(soc * n), 0), n)]

    def soc_at(self, ocv_v: float) -> float:
        """The lowest SoC in [0, 1] whose table voltage reaches ``ocv_v`` (clipped)."""
        v = np.asarray(self.ocv_v)
        n = v.size - 1
        if ocv_v <= v[0]:
            return 0.0
        if ocv_v >= v[-1]:
            return 1.0
        j = int(np.searchsorted(v, ocv_v, side="left"))  # v[j-1] < ocv_v <= v[j]
        frac = (ocv_v - v[j - 1]) / (v[j] - v[j - 1])
        return float((j - 1 + frac) / n)
