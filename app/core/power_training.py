"""Training the cascaded power model, Section 3.2.2, Eqs. (18)-(19).

For each subsystem a PSO over particles ``p = [M', m]`` (Eq. (18)) minimises

    J = w1 * mean|e_p| + w2 * round(M')                                  Eq. (19)

where e_p is the validation error of the T-S system whose premises are the FCM clusters
for (round(M'), m) and whose consequents are the least-squares fit on the training set.
Subsystem 1 maps ``[v_v, v_h]`` to power; subsystem 2 maps ``[v_v, v_h, e~_p]`` to power,
with e~_p the moving average (Eq. (15)) of subsystem 1's error (Eq. (14)).

ERRATA 6: the paper gives no w1, w2. The defaults, w1 = 1 per W and w2 = 0.5 W per
cluster, make an extra rule worth it only when it lowers the mean validation error by
at least 0.5 W.

Beyond the paper: subsystem 2 is trained for the way it is used. Eq. (17) applies it to
segments ahead, with the smoothed error known now; trained on pairs taken at the same
instant (the paper, ``e_p_lead_s = 0``), the weight of e~_p measures how well the error
explains itself (0.7-0.95) and every braking or gust transient is then carried over the
whole rest of the mission. With the default ``e_p_lead_s = 60`` the error of sample
``k - 60 s`` is paired with the power of sample ``k`` (:func:`lead_pairs`), so the weight
measures how much of an error persists a minute later. Measured with
``bench/bench_sim_validation.py``-style runs (8 simulated training flights, 42-waypoint
validation flights, 12 x 20 PSO; max |E_R - E^_R| / P_m in s over validation seeds 2, 3, 4):
paper's pairing 39.5 / 54.5 / 36.8 s, lead 60 s 5.4 / 18.8 / 11.6 s; with a rotor losing
10 % efficiency at 90 s: 40.9 / 61.0 / 41.5 s against 11.8 / 25.0 / 18.9 s; a 30 s
moving-average window without the lead gave 10.8 / 26.6 / 18.1 s.

What makes training take minutes instead of hours (measured in ``bench/bench_pso.py``):

* the vectorised FCM of :mod:`app.core.fcm`, warm-started by k-means++ seeding and
  stopped on the largest membership change (a criterion that does not grow with N);
* a cache of costs per (round(M'), m rounded to ``m_resolution``): the constricted swarm
  contracts, and late iterations mostly revisit evaluated candidates;
* evaluation of a chunk of particles in parallel worker processes (``workers``);
  results do not depend on the number of workers, because every candidate's FCM
  seed is derived from (seed, subsystem, M, m), not from evaluation order.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.fcm import FcmResult, fcm, kmeanspp_centers
from app.core.fuzzy import ConsequentFit, fit_consequents
from app.core.power import FuzzySubsystem, PowerModel, moving_average
from app.core.pso import pso_minimize

FloatArray = NDArray[np.float64]

TrainingProgress = Callable[[int, int, int, float, int, float], None]
"""(subsystem 1|2, iteration, n_iterations, best_cost, best_M, best_m) after each iteration."""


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
        Samples with the same id are one contiguous stretch of flight at a uniform
        ``sample_period_s``; the moving average of Eq. (15) never crosses stretches.
    sample_period_s : float
    """

    v_v_mps: FloatArray
    v_h_mps: FloatArray
    power_w: FloatArray
    flight_id: NDArray[np.int64]
    sample_period_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("v_v_mps", "v_h_mps", "power_w"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).ravel())
        object.__setattr__(self, "flight_id", np.asarray(self.flight_id, dtype=np.int64).ravel())
        n = self.power_w.size
        for name in ("v_v_mps", "v_h_mps", "flight_id"):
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
        )

    @property
    def velocities(self) -> FloatArray:
        """``[v_v, v_h]`` per sample, shape (N, 2)."""
        return np.column_stack([self.v_v_mps, self.v_h_mps])


def split_train_validation(
    samples: PowerSamples, fraction: float
) -> tuple[PowerSamples, PowerSamples]:
    """The last ``fraction`` of every flight is validation data, the rest training.

    Contiguous blocks, not random samples: neighbouring samples are strongly correlated,
    and a random split would measure interpolation, not prediction.
    """
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"validation fraction must be in (0, 1), got {fraction}")
    is_val = np.zeros(len(samples), dtype=bool)
    for fid in np.unique(samples.flight_id):
        idx = np.flatnonzero(samples.flight_id == fid)
        n_val = round(fraction * idx.size)
        if n_val:
            is_val[idx[-n_val:]] = True
    return samples.select(~is_val), samples.select(is_val)


def smoothed_error(samples: PowerSamples, predicted_w: FloatArray, window: int) -> FloatArray:
    """e~_p: Eq. (14) ``e_p = P - P_hat`` smoothed by Eq. (15) within each flight."""
    e_p = samples.power_w - predicted_w
    out = np.empty_like(e_p)
    for fid in np.unique(samples.flight_id):  # a handful of flights, not samples
        idx = samples.flight_id == fid
        out[idx] = moving_average(e_p[idx], window)
    return out


def _lead_index(samples: PowerSamples, lead: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index pairs (now, later) ``lead`` samples apart within each flight."""
    now, later = [], []
    for fid in np.unique(samples.flight_id):
        idx = np.flatnonzero(samples.flight_id == fid)
        if idx.size > lead:
            now.append(idx[: idx.size - lead])
            later.append(idx[lead:])
    if not now:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    return np.concatenate(now), np.concatenate(later)


def effective_lead(train: PowerSamples, val: PowerSamples, lead_s: float) -> int:
    """The e_p lead in samples: ``lead_s``, capped at half the longest validation stretch.

    Short logs (a 70 s test flight holds out about 20 s) cannot supply pairs a minute
    apart; the cap keeps such training possible, and the lead actually used is recorded
    in the model's training metadata.
    """
    if not (lead_s >= 0) or not math.isfinite(lead_s):
        raise ValueError(f"the e_p lead must be a finite number of seconds >= 0, got {lead_s}")
    longest = max(
        (int(np.count_nonzero(val.flight_id == f)) for f in np.unique(val.flight_id)), default=0
    )
    return int(min(round(lead_s / train.sample_period_s), longest // 2))


def lead_pairs(
    samples: PowerSamples, e_p_smoothed_w: FloatArray, lead: int
) -> tuple[FloatArray, FloatArray]:
    """Subsystem 2's training inputs ``[v_v, v_h, e~_p]`` and targets, Eq. (16).

    With ``lead = 0`` (the paper) the smoothed error and the power are taken at the same
    instant. Subsystem 2 is used to predict the power of segments AHEAD (Eq. (17)), from
    the error known now; with ``lead > 0`` it is trained that way: the velocities and
    power of sample ``k`` are paired with the smoothed error of sample ``k - lead`` of the
    same flight. The fitted weight of ``e~_p`` then measures how much of today's error
    persists ``lead`` samples later, instead of how well the error explains itself.

    Returns
    -------
    x : ndarray, shape (K, 3)
    y : ndarray, shape (K,)
    """
    now, later = _lead_index(samples, lead)
    x = np.column_stack([samples.velocities[later], e_p_smoothed_w[now]])
    return x, samples.power_w[later]


def lead_pairs_flight_id(samples: PowerSamples, lead: int) -> NDArray[np.int64]:
    """Flight ids of the pairs of :func:`lead_pairs`, in the same order."""
    return samples.flight_id[_lead_index(samples, lead)[1]]


@dataclass(frozen=True)
class TrainingSettings:
    """Settings of :func:`train_power_model` (paper defaults where the paper has one)."""

    n_particles: int = 30
    n_iterations: int = 100
    m_bounds: tuple[float, float] = (1.01, 3.5)
    clusters_bounds: tuple[int, int] = (2, 20)
    w1: float = 1.0
    w2: float = 0.5
    maf_window: int = 50
    validation_fraction: float = 0.3
    fcm_tol: float = 1e-4
    fcm_max_iter: int = 200
    m_resolution: float = 0.01
    chunk_size: int = 2
    workers: int = 1
    e_p_lead_s: float = 60.0


@dataclass(frozen=True, eq=False)
class CandidateFit:
    """One (M, m) candidate fitted on training data and scored on validation data."""

    subsystem: FuzzySubsystem
    fcm: FcmResult
    consequents: ConsequentFit
    validation_errors_w: FloatArray
    cost: float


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
    """FCM premises (Eqs. (4)-(5)), LSQ consequents (Eqs. (6)-(9)), cost Eq. (19)."""
    rng = np.random.default_rng([seed, n_clusters, round(m * 1e6)])
    clusters = fcm(
        x_train,
        n_clusters,
        m,
        rng,
        max_iter=settings.fcm_max_iter,
        tol=settings.fcm_tol,
        init_centers=kmeanspp_centers(x_train, n_clusters, rng),
    )
    lsq = fit_consequents(x_train, clusters.memberships, y_train)
    subsystem = FuzzySubsystem(
        centers=clusters.centers, m=m, consequents=lsq.consequents, inputs=inputs
    )
    errors = y_val - subsystem.predict(x_val)  # Eq. (14) on the validation set
    cost = settings.w1 * float(np.mean(np.abs(errors))) + settings.w2 * n_clusters  # Eq. (19)
    return CandidateFit(
        subsystem=subsystem,
        fcm=clusters,
        consequents=lsq,
        validation_errors_w=errors,
        cost=cost,
    )


# Worker-process state: set once per process by _init_worker, so that the data are sent
# to each worker once, not with every candidate.
_WORKER: dict[str, Any] = {}


def _init_worker(data: dict[str, Any]) -> None:
    _WORKER.clear()
    _WORKER.update(data)


def _worker_cost(key: tuple[int, float]) -> float:
    d = _WORKER
    return fit_candidate(
        d["x_train"],
        d["y_train"],
        d["x_val"],
        d["y_val"],
        n_clusters=key[0],
        m=key[1],
        seed=d["seed"],
        inputs=d["inputs"],
        settings=d["settings"],
    ).cost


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
    window length the validation residuals of every flight are cut into consecutive
    non-overlapping blocks, and the block means give the RMS and maximum absolute mean
    error. Windows longer than every validation flight are left out.

    Returns
    -------
    dict
        ``window_s``, ``rms_w``, ``max_abs_w`` and ``n_blocks``, lists of equal length.
    """
    e = np.asarray(errors_w, dtype=float).ravel()
    fid = np.asarray(flight_id).ravel()
    out: dict[str, list[float]] = {"window_s": [], "rms_w": [], "max_abs_w": [], "n_blocks": []}
    flights = [e[fid == f] for f in np.unique(fid)]
    for window in windows_s:
        n = max(1, round(window / sample_period_s))
        means = [f[: (f.size // n) * n].reshape(-1, n).mean(axis=1) for f in flights if f.size >= n]
        if not means:
            continue
        m = np.concatenate(means)
        out["window_s"].append(float(window))
        out["rms_w"].append(float(np.sqrt(np.mean(m**2))))
        out["max_abs_w"].append(float(np.max(np.abs(m))))
        out["n_blocks"].append(float(m.size))
    return out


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
    seconds: float


def train_subsystem(
    x_train: FloatArray,
    y_train: FloatArray,
    x_val: FloatArray,
    y_val: FloatArray,
    rng: np.random.Generator,
    *,
    inputs: tuple[str, ...],
    settings: TrainingSettings,
    progress: Callable[[int, int, float, int, float], None] | None = None,
) -> SubsystemTraining:
    """PSO over ``p = [M', m]`` (Eq. (18)) with cost Eq. (19) for one subsystem."""
    seed = int(rng.integers(2**62))
    lo_m, hi_m = settings.m_bounds
    lo_c, hi_c = settings.clusters_bounds
    max_clusters = len(y_train)
    cache: dict[tuple[int, float], float] = {}
    started = time.perf_counter()

    def key_of(position: FloatArray) -> tuple[int, float]:
        return candidate_key(position, settings, max_clusters)

    data = {
        "x_train": x_train,
        "y_train": y_train,
        "x_val": x_val,
        "y_val": y_val,
        "seed": seed,
        "inputs": inputs,
        "settings": settings,
    }
    pool = (
        ProcessPoolExecutor(settings.workers, initializer=_init_worker, initargs=(data,))
        if settings.workers > 1
        else None
    )

    def batch_cost(positions: FloatArray) -> FloatArray:
        keys = [key_of(p) for p in positions]
        todo = sorted({k for k in keys if k not in cache})
        if pool is not None and len(todo) > 1:
            cache.update(zip(todo, pool.map(_worker_cost, todo), strict=True))
        else:
            _init_worker(data)
            cache.update((k, _worker_cost(k)) for k in todo)
        return np.array([cache[k] for k in keys])

    def on_iteration(it: int, n: int, best_cost: float, best_pos: FloatArray) -> None:
        if progress is not None:
            k = key_of(best_pos)
            progress(it, n, best_cost, k[0], k[1])

    try:
        result = pso_minimize(
            batch_cost,
            [lo_c, lo_m],
            [hi_c, hi_m],
            rng,
            n_particles=settings.n_particles,
            n_iterations=settings.n_iterations,
            chunk_size=settings.chunk_size,
            progress=on_iteration,
        )
    finally:
        if pool is not None:
            pool.shutdown()
    n_clusters, m = key_of(result.best_position)
    best = fit_candidate(
        x_train, y_train, x_val, y_val,
        n_clusters=n_clusters, m=m, seed=seed, inputs=inputs, settings=settings,
    )  # fmt: skip
    return SubsystemTraining(
        best=best,
        n_clusters=n_clusters,
        m=m,
        history=result.history,
        n_evaluations=result.n_evaluations,
        n_unique_candidates=len(cache),
        seconds=time.perf_counter() - started,
    )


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
        In-flight training samples (ground and idle samples already removed).
    rng : numpy.random.Generator
        Drives the PSO and the FCM seeds: the same state gives the same model.
    validation : PowerSamples, optional
        Held-out flights. Without them the last ``validation_fraction`` of every flight
        is held out (:func:`split_train_validation`).
    settings : TrainingSettings, optional
    progress : callable, optional
        ``progress(subsystem, iteration, n_iterations, best_cost, best_M, best_m)``.

    Returns
    -------
    PowerModel
        With ``validation`` holding subsystem 2's error statistics on the validation set
        (and subsystem 1's under ``"subsystem1"``), and ``training`` the chosen M and m,
        the PSO cost histories, settings, timings and data sizes.
    """
    s = settings or TrainingSettings()
    if validation is None:
        train, val = split_train_validation(samples, s.validation_fraction)
    else:
        train, val = samples, validation
    need = 2 * s.clusters_bounds[1]
    if len(train) < need or len(val) < 1:
        raise ValueError(
            f"need at least {need} training samples and 1 validation sample, "
            f"got {len(train)} and {len(val)}"
        )

    def report(subsystem: int) -> Callable[[int, int, float, int, float], None] | None:
        if progress is None:
            return None
        return lambda it, n, cost, mm, m: progress(subsystem, it, n, cost, mm, m)

    started = time.perf_counter()
    sub1 = train_subsystem(
        train.velocities, train.power_w, val.velocities, val.power_w, rng,
        inputs=("v_v_mps", "v_h_mps"), settings=s, progress=report(1),
    )  # fmt: skip
    s1 = sub1.best.subsystem
    lead = effective_lead(train, val, s.e_p_lead_s)
    x2_train, y2_train = lead_pairs(train, smoothed_error(train, s1.predict(train.velocities),
                                                          s.maf_window), lead)  # fmt: skip
    x2_val, y2_val = lead_pairs(val, smoothed_error(val, s1.predict(val.velocities),
                                                    s.maf_window), lead)  # fmt: skip
    if len(y2_train) < need or len(y2_val) < 1:
        raise ValueError(
            f"an e_p lead of {s.e_p_lead_s:g} s leaves {len(y2_train)} training and "
            f"{len(y2_val)} validation samples for subsystem 2: flights are too short"
        )
    sub2 = train_subsystem(
        x2_train, y2_train, x2_val, y2_val, rng,
        inputs=("v_v_mps", "v_h_mps", "e_p_w"), settings=s, progress=report(2),
    )  # fmt: skip

    validation_stats: dict[str, Any] = dict(error_statistics(sub2.best.validation_errors_w))
    validation_stats["window_mean_error"] = window_error_statistics(
        sub2.best.validation_errors_w, lead_pairs_flight_id(val, lead), samples.sample_period_s
    )
    validation_stats["subsystem1"] = error_statistics(sub1.best.validation_errors_w)

    def describe(t: SubsystemTraining) -> dict[str, Any]:
        return {
            "clusters": t.n_clusters,
            "fcm_exponent_m": t.m,
            "cost": t.best.cost,
            "cost_history": t.history.tolist(),
            "condition_number": t.best.consequents.condition_number,
            "fcm_iterations": t.best.fcm.n_iter,
            "n_evaluations": t.n_evaluations,
            "n_unique_candidates": t.n_unique_candidates,
            "seconds": t.seconds,
        }

    settings_dict = asdict(s)
    return PowerModel(
        subsystem1=s1,
        subsystem2=sub2.best.subsystem,
        maf_window=s.maf_window,
        sample_period_s=samples.sample_period_s,
        validation=validation_stats,
        training={
            "settings": settings_dict,
            "subsystem1": describe(sub1),
            "subsystem2": describe(sub2),
            "e_p_lead_s_used": lead * samples.sample_period_s,
            "n_train_samples": len(train),
            "n_validation_samples": len(val),
            "seconds": time.perf_counter() - started,
        },
    )
