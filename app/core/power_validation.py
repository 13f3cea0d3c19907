"""Validation statistics of a power model and the baselines it must beat.

* :func:`error_statistics`, :func:`window_error_statistics`: summaries of held-out power
  errors (measured minus predicted), per sample and of the mean over windows (what the
  energy of Eq. (17) depends on).
* Baselines, cross-validated on exactly the held-out samples the fuzzy model is judged
  on (same folds): a constant power (the training folds' mean) and a linear regression
  on ``(v_v, v_h, v_h^2)`` (with the smoothed error e~_p as a fourth input for
  subsystem 2's targets), fitted by least squares on the other folds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

LINEAR_FEATURES = ("v_v_mps", "v_h_mps", "v_h_sq_m2ps2")
"""Inputs of the linear baseline (and of ``--model linear``): v_v, v_h and v_h^2."""


def error_statistics(errors_w: ArrayLike) -> dict[str, float]:
    """Summary of power errors (measured minus predicted), all in W."""
    e = np.asarray(errors_w, dtype=float)
    q = np.quantile(e, [0.05, 0.5, 0.95]) if e.size else [np.nan] * 3
    return {
        "mean_abs_error_w": float(np.mean(np.abs(e))),
        "max_abs_error_w": float(np.max(np.abs(e))),
        "rmse_w": float(np.sqrt(np.mean(e**2))),
        "bias_w": float(np.mean(e)),
        "residual_std_w": float(np.std(e)),
        "p05_w": float(q[0]),
        "p50_w": float(q[1]),
        "p95_w": float(q[2]),
        "n_samples": int(e.size),
    }


WINDOWS_S: tuple[float, ...] = (1.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0)
"""Averaging windows for :func:`window_error_statistics`."""


def window_error_statistics(
    errors_w: ArrayLike,
    flight_id: ArrayLike,
    sample_period_s: float,
    windows_s: tuple[float, ...] = WINDOWS_S,
) -> dict[str, list[float]]:
    """How large the error of the MEAN power is over windows of a given length.

    The energy of a mission (Eq. (17)) is a sum over its duration, so what matters for it
    is the error of the mean power over that duration, not the per-sample error: noise
    averages out, slow errors (wind, a heavier payload, a colder pack) do not. For each
    window length the residuals of every stretch (maximal run of equal ``flight_id``)
    are cut into consecutive non-overlapping blocks, and the block means give the RMS
    and maximum absolute mean error. Windows longer than every stretch are left out.
    O(N) per window.

    Returns
    -------
    dict
        ``window_s``, ``rms_w``, ``max_abs_w`` and ``n_blocks``, lists of equal length.
    """
    e = np.asarray(errors_w, dtype=float).ravel()
    fid = np.asarray(flight_id).ravel()
    out: dict[str, list[float]] = {"window_s": [], "rms_w": [], "max_abs_w": [], "n_blocks": []}
    if e.size == 0:
        return out
    starts = np.flatnonzero(np.concatenate([[True], fid[1:] != fid[:-1]]))
    lengths = np.diff(np.concatenate([starts, [fid.size]]))
    run = np.repeat(np.arange(starts.size), lengths)
    pos = np.arange(e.size) - starts[run]
    for window in windows_s:
        n = max(1, round(window / sample_period_s))
        complete = pos < (lengths[run] // n) * n  # samples of complete blocks only
        if not complete.any():
            continue
        # block key: blocks of one stretch are numbered after those of earlier stretches
        offset = np.concatenate([[0], np.cumsum(lengths // n)])[:-1]
        key = offset[run[complete]] + pos[complete] // n
        means = np.bincount(key, weights=e[complete]) / n
        m = means[np.bincount(key) > 0]
        out["window_s"].append(float(window))
        out["rms_w"].append(float(np.sqrt(np.mean(m**2))))
        out["max_abs_w"].append(float(np.max(np.abs(m))))
        out["n_blocks"].append(float(m.size))
    return out


def linear_features(v_v_mps: ArrayLike, v_h_mps: ArrayLike) -> FloatArray:
    """``[v_v, v_h, v_h^2]`` per sample, shape (N, 3)."""
    vv = np.asarray(v_v_mps, dtype=float).ravel()
    vh = np.asarray(v_h_mps, dtype=float).ravel()
    return np.column_stack([vv, vh, vh * vh])


@dataclass(frozen=True, eq=False)
class BaselineErrors:
    """Held-out errors of the baselines on the same samples as the model's, in W.

    Attributes
    ----------
    constant_w, linear_w : ndarray, shape (K,)
        Measured minus predicted for each held-out sample, in the model's order.
    linear_coefficients : ndarray, shape (F + 1,)
        The linear fit on all final-fit samples: slopes of the features, then intercept.
    """

    constant_w: FloatArray
    linear_w: FloatArray
    linear_coefficients: FloatArray


def cross_validated_baselines(
    features: ArrayLike,
    y: ArrayLike,
    fold: ArrayLike,
    heldout_index: ArrayLike,
    final_folds: ArrayLike,
) -> BaselineErrors:
    """Constant and linear baselines, fitted without each held-out fold.

    Parameters
    ----------
    features : array_like, shape (N, F)
        Linear-regression inputs (for example :func:`linear_features`).
    y : array_like, shape (N,)
        Measured power.
    fold : array_like of int, shape (N,)
        Fold of each sample; -1 for samples that are only ever trained on.
    heldout_index : array_like of int, shape (K,)
        The held-out samples, in the order the model's errors are reported.
    final_folds : array_like of int
        Folds used for fitting (a held-out fold is fitted on the others of these).
    """
    x = np.asarray(features, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    ys = np.asarray(y, dtype=float).ravel()
    fd = np.asarray(fold).ravel()
    hold = np.asarray(heldout_index, dtype=np.int64).ravel()
    finals = set(int(f) for f in np.asarray(final_folds).ravel())
    xe = np.column_stack([x, np.ones(ys.size)])
    const = np.empty(hold.size)
    lin = np.empty(hold.size)
    hold_fold = fd[hold]
    for k in np.unique(hold_fold):  # at most max_folds folds
        train = np.isin(fd, [f for f in finals if f != k])
        rows = hold[hold_fold == k]
        theta = np.linalg.lstsq(xe[train], ys[train], rcond=None)[0]
        const[hold_fold == k] = ys[rows] - float(np.mean(ys[train]))
        lin[hold_fold == k] = ys[rows] - xe[rows] @ theta
    final = np.isin(fd, list(finals))
    coef = np.linalg.lstsq(xe[final], ys[final], rcond=None)[0]
    return BaselineErrors(constant_w=const, linear_w=lin, linear_coefficients=coef)
