"""Battery identification on the real ORNL cell: time and terminal-voltage errors.

Run from the repository root: ``python bench/bench_battery.py``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from app.core.battery.ekf import run_soc_ekf
from app.core.battery.identify import discharge_window, identify_battery, validate_battery
from app.logs.battery_test_csv import read_battery_test_csv

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "battery"


def main() -> None:
    hppc = read_battery_test_csv(DATA / "ornl-cell-hppc-25c.csv")
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        ident = identify_battery(hppc.time_s, hppc.current_a, hppc.voltage_v)
        times.append(time.perf_counter() - t0)
    b = ident.battery
    s = b.fit_stats
    print(f"identification: median {np.median(times):.3f} s over 5 runs, {s['n_samples']} samples")
    print(
        f"  R_i {b.ecm.r_i_ohm * 1e3:.3f} mOhm  R_d {b.ecm.r_d_ohm * 1e3:.3f} mOhm  "
        f"tau {b.ecm.tau_s:.1f} s  Q_B {b.capacity_ah:.2f} Ah"
    )
    print(
        f"  HPPC fit:      RMSE {s['rmse_v'] * 1e3:.1f} mV  max {s['max_abs_error_v'] * 1e3:.1f} mV"
    )
    other = read_battery_test_csv(DATA / "ornl-cell-discharge-1c.csv")
    w = discharge_window(other.time_s, other.current_a)
    val = validate_battery(b, other.time_s[w], other.current_a[w], other.voltage_v[w])
    print(
        f"  1C validation: RMSE {val.rmse_v * 1e3:.1f} mV  max {val.max_abs_error_v * 1e3:.1f} mV"
        f"  ({val.n_samples} samples)"
    )
    t0 = time.perf_counter()
    ekf = run_soc_ekf(b, ident.time_s, ident.current_a, ident.voltage_v, soc0=0.5, hold="next")
    dt = time.perf_counter() - t0
    err = np.abs(ekf.soc - ident.soc)[ident.time_s - ident.time_s[0] > 3600]
    print(
        f"EKF on the HPPC trace from SoC 0.5: {dt:.2f} s for {ekf.soc.size} steps, "
        f"max |SoC - Coulomb count| after 1 h {err.max():.3f}"
    )


if __name__ == "__main__":
    main()
