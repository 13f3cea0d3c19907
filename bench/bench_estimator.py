"""Per-sample cost of the online estimator, against the code it replaced (issue 9, "the
estimator's own cost").

Baselines, reproduced here as they were before this change so both run in the same process:

* EKF step: Eq. (24)'s matrices rebuilt (``discretise``) at every sample although dt is
  constant, and the fuzzy OCV model evaluated twice at the same SoC (value, then slope).
* ``predict()``: subsystem 2's hover power computed twice.

The filter under test uses the same noise model as the baseline (Algorithm 1 as printed,
``EkfNoise()``), so the difference is the bookkeeping alone; the default robust noise is
timed too. Run: ``.venv/bin/python bench/bench_estimator.py [--samples 20000]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.battery.ecm import discretise
from app.core.battery.ekf import EkfNoise, EkfState, SocEkf, robust_noise
from app.core.margin import flight_time_margin, hover_time_to_limit_s
from app.core.online import OnlineEstimator, OnlineSettings, Prediction
from app.profiles import load_vehicle


class BaselineEkf(SocEkf):
    """The EKF step as it was: discretise every sample, OCV and its slope evaluated apart."""

    def predict(self, input_current_a: float, dt_s: float) -> None:
        if dt_s == 0:
            return
        d = discretise(self.battery.ecm, dt_s)
        b = d.B
        q = self.noise.current_variance(input_current_a) * np.outer(b, b)
        q[0, 0] += self.noise.process_soc_std**2 * dt_s
        q[1, 1] += self.noise.process_vd_std_v**2 * dt_s
        self._x = d.A @ self._x + b * input_current_a
        self._p = d.A @ self._p @ d.A.T + q

    def update(self, current_a: float, voltage_v: float, dt_s: float = 0.0) -> EkfState:
        soc, v_d = float(self._x[0]), float(self._x[1])
        ocv = float(self.battery.ocv_of_soc(soc))
        slope = float(self.battery.ocv_of_soc.slope(soc))
        r_i = self.battery.ecm.r_i_ohm
        predicted = ocv - r_i * current_a - v_d
        c = np.array([slope, -1.0])
        r = (r_i**2) * self.noise.current_variance(current_a) + self.noise.voltage_std_v**2
        pc = self._p @ c
        s = float(c @ pc) + r
        k = pc / s
        innovation = float(voltage_v) - predicted
        self._x = self._x + k * innovation
        ikc = np.eye(2) - np.outer(k, c)
        p = ikc @ self._p @ ikc.T + r * np.outer(k, k)
        self._p = 0.5 * (p + p.T)
        return EkfState(
            soc=float(self._x[0]),
            v_d_v=float(self._x[1]),
            covariance=self._p.copy(),
            innovation_v=innovation,
            predicted_voltage_v=predicted,
        )


class BaselineOnline(OnlineEstimator):
    """``predict()`` as it was: subsystem 2's hover power evaluated twice."""

    def predict(self, v_v_mps, v_h_mps, duration_s, *, fallback_power_w=None) -> Prediction:  # type: ignore[no-untyped-def]
        model = self.vehicle.power_model
        t = np.asarray(duration_s, dtype=float).ravel()
        e_r = model.energy_required_j(v_v_mps, v_h_mps, t, self.e_p_smoothed_w)
        rest = float(np.sum(t))
        if fallback_power_w is None:
            fallback_power_w = float(model.power_ahead_w([0.0], [0.0], self.e_p_smoothed_w)[0])
        p_m = e_r / rest if rest > 0 and e_r > 0 else fallback_power_w
        alpha = self.alpha if np.all(np.isfinite(self.alpha)) else None
        m = flight_time_margin(
            battery=self.vehicle.battery, settings=self.vehicle.margin, soc0=self.soc,
            energy_required_j=e_r, mean_power_w=p_m, alpha=alpha,
        )  # fmt: skip
        hover_w = float(model.power_ahead_w([0.0], [0.0], self.e_p_smoothed_w)[0])
        hover_after = (
            float(
                hover_time_to_limit_s(
                    battery=self.vehicle.battery, settings=self.vehicle.margin,
                    soc_start=float(m.soc_final), power_w=hover_w, v_b_min_v=float(m.v_b_min_v),
                )
            )
            if bool(m.feasible) and hover_w > 0
            else 0.0
        )  # fmt: skip
        return Prediction(
            hover_after_s=hover_after,
            energy_required_j=float(e_r),
            mean_power_ahead_w=float(p_m),
            soc_final=float(m.soc_final),
            soc_min=float(m.soc_min),
            flight_time_margin_s=float(m.flight_time_margin_s),
            feasible=bool(m.feasible),
        )


def _signals(n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * dt
    current = 18.0 + 6.0 * np.sin(t / 7.0)
    voltage = 11.9 - 0.0004 * t - 0.05 * current / 18.0
    return current, voltage


def time_ekf(ekf: SocEkf, current: np.ndarray, voltage: np.ndarray, dt: float) -> float:
    """Seconds per sample of ``step`` over the signals (one pass)."""
    state = ekf.state_dict()
    t0 = time.perf_counter()
    for k in range(1, current.size):
        ekf.step(float(current[k]), float(voltage[k]), dt, input_current_a=float(current[k - 1]))
    elapsed = (time.perf_counter() - t0) / (current.size - 1)
    ekf.load_state(state)
    return elapsed


def time_predict(est: OnlineEstimator, n: int) -> float:
    """Seconds per ``predict`` call with 40 segments ahead (one pass of ``n`` calls)."""
    vv, vh, dur = np.zeros(40), np.full(40, 5.0), np.full(40, 8.0)
    t0 = time.perf_counter()
    for _ in range(n):
        est.predict(vv, vh, dur)
    return (time.perf_counter() - t0) / n


def best_of(runs: int, *timers) -> list[float]:  # type: ignore[no-untyped-def]
    """Interleave the timers ``runs`` times and keep each one's best: on a shared machine
    the load changes during a run, and interleaving exposes both sides to it alike."""
    best = [np.inf] * len(timers)
    for _ in range(runs):
        for j, timer in enumerate(timers):
            best[j] = min(best[j], timer())
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--predictions", type=int, default=200)
    ap.add_argument("--runs", type=int, default=5, help="interleaved repetitions (best kept)")
    args = ap.parse_args()
    vehicle = load_vehicle("paper-hexarotor")
    battery = vehicle.battery
    dt = 0.1
    current, voltage = _signals(args.samples, dt)

    filters = (
        BaselineEkf(battery, EkfNoise(), soc0=0.8),
        SocEkf(battery, EkfNoise(), soc0=0.8),
        SocEkf(battery, robust_noise(battery), soc0=0.8),
    )
    base, new, robust = best_of(
        args.runs, *(lambda f=f: time_ekf(f, current, voltage, dt) for f in filters)
    )
    # The two paper-noise filters must agree: the change is bookkeeping, not arithmetic.
    a, b = BaselineEkf(battery, EkfNoise(), soc0=0.8), SocEkf(battery, EkfNoise(), soc0=0.8)
    for k in range(1, 2000):
        sa = a.step(float(current[k]), float(voltage[k]), dt, input_current_a=float(current[k - 1]))
        sb = b.step(float(current[k]), float(voltage[k]), dt, input_current_a=float(current[k - 1]))
    assert abs(sa.soc - sb.soc) < 1e-12, (sa.soc, sb.soc)

    settings = OnlineSettings(ekf_noise=EkfNoise())
    old_est = BaselineOnline(vehicle, sample_period_s=dt, soc0=0.8, settings=settings)
    new_est = OnlineEstimator(vehicle, sample_period_s=dt, soc0=0.8, settings=settings)
    same = [asdict(e.predict([0.0], [5.0], [10.0])) for e in (old_est, new_est)]
    assert same[0] == same[1], same
    p_base, p_new = best_of(
        args.runs,
        lambda: time_predict(old_est, args.predictions),
        lambda: time_predict(new_est, args.predictions),
    )

    print(f"EKF step, {args.samples} samples at dt = {dt} s (best of {args.runs}):")
    print(f"  before (discretise every sample, OCV twice)  {base * 1e6:8.1f} us/sample")
    print(f"  after  (A, B cached for dt, OCV once)         {new * 1e6:8.1f} us/sample")
    print(f"  ratio before / after                          {base / new:8.2f}")
    print(f"  after, default robust noise                   {robust * 1e6:8.1f} us/sample")
    print(f"predict() with 40 segments ahead, {args.predictions} calls (best of {args.runs}):")
    print(f"  before (hover power twice)                    {p_base * 1e6:8.1f} us/call")
    print(f"  after  (once)                                 {p_new * 1e6:8.1f} us/call")
    print(f"  ratio before / after                          {p_base / p_new:8.2f}")
    model = vehicle.power_model
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        model.power_ahead_w([0.0], [0.0], 10.0)
    saved = (time.perf_counter() - t0) / n
    print(f"  the call no longer repeated (subsystem 2 at hover) {saved * 1e6:6.1f} us")
    print("  (predict is dominated by the 2000-point circuit hover integral; the saving is")
    print("   one subsystem-2 evaluation and lies within this machine's timing noise)")


if __name__ == "__main__":
    main()
