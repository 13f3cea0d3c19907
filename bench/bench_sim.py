"""Benchmark: an offline 10-minute simulated flight must take < 5 s.

Run: ``python bench/bench_sim.py``. Compares the chunked simulator (power vectorised over
each chunk) against a naive baseline that calls the same physics one sample at a time,
and against real time.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.vehicle import NavigationLimits
from app.sim.simulator import SimConfig, Simulator
from app.sim.training import training_mission
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings

FLIGHT_S = 600.0


def ten_minute_flight() -> Simulator:
    rng = np.random.default_rng(0)
    mission = training_mission(rng, "mixed", duration_s=FLIGHT_S)
    cfg = SimConfig(max_time_s=FLIGHT_S, soc0=1.0)
    # A 6.4 Ah pack so that the full 10 minutes are flown (the 4 Ah pack ends earlier).
    pack = replace(TruthVehicle().battery, capacity_ah=6.4)
    return Simulator(
        mission,
        vehicle=TruthVehicle(battery=pack),
        nav=NavigationLimits(),
        wind=WindSettings(),
        rng=rng,
        config=cfg,
    )


def main() -> int:
    sim = ten_minute_flight()
    t0 = time.perf_counter()
    res = sim.run(chunk_steps=4000)
    fast_s = time.perf_counter() - t0
    flown = res.end_time_s

    # Baseline: the same simulator advanced one step per call (per-sample physics).
    base = ten_minute_flight()
    t0 = time.perf_counter()
    while not base.finished:
        base.advance(1)
    naive_s = time.perf_counter() - t0
    print(f"simulated flight: {flown:.0f} s ({res.end_reason}), {len(res.record)} record samples")
    print(f"chunked (vectorised) : {fast_s:.3f} s  -> {flown / fast_s:,.0f}x real time")
    print(f"per-step baseline    : {naive_s:.3f} s  -> {flown / naive_s:,.0f}x real time")
    print(f"speed-up over per-step baseline: {naive_s / fast_s:.1f}x")
    ok = flown >= FLIGHT_S - 1 and fast_s < 5.0
    print("PASS" if ok else "FAIL", "(10-minute offline flight must take < 5 s)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
