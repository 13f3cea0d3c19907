"""Power-model training time: FlightMargin's pipeline against the naive loop over skfuzzy.

Run: python bench/bench_pso.py [--samples 20000] [--candidates 8] [--workers 2]

1. The same K random (M, m) candidates are fitted twice on the same data: once the
   naive way (scikit-fuzzy ``cmeans`` from random memberships, error=1e-5, maxiter=300,
   then least squares and the validation error), once with ``fit_candidate`` (vectorised
   FCM, k-means++ warm start, max-membership-change stop). Per-candidate times and the
   validation errors of both are printed, so a speed-up that changed the result shows.
2. The full paper-default training (30 particles x 100 iterations per subsystem) runs
   with the project's pipeline (cache + workers). The naive total is extrapolated from
   its per-candidate median: 30 x 101 evaluations per subsystem, two subsystems, one core.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import skfuzzy

from app.core.fuzzy import fit_consequents
from app.core.power import FuzzySubsystem
from app.core.power_training import (
    PowerSamples,
    TrainingSettings,
    fit_candidate,
    split_train_validation,
    train_power_model,
)


def synthetic_samples(n: int, rng: np.random.Generator) -> PowerSamples:
    t = np.arange(n) * 0.1
    v_h = np.clip(3 + 3 * np.sin(t / 40) + rng.normal(0, 0.3, n), 0, None)
    v_v = 1.5 * np.sin(t / 17) + rng.normal(0, 0.1, n)
    power = 260 - 18 * v_v - 3 * v_h + 0.4 * v_h**2 + 8 * np.sin(t / 100) + rng.normal(0, 8, n)
    return PowerSamples(v_v, v_h, power, np.arange(n) // (n // 4), 0.1)


def naive_candidate(x_tr, y_tr, x_val, y_val, n_clusters, m, seed):
    cntr, u, *_ = skfuzzy.cmeans(x_tr.T, n_clusters, m, error=1e-5, maxiter=300, seed=seed)
    lsq = fit_consequents(x_tr, u.T, y_tr)
    sub = FuzzySubsystem(cntr, m, lsq.consequents, ("v_v_mps", "v_h_mps"))
    return float(np.mean(np.abs(y_val - sub.predict(x_val))))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--candidates", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    samples = synthetic_samples(args.samples, np.random.default_rng(0))
    train, val = split_train_validation(samples, 0.3)
    x_tr, x_val = train.velocities, val.velocities
    rng = np.random.default_rng(1)
    cands = [(int(rng.integers(2, 21)), float(np.round(rng.uniform(1.01, 3.5), 2)))
             for _ in range(args.candidates)]  # fmt: skip
    settings = TrainingSettings()
    print(f"{args.samples} samples ({len(train)} train / {len(val)} validation), 2 inputs")
    print(
        f"{'M':>3} {'m':>5} | {'naive s':>8} {'naive |e| W':>11} | {'ours s':>7} {'ours |e| W':>10}"
    )
    naive_t, ours_t = [], []
    for k, (n_clusters, m) in enumerate(cands):
        t0 = time.perf_counter()
        e_naive = naive_candidate(x_tr, train.power_w, x_val, val.power_w, n_clusters, m, k)
        naive_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fit = fit_candidate(x_tr, train.power_w, x_val, val.power_w, n_clusters=n_clusters, m=m,
                            seed=k, inputs=("v_v_mps", "v_h_mps"), settings=settings)  # fmt: skip
        ours_t.append(time.perf_counter() - t0)
        e_ours = float(np.mean(np.abs(fit.validation_errors_w)))
        print(f"{n_clusters:>3} {m:>5.2f} | {naive_t[-1]:>8.2f} {e_naive:>11.3f} | "
              f"{ours_t[-1]:>7.2f} {e_ours:>10.3f}")  # fmt: skip
    per_naive, per_ours = float(np.median(naive_t)), float(np.median(ours_t))
    print(f"per candidate (median): naive {per_naive:.2f} s, ours {per_ours:.3f} s, "
          f"ratio {per_naive / per_ours:.1f}x")  # fmt: skip

    t0 = time.perf_counter()
    model = train_power_model(samples, np.random.default_rng(0),
                              settings=TrainingSettings(workers=args.workers))  # fmt: skip
    total = time.perf_counter() - t0
    naive_total = per_naive * 30 * 101 * 2
    t = model.training
    print(f"full training, 30 particles x 100 iterations x 2 subsystems, {args.workers} workers: "
          f"{total:.1f} s")  # fmt: skip
    for sub in ("subsystem1", "subsystem2"):
        d = t[sub]
        print(f"  {sub}: M={d['clusters']} m={d['fcm_exponent_m']:.2f} cost={d['cost']:.3f} "
              f"unique candidates {d['n_unique_candidates']}/{d['n_evaluations']} "
              f"{d['seconds']:.1f} s")  # fmt: skip
    print(f"  validation mean |e_p| {model.validation['mean_abs_error_w']:.2f} W, "
          f"max {model.validation['max_abs_error_w']:.1f} W")  # fmt: skip
    print(f"naive loop extrapolated: {naive_total / 60:.0f} min on one core; "
          f"ratio {naive_total / total:.0f}x")  # fmt: skip


if __name__ == "__main__":
    main()
