"""Training the cascaded power model, Section 3.2.2, Eqs. (18)-(19).

For each subsystem a PSO over particles ``p = [M', m]`` (Eq. (18)) minimises

    J = w1 * mean|e_p| + w2 * round(M')                                  Eq. (19)

where e_p is the error on HELD-OUT FLIGHTS of the T-S system whose premises are the FCM
clusters for (round(M'), m) and whose consequents are the least-squares fit on the
other flights (:mod:`app.core.power_candidates`; folds from
:func:`app.core.power_samples.flight_folds`: leave one flight out, or whole-flight
folds for many flights, or contiguous blocks for a single flight). Given separate
``validation`` flights, those are the one held-out fold instead. Subsystem 1 maps
``[v_v, v_h]`` to power; subsystem 2 maps ``[v_v, v_h, e~_p]`` to power, with e~_p the
moving average (Eq. (15)) of subsystem 1's held-out error (Eq. (14)): on a new flight
subsystem 1's error is an out-of-sample error, so subsystem 2 is trained on such errors.

Model selection and its evidence (see ``docs/power-model-selection.md``): with the
per-sample cost, every candidate lands within about 1 W of every other (the sample-level
error, 20-25 W on simulated flights, is gusts and manoeuvres no velocity model explains),
so the w2 penalty alone decides: M = 2, and m drifts to its 3.5 bound, where the FCM
centres collapse and the model is a plain linear fit. ERRATA 6 leaves w1, w2 open; the
default ``w2 = 0.05`` W per cluster lets a rule in when it lowers the held-out mean error
by 0.05 W.

Beyond the paper: the e_p lead. Eq. (17) applies subsystem 2 to segments ahead, with the
smoothed error known now; with the default ``e_p_lead_s = 60`` the error of sample
``k - 60 s`` is paired with the power of sample ``k`` (:func:`lead_pairs`), so the weight
of e~_p measures how much of an error persists a minute later (0 is the paper's pairing).

The baselines (:mod:`app.core.power_validation`): a constant power and a linear
regression on ``(v_v, v_h, v_h^2)``, cross-validated on the same held-out samples. The
linear cascade (the same regression, plus e~_p for subsystem 2) is a model the rest of
the pipeline can use as it is (one-rule subsystems); ``TrainingSettings.model`` chooses:
``"fuzzy"``, ``"linear"`` (with e~_p for subsystem 2 only when that lowers its held-out
error), or ``"auto"`` (the lower held-out subsystem-2 error).

Speed: vectorised FCM warm-started by k-means++; a cache of costs per (M, m rounded to
``m_resolution``); candidates evaluated in parallel worker processes, with speculative
positions of the particles that move next (:func:`app.core.pso.pso_minimize`'s
``prefetch``), so that up to ``workers`` candidates are in flight while the result stays
that of the sequential swarm with ``chunk_size``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.power import FuzzySubsystem, PowerModel
from app.core.power_candidates import (
    CandidateEvaluator,
    CandidateFit,
    CandidateProblem,
    FitSettings,
)
from app.core.power_candidates import fit_candidate as _fit_candidate
from app.core.power_samples import (
    PowerSamples,
    effective_lead,
    flight_folds,
    lead_index,
    lead_pairs,
    lead_pairs_flight_id,
    smoothed_error,
    split_train_validation,
    stretch_starts,
)
from app.core.power_validation import (
    LINEAR_FEATURES,
    WINDOWS_S,
    cross_validated_baselines,
    error_statistics,
    linear_features,
    window_error_statistics,
)
from app.core.pso import pso_minimize

__all__ = [
    "WINDOWS_S",
    "CandidateFit",
    "PowerSamples",
    "SubsystemTraining",
    "TrainingSettings",
    "candidate_key",
    "effective_lead",
    "error_statistics",
    "fit_candidate",
    "lead_pairs",
    "lead_pairs_flight_id",
    "smoothed_error",
    "split_train_validation",
    "train_power_model",
    "train_subsystem",
    "window_error_statistics",
]

FloatArray = NDArray[np.float64]

TrainingProgress = Callable[[int, int, int, float, int, float], None]
"""(subsystem 1|2, iteration, n_iterations, best_cost, best_M, best_m) after each iteration."""

MODEL_CHOICES = ("auto", "fuzzy", "linear")
HOLDOUT_CHOICES = ("flights", "end-of-flight")


@dataclass(frozen=True)
class TrainingSettings:
    """Settings of :func:`train_power_model` (paper defaults where the paper has one).

    ``holdout="flights"`` is the held-out-flight cross-validation (at most ``max_folds``
    folds); ``"end-of-flight"`` the split used before it (the last
    ``validation_fraction`` of every stretch), kept for comparison. ``fcm_max_samples``
    caps the samples the FCM clusters are fitted on (the consequents and the cost use
    every sample); ``chunk_samples`` bounds the memory of one fit.
    """

    n_particles: int = 30
    n_iterations: int = 100
    m_bounds: tuple[float, float] = (1.01, 3.5)
    clusters_bounds: tuple[int, int] = (2, 20)
    w1: float = 1.0
    w2: float = 0.05
    maf_window: int = 50
    validation_fraction: float = 0.3
    fcm_tol: float = 1e-4
    fcm_max_iter: int = 200
    m_resolution: float = 0.01
    chunk_size: int = 2
    workers: int = 1
    e_p_lead_s: float = 60.0
    holdout: str = "flights"
    max_folds: int = 8
    model: str = "auto"
    fcm_max_samples: int = 50_000
    chunk_samples: int = 65_536

    def __post_init__(self) -> None:
        if self.model not in MODEL_CHOICES:
            raise ValueError(f"model must be one of {MODEL_CHOICES}, got {self.model!r}")
        if self.holdout not in HOLDOUT_CHOICES:
            raise ValueError(f"holdout must be one of {HOLDOUT_CHOICES}, got {self.holdout!r}")
        if self.max_folds < 2:
            raise ValueError(f"max_folds must be >= 2, got {self.max_folds}")
        if self.workers < 1 or self.chunk_size < 1:
            raise ValueError("workers and chunk_size must be >= 1")

    @property
    def fit(self) -> FitSettings:
        return FitSettings(
            w1=self.w1, w2=self.w2, fcm_tol=self.fcm_tol, fcm_max_iter=self.fcm_max_iter,
            fcm_max_samples=self.fcm_max_samples, chunk_samples=self.chunk_samples,
        )  # fmt: skip


def fit_candidate(
    x_train: FloatArray,
    y_train: FloatArray,
    x_val: FloatArray,
    y_val: FloatArray,
    *,
    n_clusters: int,
    m: float,
    seed: int,
    inputs: tuple[str, ...],
    settings: TrainingSettings,
) -> CandidateFit:
    """One candidate fitted on a training set and scored on a separate validation set."""
    return _fit_candidate(
        _holdout_problem(x_train, y_train, x_val, y_val, seed, inputs, settings), n_clusters, m
    )


def _holdout_problem(
    x_train: ArrayLike,
    y_train: ArrayLike,
    x_val: ArrayLike,
    y_val: ArrayLike,
    seed: int,
    inputs: tuple[str, ...],
    settings: TrainingSettings,
) -> CandidateProblem:
    xt, xv = np.atleast_2d(np.asarray(x_train, float)), np.atleast_2d(np.asarray(x_val, float))
    yt, yv = np.asarray(y_train, float).ravel(), np.asarray(y_val, float).ravel()
    fold = np.concatenate([np.full(yt.size, -1), np.zeros(yv.size, dtype=np.int64)])
    return CandidateProblem(
        x=np.vstack([xt, xv]), y=np.concatenate([yt, yv]), fold=fold, final_folds=(-1,),
        heldout_index=np.arange(yt.size, yt.size + yv.size), inputs=inputs, seed=seed,
        settings=settings.fit,
    )  # fmt: skip


def candidate_key(
    position: ArrayLike, settings: TrainingSettings, max_clusters: int
) -> tuple[int, float]:
    """The candidate ``(M, m)`` a PSO position ``[M', m]`` stands for (Eq. (19)).

    M' is rounded to the nearest integer, halves up (``floor(M' + 0.5)``; ``np.round``
    would round halves to even, 2.5 to 2), and clipped to ``clusters_bounds`` and to
    ``max_clusters``; m is rounded to ``m_resolution`` and clipped to ``m_bounds``.
    """
    p = np.asarray(position, dtype=float)
    lo_c, hi_c = settings.clusters_bounds
    lo_m, hi_m = settings.m_bounds
    n_clusters = int(np.clip(math.floor(float(p[0]) + 0.5), lo_c, min(hi_c, max_clusters)))
    m = round(float(np.round(p[1] / settings.m_resolution)) * settings.m_resolution, 10)
    return n_clusters, float(np.clip(m, lo_m, hi_m))


@dataclass(frozen=True, eq=False)
class SubsystemTraining:
    """The PSO outcome for one subsystem."""

    best: CandidateFit
    n_clusters: int
    m: float
    history: FloatArray
    n_evaluations: int
    n_unique_candidates: int
    max_in_flight: int
    seconds: float


def train_subsystem(
    x_train: FloatArray | CandidateProblem,
    y_train: FloatArray | None = None,
    x_val: FloatArray | None = None,
    y_val: FloatArray | None = None,
    rng: np.random.Generator | None = None,
    *,
    inputs: tuple[str, ...] = ("v_v_mps", "v_h_mps"),
    settings: TrainingSettings,
    progress: Callable[[int, int, float, int, float], None] | None = None,
) -> SubsystemTraining:
    """PSO over ``p = [M', m]`` (Eq. (18)) with cost Eq. (19) for one subsystem.

    Either a :class:`CandidateProblem` (its seed is redrawn from ``rng``), or training
    and validation arrays as before held-out-flight validation.
    """
    if rng is None:
        raise ValueError("train_subsystem needs an rng")
    seed = int(rng.integers(2**62))
    if isinstance(x_train, CandidateProblem):
        p = x_train
        problem = CandidateProblem(
            x=p.x, y=p.y, fold=p.fold, final_folds=p.final_folds,
            heldout_index=p.heldout_index, inputs=p.inputs, seed=seed, settings=p.settings,
        )  # fmt: skip
    else:
        assert y_train is not None and x_val is not None and y_val is not None
        problem = _holdout_problem(x_train, y_train, x_val, y_val, seed, inputs, settings)
    lo_m, hi_m = settings.m_bounds
    lo_c, hi_c = settings.clusters_bounds
    max_clusters = int(np.count_nonzero(np.isin(problem.fold, problem.final_folds)))
    started = time.perf_counter()

    def key_of(position: FloatArray) -> tuple[int, float]:
        return candidate_key(position, settings, max_clusters)

    def on_iteration(it: int, n: int, best_cost: float, best_pos: FloatArray) -> None:
        if progress is not None:
            k = key_of(best_pos)
            progress(it, n, best_cost, k[0], k[1])

    with CandidateEvaluator(problem, settings.workers) as evaluator:

        def batch_cost(positions: FloatArray) -> FloatArray:
            return np.array(evaluator.costs([key_of(q) for q in positions]))

        def prefetch(positions: FloatArray) -> None:
            evaluator.prefetch(key_of(q) for q in positions)

        result = pso_minimize(
            batch_cost,
            [lo_c, lo_m],
            [hi_c, hi_m],
            rng,
            n_particles=settings.n_particles,
            n_iterations=settings.n_iterations,
            chunk_size=settings.chunk_size,
            progress=on_iteration,
            prefetch=prefetch if evaluator.parallel else None,
            lookahead=settings.chunk_size + settings.workers,
        )
        n_unique = len(evaluator.cache)
        in_flight = evaluator.max_in_flight
    n_clusters, m = key_of(result.best_position)
    best = _fit_candidate(problem, n_clusters, m)
    return SubsystemTraining(
        best=best,
        n_clusters=n_clusters,
        m=m,
        history=result.history,
        n_evaluations=result.n_evaluations,
        n_unique_candidates=n_unique,
        max_in_flight=in_flight,
        seconds=time.perf_counter() - started,
    )


def _join(train: PowerSamples, val: PowerSamples) -> PowerSamples:
    """Training then validation samples, with ids that cannot merge across the seam."""
    fo = int(train.flight_id.max()) + 1 - int(val.flight_id.min()) if len(val) else 0
    lo = int(train.log_id.max()) + 1 - int(val.log_id.min()) if len(val) else 0
    return PowerSamples(
        v_v_mps=np.concatenate([train.v_v_mps, val.v_v_mps]),
        v_h_mps=np.concatenate([train.v_h_mps, val.v_h_mps]),
        power_w=np.concatenate([train.power_w, val.power_w]),
        flight_id=np.concatenate([train.flight_id, val.flight_id + fo]),
        sample_period_s=train.sample_period_s,
        log_id=np.concatenate([train.log_id, val.log_id + lo]),
    )


def _fold_stretch_cap(samples: PowerSamples, fold: NDArray[np.int64]) -> PowerSamples:
    """The held-out samples as stretches cut at fold changes (for the e_p lead cap)."""
    keep = fold >= 0
    starts = stretch_starts(samples.flight_id)
    run = np.zeros(len(samples), dtype=np.int64)
    run[starts] = 1
    run[1:] |= (fold[1:] != fold[:-1]).astype(np.int64)
    held = samples.select(keep)
    return PowerSamples(
        held.v_v_mps, held.v_h_mps, held.power_w, np.cumsum(run)[keep], held.sample_period_s
    )


def _linear_oof(
    features: FloatArray, y: FloatArray, fold: NDArray[np.int64], final_folds: tuple[int, ...]
) -> tuple[FloatArray, FloatArray]:
    """Out-of-fold predictions for every sample and the final coefficients."""
    every = np.arange(y.size)
    base = cross_validated_baselines(
        features, y, np.where(fold >= 0, fold, -1), every[fold >= 0], final_folds
    )
    xe = np.column_stack([features, np.ones(y.size)])
    pred = xe @ base.linear_coefficients
    pred[fold >= 0] = y[fold >= 0] - base.linear_w
    return pred, base.linear_coefficients


def _linear_subsystem(coef: FloatArray, features: FloatArray, inputs: tuple[str, ...]):
    """A one-rule T-S subsystem: exactly the linear regression (membership 1)."""
    return FuzzySubsystem(
        centers=features.mean(axis=0, keepdims=True), m=2.0,
        consequents=np.asarray(coef, dtype=float)[None, :], inputs=inputs,
    )  # fmt: skip


def implausible_power(model: PowerModel, samples: PowerSamples) -> str | None:
    """Why ``model`` cannot be used, or None: power <= 0 at hover or at the corners of
    the training flights' velocity envelope (with e~_p = 0).

    A regression on v_h^2 fitted to flights that never hover can extrapolate to negative
    power at v_h = 0 (measured: -320 W on the 0-70 s of the real failure log), and a
    negative P_m makes the margin of Eq. (39) meaningless.
    """
    vv = np.array([samples.v_v_mps.min(), 0.0, samples.v_v_mps.max()])
    vh = np.array([0.0, float(np.median(samples.v_h_mps)), samples.v_h_mps.max()])
    gv, gh = (a.ravel() for a in np.meshgrid(vv, vh))
    for name, p in (
        ("subsystem 1", model.power_now_w(gv, gh)),
        ("subsystem 2", model.power_ahead_w(gv, gh, 0.0)),
    ):
        bad = np.flatnonzero(~(p > 0))
        if bad.size:
            k = int(bad[0])
            return (
                f"{name} predicts {p[k]:.0f} W at v_v = {gv[k]:.1f} m/s, v_h = {gh[k]:.1f} m/s "
                "(inside the training envelope or at hover): not a usable power model"
            )
    return None


def train_power_model(
    samples: PowerSamples,
    rng: np.random.Generator,
    *,
    validation: PowerSamples | None = None,
    settings: TrainingSettings | None = None,
    progress: TrainingProgress | None = None,
) -> PowerModel:
    """Train both subsystems (Section 3.2.2) and return the cascaded model.

    Parameters
    ----------
    samples : PowerSamples
        In-flight training samples (ground and idle samples already removed); ``log_id``
        tells which samples are one flight.
    rng : numpy.random.Generator
        Drives the PSO and the FCM seeds: the same state gives the same model.
    validation : PowerSamples, optional
        Separate held-out flights: the one validation fold, never trained on. Without
        them, held-out flights of ``samples`` (``settings.holdout``).
    settings : TrainingSettings, optional
    progress : callable, optional
        ``progress(subsystem, iteration, n_iterations, best_cost, best_M, best_m)``.

    Returns
    -------
    PowerModel
        The fuzzy or the linear cascade (``settings.model``). ``validation`` holds
        subsystem 2's held-out error statistics (subsystem 1's under ``"subsystem1"``)
        and ``"baselines"``: constant, linear and linear-cascade errors on the same
        held-out samples, and the fuzzy model's. ``training`` holds the chosen M and m,
        the PSO cost histories, the hold-out scheme, settings, timings and data sizes.
    """
    s = settings or TrainingSettings()
    started = time.perf_counter()
    if validation is not None:
        data = _join(samples, validation)
        fold = np.concatenate([np.full(len(samples), -1), np.zeros(len(validation))]).astype(
            np.int64
        )
        final_folds: tuple[int, ...] = (-1,)
        holdout = f"separate validation flights ({validation.n_flights})"
    elif s.holdout == "end-of-flight":
        train, val = split_train_validation(samples, s.validation_fraction)
        data = _join(train, val)
        fold = np.concatenate([np.full(len(train), -1), np.zeros(len(val))]).astype(np.int64)
        final_folds = (-1,)
        holdout = f"the last {s.validation_fraction:g} of every stretch"
    else:
        data = samples
        fold, holdout = flight_folds(samples, s.max_folds)
        final_folds = tuple(int(f) for f in np.unique(fold))
    n_final = int(np.count_nonzero(np.isin(fold, final_folds)))
    n_held = int(np.count_nonzero(fold >= 0))
    need = 2 * s.clusters_bounds[1]
    if n_final < need or n_held < 1:
        raise ValueError(
            f"need at least {need} training samples and 1 validation sample, "
            f"got {n_final} and {n_held}"
        )

    def report(subsystem: int) -> Callable[[int, int, float, int, float], None] | None:
        if progress is None:
            return None
        return lambda it, n, cost, mm, m: progress(subsystem, it, n, cost, mm, m)

    held1 = np.flatnonzero(fold >= 0)
    x1 = data.velocities
    p1 = CandidateProblem(
        x=x1, y=data.power_w, fold=fold, final_folds=final_folds, heldout_index=held1,
        inputs=("v_v_mps", "v_h_mps"), seed=0, settings=s.fit,
    )  # fmt: skip
    sub1 = train_subsystem(p1, rng=rng, settings=s, progress=report(1))
    s1 = sub1.best.subsystem
    pred1 = s1.predict(x1)
    pred1[held1] = sub1.best.heldout_predictions_w  # the error a new flight would see
    lead = effective_lead(data, _fold_stretch_cap(data, fold), s.e_p_lead_s)
    e_s = smoothed_error(data, pred1, s.maf_window)
    x2, y2 = lead_pairs(data, e_s, lead)
    now, later = lead_index(data, lead)
    fold2 = fold[later]
    held2 = np.flatnonzero(fold2 >= 0)
    if np.count_nonzero(np.isin(fold2, final_folds)) < need or held2.size < 1:
        raise ValueError(
            f"an e_p lead of {s.e_p_lead_s:g} s leaves {y2.size - held2.size} training and "
            f"{held2.size} validation samples for subsystem 2: flights are too short"
        )
    p2 = CandidateProblem(
        x=x2, y=y2, fold=fold2, final_folds=final_folds, heldout_index=held2,
        inputs=("v_v_mps", "v_h_mps", "e_p_w"), seed=0, settings=s.fit,
    )  # fmt: skip
    sub2 = train_subsystem(p2, rng=rng, settings=s, progress=report(2))

    # --- baselines on the same held-out samples, and the linear cascade
    f1 = linear_features(data.v_v_mps, data.v_h_mps)
    base1 = cross_validated_baselines(f1, data.power_w, fold, held1, final_folds)
    lin1_pred, lin1_coef = _linear_oof(f1, data.power_w, fold, final_folds)
    e_lin = smoothed_error(data, lin1_pred, s.maf_window)
    f2_plain = f1[later]
    base2 = cross_validated_baselines(f2_plain, y2, fold2, held2, final_folds)
    f2 = np.column_stack([f2_plain, e_lin[now]])
    lin2 = cross_validated_baselines(f2, y2, fold2, held2, final_folds)
    fuzzy_mae = float(np.mean(np.abs(sub2.best.validation_errors_w)))
    cascade_mae = float(np.mean(np.abs(lin2.linear_w)))
    plain_mae = float(np.mean(np.abs(base2.linear_w)))
    # the linear model: the regression with e~_p when that helps on held-out flights,
    # else without it (subsystem 2 is then subsystem 1's regression refitted on its targets)
    linear_kind = "linear+e_p" if cascade_mae < plain_mae else "linear"
    linear_mae = min(cascade_mae, plain_mae)
    if s.model == "auto":
        chosen = "fuzzy" if fuzzy_mae <= linear_mae else "linear"
    else:
        chosen = s.model
    beats = fuzzy_mae < linear_mae

    def mae(e: FloatArray) -> float:
        return float(np.mean(np.abs(e)))

    baselines: dict[str, Any] = {
        "holdout": holdout,
        "subsystem1_targets": {
            "n_samples": int(held1.size),
            "fuzzy_w": mae(sub1.best.validation_errors_w),
            "constant_w": mae(base1.constant_w),
            "linear_w": mae(base1.linear_w),
        },
        "subsystem2_targets": {
            "n_samples": int(held2.size),
            "fuzzy_w": fuzzy_mae,
            "constant_w": mae(base2.constant_w),
            "linear_w": mae(base2.linear_w),
            "linear_cascade_w": cascade_mae,
        },
        "linear_model": linear_kind,
        "metric": "mean |measured - predicted| power on held-out samples, W",
        "linear_features": list(LINEAR_FEATURES),
        "fuzzy_beats_linear": bool(beats),
        "model": chosen,
        "model_setting": s.model,
    }

    def build(kind: str) -> tuple[PowerModel, FloatArray, FloatArray]:
        if kind == "fuzzy":
            m1, m2 = s1, sub2.best.subsystem
            e1, e2 = sub1.best.validation_errors_w, sub2.best.validation_errors_w
        elif linear_kind == "linear+e_p":
            m1 = _linear_subsystem(lin1_coef, f1, LINEAR_FEATURES)
            m2 = _linear_subsystem(lin2.linear_coefficients, f2, (*LINEAR_FEATURES, "e_p_w"))
            e1, e2 = base1.linear_w, lin2.linear_w
        else:
            m1 = _linear_subsystem(lin1_coef, f1, LINEAR_FEATURES)
            m2 = _linear_subsystem(base2.linear_coefficients, f2_plain, LINEAR_FEATURES)
            e1, e2 = base1.linear_w, base2.linear_w
        pm = PowerModel(m1, m2, maf_window=s.maf_window, sample_period_s=data.sample_period_s)
        return pm, e1, e2

    candidate, err1, err2 = build(chosen)
    problem = implausible_power(candidate, data)
    other = "linear" if chosen == "fuzzy" else "fuzzy"
    refused: dict[str, str] = {}
    if problem is not None:
        refused[chosen] = problem
        alt, alt_e1, alt_e2 = build(other)
        alt_problem = implausible_power(alt, data)
        if s.model != "auto" or alt_problem is not None:
            raise ValueError(f"the {chosen} model is refused: {problem}")
        chosen, candidate, err1, err2 = other, alt, alt_e1, alt_e2
    baselines["model"] = chosen
    baselines["refused"] = refused
    baselines["selection"] = selection_margin(
        {"fuzzy": fuzzy_mae, "linear": linear_mae, "constant": mae(base2.constant_w)},
        chosen=chosen,
        selectable=("fuzzy", "linear"),
    )
    sub1_model, sub2_model = candidate.subsystem1, candidate.subsystem2

    fid2 = data.flight_id[later][held2]
    validation_stats: dict[str, Any] = dict(error_statistics(err2))
    validation_stats["window_mean_error"] = window_error_statistics(
        err2, fid2, data.sample_period_s
    )
    validation_stats["subsystem1"] = error_statistics(err1)
    validation_stats["baselines"] = baselines

    def describe(t: SubsystemTraining) -> dict[str, Any]:
        return {
            "clusters": t.n_clusters,
            "fcm_exponent_m": t.m,
            "cost": t.best.cost,
            "cost_history": t.history.tolist(),
            "condition_number": t.best.condition_number,
            "fcm_iterations": t.best.fcm_iterations,
            "n_evaluations": t.n_evaluations,
            "n_unique_candidates": t.n_unique_candidates,
            "max_candidates_in_flight": t.max_in_flight,
            "seconds": t.seconds,
        }

    return PowerModel(
        subsystem1=sub1_model,
        subsystem2=sub2_model,
        maf_window=s.maf_window,
        sample_period_s=data.sample_period_s,
        validation=validation_stats,
        training={
            "settings": asdict(s),
            "model": chosen,
            "holdout": holdout,
            "subsystem1": describe(sub1),
            "subsystem2": describe(sub2),
            "baselines": baselines,
            "e_p_lead_s_used": lead * data.sample_period_s,
            "n_train_samples": n_final,
            "n_validation_samples": n_held,
            "n_flights": data.n_flights,
            "seconds": time.perf_counter() - started,
        },
    )


def selection_margin(
    held_out_w: dict[str, float], *, chosen: str, selectable: tuple[str, ...]
) -> dict[str, Any]:
    """By how much the written model won: every candidate's held-out error and the margins.

    ``held_out_w``: mean |measured - predicted| power on the same held-out samples (W) per
    candidate (subsystem 2's targets: what a new flight shows). ``selectable``: the ones
    ``--model`` can write (the constant is a reference, not a power model one would fly).
    The margin is the runner-up's error less the chosen one's, in W and relative to the
    runner-up; it is negative when the chosen model is not the best (``--model`` forced it,
    or the best was refused as implausible).
    """
    others = {k: v for k, v in held_out_w.items() if k in selectable and k != chosen}
    out: dict[str, Any] = {
        "metric": "mean |measured - predicted| power on held-out samples, W (subsystem 2)",
        "held_out_w": dict(held_out_w),
        "chosen": chosen,
        "chosen_w": held_out_w[chosen],
        "ranking": sorted(held_out_w, key=lambda k: held_out_w[k]),
    }
    if others:
        runner = min(others, key=lambda k: others[k])
        margin = others[runner] - held_out_w[chosen]
        out.update(
            runner_up=runner,
            runner_up_w=others[runner],
            margin_w=margin,
            margin_rel=margin / others[runner] if others[runner] > 0 else 0.0,
        )
    return out
