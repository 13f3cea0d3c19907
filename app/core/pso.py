"""Particle swarm optimisation with Clerc's constriction factor, Eqs. (10)-(12).

The global best is updated asynchronously (Section 3.1.3): as soon as a particle finds a
new minimum, the particles that move after it use it. To evaluate particles in parallel
without making the result depend on the number of processes, the swarm moves in fixed
chunks of ``chunk_size`` particles: the particles of a chunk move with the same global
best and are evaluated together; the global best is updated before the next chunk
moves. ``chunk_size=1`` is the fully asynchronous PSO; ``chunk_size=n_particles`` the
synchronous one.

More candidates in flight than ``chunk_size``, without changing the result: before a
chunk is evaluated, ``prefetch`` receives the positions the next particles of the same
iteration WOULD take if the global best did not change (up to ``lookahead`` particles,
the current chunk included). Their random factors are drawn at the start of each
iteration, in the order the sequential swarm draws them, so the speculative positions
are bit-for-bit the ones the swarm takes whenever the global best stays put (late
iterations, mostly); when it does change, the speculative evaluations are merely
wasted (or reused by a cache). The result therefore depends on ``chunk_size`` but not
on ``lookahead`` or on how many processes evaluate the costs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

BatchCost = Callable[[FloatArray], Sequence[float] | FloatArray]
"""Maps positions, shape (K, n), to K costs."""

Prefetch = Callable[[FloatArray], None]
"""Told positions, shape (K, n), whose costs will probably be asked for soon."""

Progress = Callable[[int, int, float, FloatArray], None]
"""Called after each iteration with (iteration, n_iterations, best_cost, best_position)."""


def constriction_factor(c1: float, c2: float) -> float:
    """chi = 2 / |2 - phi - sqrt(phi^2 - 4 phi)| with phi = c1 + c2 > 4, Eq. (11)."""
    phi = c1 + c2
    if phi <= 4.0:
        raise ValueError(f"the constriction factor needs c1 + c2 > 4, got {phi}")
    return float(2.0 / abs(2.0 - phi - np.sqrt(phi * phi - 4.0 * phi)))


@dataclass(frozen=True, eq=False)
class PsoResult:
    """Outcome of :func:`pso_minimize`.

    Attributes
    ----------
    best_position : ndarray, shape (n,)
        p_bg after the last iteration.
    best_cost : float
    history : ndarray, shape (n_iterations,)
        Cost of p_bg after each iteration (the paper's Fig. 12).
    n_evaluations : int
        Calls of the cost for single positions (cached or not, that is the cost's business).
    """

    best_position: FloatArray
    best_cost: float
    history: FloatArray
    n_evaluations: int


def pso_minimize(
    cost: BatchCost,
    lower: ArrayLike,
    upper: ArrayLike,
    rng: np.random.Generator,
    *,
    n_particles: int = 30,
    n_iterations: int = 100,
    c1: float = 2.05,
    c2: float = 2.05,
    chunk_size: int = 2,
    progress: Progress | None = None,
    prefetch: Prefetch | None = None,
    lookahead: int = 0,
) -> PsoResult:
    """Minimise ``cost`` over the box [lower, upper] with constriction PSO.

    Velocity, Eq. (10): ``v = chi (v + c1 r1 (p_b - p) + c2 r2 (p_bg - p))`` with
    independent uniform ``r1, r2`` per particle and dimension; position, Eq. (12):
    ``p = p + v``. Positions are clipped to the box (and the velocity component that
    pushed out is zeroed), since the cost is only defined inside it (M' in [2, 20],
    m in [1.01, 3.5] for the power model).

    Parameters
    ----------
    cost : callable
        Positions (K, n) -> K costs. Called once for the initial swarm and then once per
        chunk, so it can evaluate a chunk in parallel.
    lower, upper : array_like, shape (n,)
    rng : numpy.random.Generator
        The only source of randomness: the same generator state gives the same result.
    n_particles, n_iterations : int
        The paper uses 30 and 100.
    c1, c2 : float
        Cognitive and social weights; 2.05 each gives Clerc's chi = 0.7298.
    chunk_size : int
        Particles moved between global-best updates (see the module docstring).
    progress : callable, optional
        Called after every iteration.
    prefetch : callable, optional
        Told the speculative positions of the next ``lookahead`` particles before each
        chunk is evaluated (see the module docstring).
    lookahead : int
        Particles whose positions are passed to ``prefetch``; <= ``chunk_size`` (or no
        ``prefetch``) evaluates chunk by chunk.
    """
    lo = np.asarray(lower, dtype=float).ravel()
    hi = np.asarray(upper, dtype=float).ravel()
    if lo.shape != hi.shape or np.any(hi <= lo):
        raise ValueError("PSO bounds need lower < upper in every dimension")
    if n_particles < 1 or n_iterations < 1 or chunk_size < 1:
        raise ValueError("n_particles, n_iterations and chunk_size must be >= 1")
    chi = constriction_factor(c1, c2)
    dim = lo.size

    positions = lo + rng.random((n_particles, dim)) * (hi - lo)
    velocities = (rng.random((n_particles, dim)) - 0.5) * (hi - lo) * 0.5
    costs = np.asarray(cost(positions), dtype=float)
    n_evaluations = n_particles
    best_positions = positions.copy()
    best_costs = costs.copy()
    g = int(np.argmin(best_costs))
    g_position, g_cost = best_positions[g].copy(), float(best_costs[g])

    history = np.empty(n_iterations)
    starts = list(range(0, n_particles, chunk_size))

    def move(
        idx: NDArray[np.int64], r1: FloatArray, r2: FloatArray, g: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        v = chi * (
            velocities[idx]
            + c1 * r1 * (best_positions[idx] - positions[idx])
            + c2 * r2 * (g - positions[idx])
        )  # Eq. (10)
        p = positions[idx] + v  # Eq. (12)
        outside = (p < lo) | (p > hi)
        v[outside] = 0.0
        return np.clip(p, lo, hi), v

    for iteration in range(n_iterations):
        chunks = [np.arange(a, min(a + chunk_size, n_particles)) for a in starts]
        # the draws of the sequential swarm, in its order: r1 then r2 for every chunk
        draws = [(rng.random((c.size, dim)), rng.random((c.size, dim))) for c in chunks]
        for j, idx in enumerate(chunks):
            if prefetch is not None and lookahead > idx.size:
                ahead, count = [], 0
                for jj in range(j, len(chunks)):
                    if count >= lookahead:
                        break
                    ahead.append(move(chunks[jj], *draws[jj], g_position)[0])
                    count += chunks[jj].size
                prefetch(np.vstack(ahead))
            p, v = move(idx, *draws[j], g_position)
            positions[idx] = p
            velocities[idx] = v
            chunk_costs = np.asarray(cost(positions[idx]), dtype=float)
            n_evaluations += idx.size
            improved = chunk_costs < best_costs[idx]
            best_costs[idx[improved]] = chunk_costs[improved]
            best_positions[idx[improved]] = positions[idx[improved]]
            k = int(np.argmin(chunk_costs))
            if chunk_costs[k] < g_cost:  # asynchronous global best
                g_cost = float(chunk_costs[k])
                g_position = positions[idx[k]].copy()
        history[iteration] = g_cost
        if progress is not None:
            progress(iteration + 1, n_iterations, g_cost, g_position.copy())
    return PsoResult(
        best_position=g_position,
        best_cost=g_cost,
        history=history,
        n_evaluations=n_evaluations,
    )
