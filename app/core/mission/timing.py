"""Mission time corrected in flight: the legs flown against the legs predicted.

Before take-off the time of each mission item comes from the velocity profile
(:mod:`app.core.mission.profile`, Eq. (17)'s ``T_i``). In flight, every completed item
says how long this vehicle really took. :class:`MissionTiming` keeps a ratio of flown to
predicted **moving** time (holds are flown as planned, so they are not evidence and are
never scaled) and scales the moving segments still ahead by it, so E^_R (Eq. (17)) of the
rest of the mission uses the corrected ``T_i``.

**Estimate.** With ``F`` the moving seconds flown and ``P`` the seconds predicted for the
same completed items, ``r = (tau_0 + F) / (tau_0 + P)``: a ratio estimate with a prior of
``tau_0`` seconds of flight at ratio 1. It is the posterior mean of a normal prior on
``r`` (mean 1, standard deviation ``sigma_p``) updated by evidence whose variance falls
as ``s^2 / P`` (leg-to-leg scatter averages out over the legs flown), for which the
weights come out as ``P / (P + tau_0)`` with ``tau_0 = s^2 / sigma_p^2``. So:

* ``s^2`` (``LEG_NOISE_S2``, 0.5 s): the per-leg relative time error of a fitted model on
  the project's two navigators was 18 % RMS over legs of ~15 s (``fit-flight``'s
  ``leg_time_rel_std``), ``0.18^2 x 15 s = 0.49 s``. That was before ``fit-flight`` tuned
  its model on the items' times (now ~6 % per item); the value is kept: a smaller ``s^2``
  follows the first legs more, and with a tuned model the correction already barely
  moves the population bench (docs/population-bench.md).
* ``sigma_p``: how wrong the prediction may be before take-off. Without a flight model,
  ``DEFAULT_PRIOR_SIGMA`` = 0.15: the PX4-like profile was 12 % short on an unseen
  ArduCopter (issue 9) and 3-18 % short on the project's ArduPilot-like navigator. With
  one, its own ``time_error_rel`` (2-8 % on held-out flights).
* Hence ``tau_0`` = 22 s without a flight model (one or two legs move the ratio most of
  the way), and ~125-1250 s with one (held within [10, 600] s), so a fitted vehicle's
  prediction is trusted until several minutes of flight disagree with it.

**Memory.** The pace is not constant along a mission (a fast stretch loses more at its
corners than a slow one), so evidence fades: each completed item multiplies ``F`` and ``P``
by ``exp(-P_item / memory_s)`` before adding its own, ``memory_s`` = 120 s of predicted
flight by default (about the last two minutes count). The prior does not fade, so the
ratio never rests on less than ``tau_0`` of pseudo-evidence plus ~``memory_s`` of flight.

Item sequence: ``observe(time_s, item_index)`` with the item the autopilot is flying to
(``MissionItem.source_index``: ``mission_seq + seq_offset``). Moving forward from item a
to b completes items a..b-1 in the time since a became current. The first item seen
started at an unknown time (a monitor that connects mid-flight) and is not evidence,
unless :meth:`MissionTiming.begin` says it starts now (a replay from take-off); moving
backward (a repeated DO_JUMP pass, a restarted mission) starts timing again likewise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

LEG_NOISE_S2 = 0.5
"""``s^2``: per-leg relative time error squared times the typical leg time, s."""
DEFAULT_PRIOR_SIGMA = 0.15
"""Relative error of the mission time predicted without a flight model."""
PRIOR_STRENGTH_RANGE_S = (10.0, 600.0)
DEFAULT_MEMORY_S = 120.0
"""Predicted seconds over which old evidence fades by 1/e (module notes)."""


def prior_strength_s(prior_sigma: float, *, leg_noise_s2: float = LEG_NOISE_S2) -> float:
    """``tau_0 = s^2 / sigma_p^2`` in seconds of flight (module notes), held in range."""
    if not prior_sigma > 0:
        return PRIOR_STRENGTH_RANGE_S[1]
    return float(np.clip(leg_noise_s2 / prior_sigma**2, *PRIOR_STRENGTH_RANGE_S))


@dataclass(frozen=True)
class TimingState:
    """The correction now: ``ratio`` (flown / predicted moving time, shrunk to 1),
    ``flown_s`` and ``predicted_s`` (moving seconds of the completed items),
    ``prior_strength_s`` (tau_0) and ``ratio_std`` (posterior standard deviation)."""

    ratio: float
    flown_s: float
    predicted_s: float
    prior_strength_s: float
    ratio_std: float


class MissionTiming:
    """Bayesian ratio of flown to predicted moving time over the completed mission items.

    Parameters
    ----------
    item_index : array of int, shape (S,)
        The item each predicted segment flies to (``VelocityProfile.item_index``).
    duration_s : array, shape (S,)
        Predicted segment durations ``T_i``.
    moving : array of bool, shape (S,)
        False for hold (hover) segments, which are flown as planned.
    prior_strength_s : float
        ``tau_0``, seconds of flight the prior weighs (:func:`prior_strength_s`).
    prior_sigma : float
        ``sigma_p``, for :attr:`TimingState.ratio_std`.
    memory_s : float
        Evidence fades as ``exp(-P_new / memory_s)`` each time ``P_new`` predicted seconds
        are added (``inf``: never).
    """

    def __init__(
        self,
        item_index: ArrayLike,
        duration_s: ArrayLike,
        moving: ArrayLike,
        *,
        prior_strength_s: float,
        prior_sigma: float = DEFAULT_PRIOR_SIGMA,
        memory_s: float = DEFAULT_MEMORY_S,
    ) -> None:
        items = np.asarray(item_index, dtype=np.int64).ravel()
        t = np.asarray(duration_s, dtype=float).ravel()
        mov = np.asarray(moving, dtype=bool).ravel()
        if not (items.shape == t.shape == mov.shape):
            raise ValueError("mission timing: item_index, duration_s and moving differ in shape")
        if not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError("mission timing: durations must be finite and >= 0")
        if not prior_strength_s > 0:
            raise ValueError("mission timing: prior_strength_s must be positive")
        self._items = np.unique(items)
        pos = np.searchsorted(self._items, items)
        self._moving_s = np.bincount(pos, weights=np.where(mov, t, 0.0), minlength=self._items.size)
        self._hold_s = np.bincount(pos, weights=np.where(mov, 0.0, t), minlength=self._items.size)
        if not memory_s > 0:
            raise ValueError("mission timing: memory_s must be positive (inf: no forgetting)")
        self.memory_s = float(memory_s)
        self.prior_strength_s = float(prior_strength_s)
        self.prior_sigma = float(prior_sigma)
        self.flown_s = 0.0
        self.predicted_s = 0.0
        self._current: int | None = None
        self._since_s = 0.0
        self._since_known = False

    @classmethod
    def for_profile(
        cls,
        item_index: ArrayLike,
        v_v_mps: ArrayLike,
        v_h_mps: ArrayLike,
        duration_s: ArrayLike,
        *,
        flight_model_error_rel: float | None = None,
    ) -> MissionTiming:
        """From a mission's velocity profile; the prior from the vehicle's flight model
        (its ``time_error_rel``) or, without one (None), :data:`DEFAULT_PRIOR_SIGMA`."""
        sigma = DEFAULT_PRIOR_SIGMA if flight_model_error_rel is None else flight_model_error_rel
        moving = (np.asarray(v_v_mps, dtype=float) != 0) | (np.asarray(v_h_mps, dtype=float) != 0)
        return cls(
            item_index,
            duration_s,
            moving,
            prior_strength_s=prior_strength_s(sigma),
            prior_sigma=sigma,
        )

    def begin(self, time_s: float, item_index: int) -> None:
        """``item_index`` starts now (take-off): its whole time will count as evidence."""
        self._current, self._since_s, self._since_known = int(item_index), float(time_s), True

    def observe(self, time_s: float, item_index: int) -> None:
        """The autopilot is flying to ``item_index`` at ``time_s`` (module notes).

        The first item seen (unless :meth:`begin` declared its start) and the item after a
        backward jump started at an unknown time: they are not evidence.
        """
        item = int(item_index)
        if self._current is None or item < self._current:
            self._current, self._since_s, self._since_known = item, float(time_s), False
            return
        if item == self._current:
            return
        if not self._since_known:
            self._current, self._since_s, self._since_known = item, float(time_s), True
            return
        done = (self._items >= self._current) & (self._items < item)
        predicted = float(np.sum(self._moving_s[done]))
        if predicted > 0:
            flown = float(time_s) - self._since_s - float(np.sum(self._hold_s[done]))
            # Older items count less: the pace changes along a mission (speeds, corners).
            keep = float(np.exp(-predicted / self.memory_s)) if np.isfinite(self.memory_s) else 1.0
            self.flown_s = keep * self.flown_s + max(flown, 0.0)
            self.predicted_s = keep * self.predicted_s + predicted
        self._current, self._since_s = item, float(time_s)

    @property
    def ratio(self) -> float:
        tau = self.prior_strength_s
        return (tau + self.flown_s) / (tau + self.predicted_s)

    def state(self) -> TimingState:
        tau = self.prior_strength_s
        return TimingState(
            ratio=self.ratio,
            flown_s=self.flown_s,
            predicted_s=self.predicted_s,
            prior_strength_s=tau,
            ratio_std=self.prior_sigma * float(np.sqrt(tau / (tau + self.predicted_s))),
        )

    def scale(self, v_v_mps: ArrayLike, v_h_mps: ArrayLike, duration_s: ArrayLike) -> FloatArray:
        """Durations ahead with the moving ones (any velocity non-zero) times the ratio."""
        t = np.asarray(duration_s, dtype=float)
        moving = (np.asarray(v_v_mps, dtype=float) != 0) | (np.asarray(v_h_mps, dtype=float) != 0)
        return np.asarray(np.where(moving, t * self.ratio, t))
