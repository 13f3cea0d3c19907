"""Training samples of the power model and how they are paired and held out.

* :class:`PowerSamples`: in-flight samples (velocities, measured power), grouped in
  *stretches* (``flight_id``: contiguous runs at one sample period, which the moving
  average of Eq. (15) never crosses) and in *flights* (``log_id``: one flight log; the
  unit that model selection holds out).
* :func:`flight_folds`: which samples each fold of the held-out-flight cross-validation
  leaves out (whole flights, never a random split: neighbouring samples are strongly
  correlated, and the same flight shares its wind and payload, so a random or
  end-of-flight split measures interpolation within a flight, not a new flight).
* :func:`smoothed_error` (Eqs. (14)-(15)) and :func:`lead_pairs` (subsystem 2's inputs,
  Eq. (16), with the e_p lead of :mod:`app.core.power_training`).

Everything here is O(N): stretches are handled with run boundaries and cumulative sums,
not with a loop over flights that scans all samples each time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class PowerSamples:
    """In-flight samples to train or validate on.

    Attributes
    ----------
    v_v_mps : ndarray, shape (N,)
        Vertical velocity, NED (positive down).
    v_h_mps : ndarray, shape (N,)
        Horizontal speed, >= 0.
    power_w : ndarray, shape (N,)
        Measured electrical power V_b I_b.
    flight_id : ndarray of int, shape (N,)
        A maximal run of equal ids is one contiguous stretch of flight at a uniform
        ``sample_period_s``; the moving average of Eq. (15) never crosses stretches.
    sample_period_s : float
    log_id : ndarray of int, shape (N,), optional
        The flight (log) each sample comes from; held-out-flight validation leaves out
        whole flights. Defaults to ``flight_id`` (every stretch its own flight).
    """

    v_v_mps: FloatArray
    v_h_mps: FloatArray
    power_w: FloatArray
    flight_id: IntArray
    sample_period_s: float = 0.1
    log_id: IntArray = field(default=None)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        for name in ("v_v_mps", "v_h_mps", "power_w"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).ravel())
        object.__setattr__(self, "flight_id", np.asarray(self.flight_id, dtype=np.int64).ravel())
        if self.log_id is None:
            object.__setattr__(self, "log_id", self.flight_id)
        else:
            object.__setattr__(self, "log_id", np.asarray(self.log_id, dtype=np.int64).ravel())
        n = self.power_w.size
        for name in ("v_v_mps", "v_h_mps", "flight_id", "log_id"):
            if getattr(self, name).size != n:
                raise ValueError(f"{name} has {getattr(self, name).size} samples, power_w {n}")
        for name in ("v_v_mps", "v_h_mps", "power_w"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} contains NaN or infinite values")
        if np.any(self.v_h_mps < 0):
            raise ValueError("v_h_mps is a speed and must be >= 0")
        if not self.sample_period_s > 0:
            raise ValueError("sample_period_s must be positive")

    def __len__(self) -> int:
        return int(self.power_w.size)

    def select(self, mask: ArrayLike) -> PowerSamples:
        keep = np.asarray(mask)
        return PowerSamples(
            v_v_mps=self.v_v_mps[keep],
            v_h_mps=self.v_h_mps[keep],
            power_w=self.power_w[keep],
            flight_id=self.flight_id[keep],
            sample_period_s=self.sample_period_s,
            log_id=self.log_id[keep],
        )

    @property
    def velocities(self) -> FloatArray:
        """``[v_v, v_h]`` per sample, shape (N, 2)."""
        return np.column_stack([self.v_v_mps, self.v_h_mps])

    @property
    def n_flights(self) -> int:
        return int(np.unique(self.log_id).size)


def stretch_starts(flight_id: ArrayLike) -> IntArray:
    """Index of the first sample of every stretch (maximal run of equal ids), shape (S,)."""
    fid = np.asarray(flight_id).ravel()
    if fid.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.concatenate([[True], fid[1:] != fid[:-1]])).astype(np.int64)


def _run_index(flight_id: ArrayLike) -> tuple[IntArray, IntArray, IntArray]:
    """Per sample: its stretch number, the stretch's first index and its length."""
    fid = np.asarray(flight_id).ravel()
    starts = stretch_starts(fid)
    lengths = np.diff(np.concatenate([starts, [fid.size]]))
    run = np.repeat(np.arange(starts.size), lengths)
    return run, starts[run], lengths[run]


def split_train_validation(
    samples: PowerSamples, fraction: float
) -> tuple[PowerSamples, PowerSamples]:
    """The last ``fraction`` of every stretch is validation data, the rest training.

    Contiguous blocks, not random samples. Kept for comparison with the end-of-flight
    split the project used before held-out flights (:func:`flight_folds`).
    """
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"validation fraction must be in (0, 1), got {fraction}")
    _, first, length = _run_index(samples.flight_id)
    pos = np.arange(len(samples)) - first
    n_val = np.round(fraction * length).astype(np.int64)  # as Python's round(), per stretch
    is_val = pos >= length - n_val
    return samples.select(~is_val), samples.select(is_val)


def flight_folds(
    samples: PowerSamples, max_folds: int, *, min_folds: int = 4
) -> tuple[IntArray, str]:
    """Fold number of every sample for held-out-flight cross-validation.

    * With ``2 <= F <= max_folds`` flights (``log_id``): leave one flight out, F folds.
    * With more flights: ``max_folds`` folds, each holding out whole flights (flight
      ``k`` of the sorted ids goes to fold ``k mod max_folds``), so the cost does not
      grow with the fleet's size.
    * With one flight only there is no other flight to hold out: the flight is cut
      into ``min_folds`` contiguous blocks (blocked cross-validation), and the
      description says so.

    Returns
    -------
    fold : ndarray of int, shape (N,)
        0 .. K-1.
    description : str
    """
    if max_folds < 2:
        raise ValueError(f"max_folds must be >= 2, got {max_folds}")
    ids, inverse = np.unique(samples.log_id, return_inverse=True)
    if ids.size >= 2:
        k = min(ids.size, max_folds)
        fold = (inverse % k).astype(np.int64)
        if k == ids.size:
            return fold, f"leave one flight out ({k} flights)"
        return fold, f"{k} folds of whole flights ({ids.size} flights)"
    n = len(samples)
    k = max(2, min(min_folds, n))
    fold = np.minimum(np.arange(n) * k // max(n, 1), k - 1).astype(np.int64)
    return fold, (
        f"one flight only: {k} contiguous blocks of it held out in turn "
        "(give several flights for a held-out-flight validation)"
    )


def moving_average_stretches(e_p_w: ArrayLike, flight_id: ArrayLike, window: int) -> FloatArray:
    """Trailing moving average of Eq. (15) restarted at every stretch, shape (N,).

    Within a stretch it equals :func:`app.core.power.moving_average` (the mean over the
    samples available so far for the first ``window - 1`` samples).
    """
    if window < 1:
        raise ValueError(f"moving-average window must be >= 1, got {window}")
    e = np.asarray(e_p_w, dtype=float).ravel()
    _, first, _ = _run_index(flight_id)
    c = np.concatenate([[0.0], np.cumsum(e)])
    k = np.arange(1, e.size + 1)
    lo = np.maximum(k - window, first)
    return (c[k] - c[lo]) / (k - lo)


def smoothed_error(samples: PowerSamples, predicted_w: FloatArray, window: int) -> FloatArray:
    """e~_p: Eq. (14) ``e_p = P - P_hat`` smoothed by Eq. (15) within each stretch."""
    return moving_average_stretches(samples.power_w - predicted_w, samples.flight_id, window)


def lead_index(samples: PowerSamples, lead: int) -> tuple[IntArray, IntArray]:
    """Index pairs (now, later) ``lead`` samples apart within each stretch, in order."""
    if lead < 0:
        raise ValueError(f"lead must be >= 0, got {lead}")
    _, first, _ = _run_index(samples.flight_id)
    pos = np.arange(len(samples)) - first
    later = np.flatnonzero(pos >= lead).astype(np.int64)
    return later - lead, later


def effective_lead(train: PowerSamples, val: PowerSamples, lead_s: float) -> int:
    """The e_p lead in samples: ``lead_s``, capped at half the longest held-out stretch.

    Short logs (a 70 s test flight cut into blocks holds out about 15 s) cannot supply
    pairs a minute apart; the cap keeps such training possible, and the lead actually
    used is recorded in the model's training metadata.
    """
    if not (lead_s >= 0) or not math.isfinite(lead_s):
        raise ValueError(f"the e_p lead must be a finite number of seconds >= 0, got {lead_s}")
    starts = stretch_starts(val.flight_id)
    lengths = np.diff(np.concatenate([starts, [len(val)]]))
    longest = int(lengths.max()) if lengths.size else 0
    return int(min(round(lead_s / train.sample_period_s), longest // 2))


def lead_pairs(
    samples: PowerSamples, e_p_smoothed_w: FloatArray, lead: int
) -> tuple[FloatArray, FloatArray]:
    """Subsystem 2's training inputs ``[v_v, v_h, e~_p]`` and targets, Eq. (16).

    With ``lead = 0`` (the paper) the smoothed error and the power are taken at the same
    instant. Subsystem 2 is used to predict the power of segments AHEAD (Eq. (17)), from
    the error known now; with ``lead > 0`` it is trained that way: the velocities and
    power of sample ``k`` are paired with the smoothed error of sample ``k - lead`` of the
    same stretch.

    Returns
    -------
    x : ndarray, shape (K, 3)
    y : ndarray, shape (K,)
    """
    now, later = lead_index(samples, lead)
    x = np.column_stack(
        [samples.v_v_mps[later], samples.v_h_mps[later], np.asarray(e_p_smoothed_w)[now]]
    )
    return x, samples.power_w[later]


def lead_pairs_flight_id(samples: PowerSamples, lead: int) -> IntArray:
    """Stretch ids of the pairs of :func:`lead_pairs`, in the same order."""
    return samples.flight_id[lead_index(samples, lead)[1]]
