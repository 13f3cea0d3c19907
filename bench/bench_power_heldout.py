"""Power-model selection before and after held-out-flight validation, on unseen flights.

Run: python bench/bench_power_heldout.py [--particles 8] [--iterations 6]

Two simulated vehicles (``app.sim``): the paper's hexarotor and a heavier, draggier one
(2.4 kg instead of 1.8, drag areas 0.09 / 0.20 m^2 instead of 0.045 / 0.12, 9 W avionics).
8 training flights and 4 test flights each (``training_flights``, independent seeds).
For each vehicle, and for the paper's vehicle's model flown on the other one (an unseen
vehicle), subsystem 1 of the model trained

* "before": end-of-flight split (last 30 % of every flight), w2 = 0.5 W, fuzzy;
* "after": the defaults (leave one flight out, w2 = 0.05 W, ``model="auto"``);

is judged on the TEST flights (never seen in training or selection), beside a constant
power and a linear regression on (v_v, v_h, v_h^2) fitted on all training flights:
mean |e| per sample, the RMS of 10 s means (what energy integrates) and the bias.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from app.core.power_training import TrainingSettings, train_power_model
from app.core.power_validation import linear_features
from app.logs.training import power_samples
from app.sim.training import training_flights
from app.sim.vehicle import TruthVehicle

HEAVY = dataclasses.replace(
    TruthVehicle(), name="heavy-draggy", mass_kg=2.4, drag_area_xy_m2=0.09,
    drag_area_z_m2=0.2, avionics_power_w=9.0,
)  # fmt: skip


def samples(vehicle: TruthVehicle, n: int, seed: int):  # type: ignore[no-untyped-def]
    flights = training_flights(n, np.random.default_rng(seed), vehicle=vehicle)
    return power_samples([f.record for f in flights])[0]


def window_rms(e: np.ndarray, n: int = 100) -> float:
    k = e.size // n
    return float(np.sqrt(np.mean(e[: k * n].reshape(k, n).mean(axis=1) ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=8)
    ap.add_argument("--iterations", type=int, default=6)
    args = ap.parse_args()
    data = {
        "paper-hexarotor": (samples(TruthVehicle(), 8, 0), samples(TruthVehicle(), 4, 101)),
        "heavy-draggy": (samples(HEAVY, 8, 11), samples(HEAVY, 4, 102)),
    }
    cases = [
        ("paper-hexarotor", "paper-hexarotor", "paper-hexarotor"),
        ("heavy-draggy", "heavy-draggy", "heavy-draggy"),
        ("paper -> heavy (unseen)", "paper-hexarotor", "heavy-draggy"),
    ]
    variants = {
        "before": {"holdout": "end-of-flight", "w2": 0.5, "model": "fuzzy"},
        "after": {},
    }
    models = {}
    for name, tr_name, te_name in cases:
        s, t = data[tr_name][0], data[te_name][1]
        x = np.column_stack([linear_features(s.v_v_mps, s.v_h_mps), np.ones(len(s))])
        th = np.linalg.lstsq(x, s.power_w, rcond=None)[0]
        xt = np.column_stack([linear_features(t.v_v_mps, t.v_h_mps), np.ones(len(t))])
        rows = {"constant": t.power_w - s.power_w.mean(), "linear": t.power_w - xt @ th}
        for label, kw in variants.items():
            if (tr_name, label) not in models:
                t0 = time.perf_counter()
                settings = TrainingSettings(
                    n_particles=args.particles, n_iterations=args.iterations, **kw
                )
                m = train_power_model(s, np.random.default_rng(0), settings=settings)
                models[(tr_name, label)] = (m, time.perf_counter() - t0)
            m, sec = models[(tr_name, label)]
            tt = m.training
            desc = (
                f"M1={tt['subsystem1']['clusters']} m1={tt['subsystem1']['fcm_exponent_m']:.2f} "
                f"M2={tt['subsystem2']['clusters']} m2={tt['subsystem2']['fcm_exponent_m']:.2f} "
                f"-> {tt['model']}, {sec:.0f} s"
            )
            rows[f"{label} ({desc})"] = t.power_w - m.power_now_w(t.v_v_mps, t.v_h_mps)
        print(f"\n{name}: trained on {tr_name} ({len(s)} samples), tested on {te_name} "
              f"({len(t)} samples)")  # fmt: skip
        print(f"  {'model':58s} {'mean|e| W':>9} {'10s-mean RMS W':>14} {'bias W':>7}")
        for label, e in rows.items():
            print(f"  {label:58s} {np.mean(np.abs(e)):9.2f} {window_rms(e):14.2f} "
                  f"{np.mean(e):7.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
