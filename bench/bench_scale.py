"""Time and peak memory of training, replay and import against the record's length.

Run: python bench/bench_scale.py [--sizes 100000 1000000 10000000] [--stages train replay import]

Each (stage, size) runs in a fresh subprocess, so the peak resident memory
(``ru_maxrss``) is that stage's alone, imports included (the ``base`` line: the same
subprocess doing nothing). Data: one simulated 300 s "mixed" training flight of the
paper's hexarotor (``app.sim.training``), tiled to the size, each tile one flight.

* ``train``: ``train_power_model`` on all samples with a tiny swarm (2 particles x 1
  iteration, 1 worker, at most 12 candidate fits): the candidate count is fixed, so this
  measures how the candidates' cost (FCM on at most ``fcm_max_samples`` samples,
  streamed least squares and held-out predictions over all of them, 8 folds of whole
  flights) and the sample pairing grow with N. A full 30 x 100 training multiplies the
  per-candidate part by the number of distinct candidates (``train-power`` reports it).
* ``candidate``: one candidate (M = 8, m = 2) of subsystem 1 on N synthetic samples of
  64 flights in 8 folds; the only training figure at 10M (a whole training there is
  the same per-candidate cost times the candidates).
* ``replay``: ``replay_flight`` of ONE record of that many samples (waypoints every 10 s,
  the flight's own velocities ahead), the online estimator stepping every sample.
* ``import``: ``load_flight_log`` of a record CSV of that many rows (written first by
  another process, not timed); peak memory growth against the file's size.
* ``ahead-direct`` / ``ahead-grid``: only the part of replay that was quadratic: E^_R of
  "the rest of the flight" (Eq. (17)) at a waypoint every 10 s, by direct sums (O(W N),
  what replay did) or by :class:`app.core.power.EnergyToEnd` (O(N), what replay does
  above ``DIRECT_ENERGY_LIMIT``), with the paper's power model.

Ratios are per 10x in size: 10.0 is linear.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MAX_N = {"replay": 100_000, "import": 1_000_000, "train": 1_000_000, "ahead-direct": 100_000}
"""Largest size run per stage unless ``--no-cap`` (what the shared 2-CPU machine allows:
the replay's per-sample online estimator, CSV writing and the direct sums)."""


def _flight() -> object:
    from app.sim.training import training_flights

    return training_flights(1, np.random.default_rng(0), patterns=("mixed",))[0].record


def _tiled_record(n: int):  # type: ignore[no-untyped-def]
    from app.core.record import FlightRecord

    rec = _flight()
    air = np.flatnonzero(rec["in_air"] == 1)
    lo, hi = int(air[0]), int(air[-1]) + 1
    reps = -(-n // (hi - lo))
    data = {}
    for k, v in rec.data.items():
        data[k] = np.tile(np.asarray(v)[lo:hi], reps)[:n]
    dt = float(np.median(np.diff(rec["time_s"])))
    data["time_s"] = np.arange(n) * dt
    data["in_air"] = np.ones(n)
    data["mission_seq"] = np.full(n, -1.0)
    valid = {k: np.tile(np.asarray(v)[lo:hi], reps)[:n] for k, v in rec.valid.items()}
    return FlightRecord(data=data, valid=valid, source=f"tiled-{n}", warnings=(), metadata={})


def run_one(stage: str, n: int) -> dict[str, float]:
    started = time.perf_counter()
    out: dict[str, float] = {}
    if stage == "base":
        pass
    elif stage == "train":
        from app.core.power_training import PowerSamples, TrainingSettings, train_power_model

        rec = _flight()
        air = (rec["in_air"] == 1) & np.isfinite(rec["power_w"]) & np.isfinite(rec["v_v_mps"])
        vv, vh, pw = rec["v_v_mps"][air], rec["v_h_mps"][air], rec["power_w"][air]
        reps = -(-n // vv.size)
        tile = np.repeat(np.arange(reps), vv.size)[:n]
        # a different wind per flight: a per-tile offset, so tiles are not identical
        offset = np.random.default_rng(1).normal(0, 5, reps)[tile]
        cols = (np.tile(vv, reps)[:n], np.tile(vh, reps)[:n], np.tile(pw, reps)[:n] + offset)
        try:
            samples = PowerSamples(*cols, tile, 0.1, log_id=tile)
        except TypeError:  # before log_id existed (to bench an older checkout)
            samples = PowerSamples(*cols, tile, 0.1)
        started = time.perf_counter()
        settings = TrainingSettings(n_particles=2, n_iterations=1, clusters_bounds=(2, 8))
        model = train_power_model(samples, np.random.default_rng(0), settings=settings)
        t = model.training
        out["candidates"] = float(
            t["subsystem1"]["n_unique_candidates"] + t["subsystem2"]["n_unique_candidates"]
        )
    elif stage == "candidate":
        from app.core.power_candidates import CandidateProblem, FitSettings, fit_candidate

        rng = np.random.default_rng(0)
        vv, vh = rng.normal(0, 1, n), np.abs(rng.normal(4, 2, n))
        pw = 250 - 18 * vv - 3 * vh + 0.5 * vh**2 + rng.normal(0, 20, n)
        fold = (np.arange(n) * 64 // n) % 8  # 64 flights in 8 folds
        problem = CandidateProblem(
            x=np.column_stack([vv, vh]), y=pw, fold=fold, final_folds=tuple(range(8)),
            heldout_index=np.arange(n), inputs=("v_v_mps", "v_h_mps"), seed=1,
            settings=FitSettings(),
        )  # fmt: skip
        started = time.perf_counter()
        fit_candidate(problem, 8, 2.0)
    elif stage == "replay":
        from app.core.replay import replay_flight
        from app.profiles import load_vehicle

        rec = _tiled_record(n)
        vehicle = load_vehicle("paper-hexarotor")
        started = time.perf_counter()
        res = replay_flight(rec, vehicle)
        out["waypoints"] = float(res.timeline.time_s.size)
    elif stage in ("ahead-direct", "ahead-grid"):
        from app.core.power import EnergyToEnd
        from app.profiles import load_vehicle

        model = load_vehicle("paper-hexarotor").power_model
        rng = np.random.default_rng(0)
        vv = np.clip(np.cumsum(rng.normal(0, 0.05, n)), -3, 3)
        vh = np.clip(np.abs(np.cumsum(rng.normal(0, 0.1, n))), 0, 10)
        dt = np.full(n, 0.1)
        wp = np.arange(0, n, 100)  # a waypoint every 10 s, as replay without a mission
        e_at = rng.uniform(-30, 30, wp.size)
        started = time.perf_counter()
        if stage == "ahead-direct":
            for k, e in zip(wp, e_at, strict=True):
                model.energy_required_j(vv[k:], vh[k:], dt[k:], e_p_w=float(e))
        else:
            grid = EnergyToEnd.build(model, vv, vh, dt, wp, (-30.0, 30.0))
            for w, e in enumerate(e_at):
                grid.energy_j(w, float(e))
        out["waypoints"] = float(wp.size)
    elif stage == "write":
        from app.logs.csv_record import write_record_csv

        write_record_csv(_tiled_record(n), os.environ["BENCH_CSV"])
    elif stage == "import":
        from app.logs import load_flight_log

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "rec.csv"
            # written by another process, so this one's peak memory is the import's
            subprocess.run(
                [sys.executable, __file__, "--one", "write", str(n)],
                env={**os.environ, "BENCH_CSV": str(path)}, check=True, capture_output=True,
            )  # fmt: skip
            size = path.stat().st_size
            base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            started = time.perf_counter()
            loaded = load_flight_log(path)
            out["file_mb"] = size / 1e6
            out["rows"] = float(len(loaded))
            out["rss_before_mb"] = base_rss / 1024
    else:
        raise SystemExit(f"unknown stage {stage}")
    out["seconds"] = time.perf_counter() - started
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--stages", nargs="+", default=["train", "replay", "import"])
    ap.add_argument("--no-cap", action="store_true", help="ignore MAX_N")
    ap.add_argument("--one", nargs=2, metavar=("STAGE", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one[0], int(args.one[1]))))
        return
    # one BLAS thread: on a shared machine, threaded QR is 30x slower under contention
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1",
           "OMP_NUM_THREADS": "1"}  # fmt: skip

    def sub(stage: str, n: int) -> dict[str, float]:
        cp = subprocess.run(
            [sys.executable, __file__, "--one", stage, str(n)],
            capture_output=True, text=True, env=env, check=False,
        )  # fmt: skip
        if cp.returncode != 0:
            return {"error": float("nan"), "stderr": cp.stderr[-300:]}  # type: ignore[dict-item]
        return json.loads(cp.stdout.strip().splitlines()[-1])

    base = sub("base", 0)
    print(f"base (imports only): peak {base['peak_rss_mb']:.0f} MB")
    for stage in args.stages:
        prev = None
        for n in args.sizes:
            if not args.no_cap and n > MAX_N.get(stage, n):
                print(f"{stage:6s} {n:>10,d}: not run (above MAX_N; --no-cap runs it)")
                continue
            r = sub(stage, n)
            if "error" in r:
                print(f"{stage:6s} {n:>10,d}: FAILED {r.get('stderr')}")
                continue
            extra = ""
            if stage == "import":
                mem = r["peak_rss_mb"] - r["rss_before_mb"]
                extra = (
                    f"  file {r['file_mb']:.0f} MB, memory growth {mem:.0f} MB "
                    f"({mem / r['file_mb']:.1f}x the file)"
                )
            ratio = ""
            if prev is not None:
                f = n / prev[0]
                grew = (r["peak_rss_mb"] - base["peak_rss_mb"]) / max(
                    prev[2] - base["peak_rss_mb"], 1.0
                )
                ratio = (
                    f"  x{f:g} rows: time x{r['seconds'] / prev[1]:.1f}, "
                    f"peak memory above base x{grew:.1f}"
                )
            print(
                f"{stage:6s} {n:>10,d}: {r['seconds']:8.1f} s, peak {r['peak_rss_mb']:6.0f} MB"
                f"{extra}{ratio}",
                flush=True,
            )
            prev = (n, r["seconds"], r["peak_rss_mb"])


if __name__ == "__main__":
    main()
