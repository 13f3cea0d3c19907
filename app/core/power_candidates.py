"""One PSO candidate ``(M, m)`` of Eq. (18): fitted, cross-validated and costed by Eq. (19).

A candidate is judged on held-out flights (:func:`app.core.power_samples.flight_folds`):
every fold's samples are predicted by consequents fitted WITHOUT that fold, and
Eq. (19) is ``J = w1 * mean|e_p| + w2 * M`` over all held-out samples.

How that stays as cheap as one fit, and linear in N:

* the FCM premises (Eqs. (4)-(5)) are clustered once per candidate, on the final-fit
  samples (at most ``fcm_max_samples`` of them, drawn at random with the candidate's
  seed; clustering is on the inputs only, never on the power);
* the least squares of Eqs. (6)-(9) is accumulated per fold as the triangular factor R
  of ``[X' y]`` (a streamed QR over chunks of ``chunk_samples`` samples), so memory does
  not grow with N; the fit without fold k is the least-squares solution of the other
  folds' stacked R factors, which is exactly the least-squares fit on their samples
  (same singular values as X', so no normal equations and their squared condition
  number).

:class:`CandidateEvaluator` holds one training job's data, cost cache and, with
``workers > 1``, its own process pool: nothing lives in module globals of the calling
process, so two trainings in one process (threads of a job server) cannot see each
other's data. Costs do not depend on the evaluation order or on the number of workers:
the FCM seed of a candidate is derived from (job seed, M, m).
"""

from __future__ import annotations

import multiprocessing
import threading
import uuid
from collections.abc import Iterable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.core.fcm import fcm, fcm_memberships, kmeanspp_centers
from app.core.power import FuzzySubsystem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
CandidateKey = tuple[int, float]


@dataclass(frozen=True)
class FitSettings:
    """The parts of the training settings a candidate fit needs."""

    w1: float = 1.0
    w2: float = 0.5
    fcm_tol: float = 1e-4
    fcm_max_iter: int = 200
    fcm_max_samples: int = 50_000
    chunk_samples: int = 65_536


@dataclass(frozen=True, eq=False)
class CandidateProblem:
    """One subsystem's data, shared by all its candidates.

    Attributes
    ----------
    x : ndarray, shape (N, n)
    y : ndarray, shape (N,)
    fold : ndarray of int, shape (N,)
        Held-out fold of each sample, 0 .. K-1; -1 for samples that are only trained on.
    final_folds : tuple of int
        Folds the final model is fitted on (all of them for held-out-flight
        cross-validation; ``(-1,)`` when separate validation flights are given).
    heldout_index : ndarray of int, shape (K,)
        The samples whose errors give the cost, in order.
    inputs : tuple of str
    seed : int
    settings : FitSettings
    """

    x: FloatArray
    y: FloatArray
    fold: IntArray
    final_folds: tuple[int, ...]
    heldout_index: IntArray
    inputs: tuple[str, ...]
    seed: int
    settings: FitSettings


@dataclass(frozen=True, eq=False)
class CandidateFit:
    """A candidate fitted on the final-fit samples, with its cross-validated errors.

    Attributes
    ----------
    subsystem : FuzzySubsystem
        Premises and consequents from all final-fit samples.
    validation_errors_w : ndarray, shape (K,)
        Measured minus predicted power on the held-out samples, each predicted by the
        consequents fitted without its fold (Eq. (14)).
    heldout_predictions_w : ndarray, shape (K,)
    cost : float
        Eq. (19).
    condition_number : float
        2-norm condition number of the final X' (Eq. (7)).
    rank : int
    train_rmse_w : float
    fcm_iterations : int
    """

    subsystem: FuzzySubsystem
    validation_errors_w: FloatArray
    heldout_predictions_w: FloatArray
    cost: float
    condition_number: float
    rank: int
    train_rmse_w: float
    fcm_iterations: int


def _design(x: FloatArray, u: FloatArray) -> FloatArray:
    """X' of Eq. (7) for memberships u (rows summing to one), shape (N, M (n + 1))."""
    xe = np.hstack([x, np.ones((x.shape[0], 1))])  # Eq. (6)
    return (u[:, :, None] * xe[:, None, :]).reshape(x.shape[0], -1)


def _r_update(r: FloatArray | None, rows: FloatArray) -> FloatArray:
    stacked = rows if r is None else np.vstack([r, rows])
    return np.asarray(np.linalg.qr(stacked, mode="r"), dtype=float)


def _solve(rs: list[FloatArray], p: int) -> tuple[FloatArray, FloatArray, float, int, float]:
    """Least squares from stacked R factors of ``[X' y]``: theta, sv, residual^2, rank."""
    stack = np.vstack(rs)
    a, b = stack[:, :p], stack[:, p]
    theta, _, rank, sv = np.linalg.lstsq(a, b, rcond=None)
    # |X' theta - y|^2 = |A theta - b|^2 (A, b carry the whole system's projections)
    resid2 = float(np.sum((a @ theta - b) ** 2))
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else float("inf")
    return np.asarray(theta, float), np.asarray(sv, float), resid2, int(rank), cond


def fit_candidate(problem: CandidateProblem, n_clusters: int, m: float) -> CandidateFit:
    """FCM premises (Eqs. (4)-(5)), LSQ consequents (Eqs. (6)-(9)), cost Eq. (19)."""
    s = problem.settings
    x, y, fold = problem.x, problem.y, problem.fold
    rng = np.random.default_rng([problem.seed, n_clusters, round(m * 1e6)])
    final = np.flatnonzero(np.isin(fold, problem.final_folds))
    if final.size > s.fcm_max_samples:
        final_fcm = np.sort(rng.choice(final, size=s.fcm_max_samples, replace=False))
    else:
        final_fcm = final
    x_fcm = x[final_fcm]
    clusters = fcm(
        x_fcm,
        n_clusters,
        m,
        rng,
        max_iter=s.fcm_max_iter,
        tol=s.fcm_tol,
        init_centers=kmeanspp_centers(x_fcm, n_clusters, rng),
    )
    centers = clusters.centers
    n_in = x.shape[1]
    p = n_clusters * (n_in + 1)
    folds = sorted(set(int(f) for f in np.unique(fold)) | set(problem.final_folds))
    r: dict[int, FloatArray | None] = {f: None for f in folds}
    n = y.size
    for lo in range(0, n, s.chunk_samples):  # pass 1: R factors per fold
        sl = slice(lo, min(lo + s.chunk_samples, n))
        u = fcm_memberships(x[sl], centers, m)
        rows = np.column_stack([_design(x[sl], u), y[sl]])
        fd = fold[sl]
        for f in np.unique(fd):
            r[int(f)] = _r_update(r[int(f)], rows[fd == f])
    zero = np.zeros((0, p + 1))

    def factors(exclude: int | None) -> list[FloatArray]:
        out = [r[f] if r[f] is not None else zero for f in problem.final_folds if f != exclude]
        return [a for a in out if a is not None]

    theta, _, resid2, rank, cond = _solve(factors(None), p)
    n_final = final.size
    theta_of: dict[int, FloatArray] = {}
    hold = problem.heldout_index
    hold_fold = fold[hold]
    for fk in np.unique(hold_fold):
        f = int(fk)
        theta_of[f] = _solve(factors(f), p)[0] if f in problem.final_folds else theta
    pred = np.empty(hold.size)
    for lo in range(0, hold.size, s.chunk_samples):  # pass 2: held-out predictions
        sl = slice(lo, min(lo + s.chunk_samples, hold.size))
        hrows = hold[sl]
        xd = _design(x[hrows], fcm_memberships(x[hrows], centers, m))
        hf = hold_fold[sl]
        out = np.empty(hrows.size)
        for f in np.unique(hf):
            sel = hf == f
            out[sel] = xd[sel] @ theta_of[int(f)]
        pred[sl] = out
    errors = y[hold] - pred  # Eq. (14) on held-out samples
    cost = s.w1 * float(np.mean(np.abs(errors))) + s.w2 * n_clusters  # Eq. (19)
    subsystem = FuzzySubsystem(
        centers=centers,
        m=m,
        consequents=theta.reshape(n_clusters, n_in + 1),  # Eq. (9)
        inputs=problem.inputs,
    )
    return CandidateFit(
        subsystem=subsystem,
        validation_errors_w=errors,
        heldout_predictions_w=pred,
        cost=cost,
        condition_number=cond,
        rank=rank,
        train_rmse_w=float(np.sqrt(resid2 / n_final)) if n_final else float("nan"),
        fcm_iterations=clusters.n_iter,
    )


# Worker-process side. Each CandidateEvaluator starts its own pool, so a worker process
# serves one job; the problem is still looked up by the job's token, so that a worker
# can never evaluate with another job's data.
_PROCESS_PROBLEMS: dict[str, CandidateProblem] = {}


def _init_process(token: str, problem: CandidateProblem) -> None:
    _PROCESS_PROBLEMS[token] = problem


def _process_cost(token: str, key: CandidateKey) -> float:
    return fit_candidate(_PROCESS_PROBLEMS[token], key[0], key[1]).cost


class CandidateEvaluator:
    """Costs of candidates for one training job: a cache, and a pool when ``workers > 1``.

    :meth:`prefetch` starts evaluations that the swarm will probably ask for next
    (speculative positions of the particles that move after the current chunk);
    :meth:`costs` returns costs, waiting for the ones in flight. Speculation changes
    only which candidates are evaluated, never a cost, so the swarm's result does not
    depend on ``workers``.
    """

    def __init__(self, problem: CandidateProblem, workers: int = 1) -> None:
        self.problem = problem
        self.workers = max(1, int(workers))
        self.cache: dict[CandidateKey, float] = {}
        self._futures: dict[CandidateKey, Future[float]] = {}
        self._lock = threading.Lock()
        self._token = uuid.uuid4().hex
        self.max_in_flight = 0
        self.n_evaluated = 0
        self._pool: ProcessPoolExecutor | None = None
        if self.workers > 1:
            # forkserver: a training may run in a thread of a server; forking a
            # multi-threaded process can deadlock the child.
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=multiprocessing.get_context("forkserver"),
                initializer=_init_process,
                initargs=(self._token, problem),
            )

    @property
    def parallel(self) -> bool:
        return self._pool is not None

    def _harvest(self) -> None:
        for key in [k for k, f in self._futures.items() if f.done()]:
            self.cache[key] = self._futures.pop(key).result()

    def _submit(self, keys: Iterable[CandidateKey]) -> None:
        assert self._pool is not None
        for key in keys:
            if key in self.cache or key in self._futures:
                continue
            self._futures[key] = self._pool.submit(_process_cost, self._token, key)
            self.n_evaluated += 1
        self.max_in_flight = max(self.max_in_flight, len(self._futures))

    def prefetch(self, keys: Iterable[CandidateKey]) -> None:
        """Start evaluating ``keys`` in the pool (no-op without one)."""
        if self._pool is None:
            return
        with self._lock:
            self._harvest()
            self._submit(keys)

    def costs(self, keys: list[CandidateKey]) -> list[float]:
        """Costs of ``keys`` (Eq. (19)), computed or taken from the cache."""
        with self._lock:
            todo = sorted({k for k in keys if k not in self.cache})
            if self._pool is not None and todo:
                self._submit(todo)
                for key in todo:
                    if key in self._futures:
                        self.cache[key] = self._futures.pop(key).result()
                self._harvest()
            else:
                for key in todo:
                    self.cache[key] = fit_candidate(self.problem, key[0], key[1]).cost
                    self.n_evaluated += 1
                    self.max_in_flight = max(self.max_in_flight, 1)
            return [self.cache[k] for k in keys]

    def close(self) -> None:
        if self._pool is not None:
            for f in self._futures.values():
                f.cancel()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> CandidateEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
