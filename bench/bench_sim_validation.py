"""Benchmark: the paper's validation (Section 4.3, Figs. 14-15) on the simulated hexarotor.

Run: ``python bench/bench_sim_validation.py`` (about 3 minutes on 2 cores; ``--help``).

1. Simulate ``--training`` flights (:func:`app.sim.training.training_flights`: horizontal,
   vertical, mixed and hover patterns, the paper's wind, seeded) offline.
2. Select the in-flight samples (:mod:`app.logs.training`) and train the power model with
   the paper's PSO (30 particles x 100 iterations per subsystem, Section 4.2).
3. Simulate the 42-waypoint climb-and-descent validation mission
   (``app/sim/missions/validation-42wp.plan``) with another seed.
4. Replay it through the online estimator (:func:`app.core.replay.replay_flight`) from
   each waypoint, predicting the rest (a) from the flight's own future velocities (power
   model error only) and (b) from the mission's remaining segments (navigation model
   included), and print max/mean ``|E_R - E^_R| / P_m`` in s and as a share of the flight
   time, for the trained model and for the paper's published model (Tables 5-6).
5. Compare the estimated flight-time margin ``t_m`` (Eq. (39)) and the EKF SoC with the
   simulator's truth.
6. Diagnostics: the error without the moving-average input (``e~_p = 0``) and with a
   longer MAF window (``--long-window``), the navigation model's predicted remaining
   time against the flown one.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.mission.legs import plan_legs
from app.core.mission.profile import velocity_profile
from app.core.power import PowerModel
from app.core.power_training import TrainingSettings, train_power_model
from app.core.record import FlightRecord
from app.core.replay import MissionAhead, ReplayResult, replay_flight
from app.core.vehicle import VehicleProfile
from app.logs.training import power_samples
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, SimResult, Simulator
from app.sim.training import training_flights, validation_mission
from app.sim.vehicle import truth_vehicle
from app.sim.wind import WindSettings

PAPER_MAX_S = 7.0
TARGET_MAX_S = 3.5
FloatPair = tuple[float, float]


def mission_ahead(vehicle: VehicleProfile) -> MissionAhead:
    """The validation mission's velocity profile (Eq. (17) segments)."""
    prof = velocity_profile(plan_legs(validation_mission(), vehicle.navigation), vehicle.navigation)
    return MissionAhead(
        v_v_mps=prof.v_v_mps,
        v_h_mps=prof.v_h_mps,
        duration_s=prof.duration_s,
        item_index=np.asarray(prof.item_index, dtype=np.int64),
    )


def validation_simulator(vehicle: VehicleProfile, seed: int) -> Simulator:
    """The 42-waypoint validation flight on the truth vehicle, paper wind, seeded."""
    rng = np.random.default_rng(seed)
    return Simulator(
        validation_mission(),
        vehicle=truth_vehicle(vehicle.name),
        nav=vehicle.navigation,
        wind=WindSettings.paper(rng),
        rng=rng,
        config=SimConfig(),
    )


def simulate_validation(vehicle: VehicleProfile, seed: int) -> SimResult:
    return validation_simulator(vehicle, seed).run()


def airborne_slice(record: FlightRecord) -> slice:
    air = np.flatnonzero(record["in_air"] == 1)
    return slice(int(air[0]), int(air[-1]) + 1)


def metric_line(label: str, r: ReplayResult) -> str:
    return (
        f"  {label:<44} max {r.max_abs_error_s:6.2f} s ({100 * r.max_abs_error_share:5.2f} %)"
        f"   mean {r.mean_abs_error_s:5.2f} s ({100 * r.mean_abs_error_share:5.2f} %)"
    )


def zero_ep_error_s(record: FlightRecord, model: PowerModel, r: ReplayResult) -> FloatPair:
    """Ablation: Eq. (17) over the flight's own velocities with ``e~_p = 0``."""
    sl = airborne_slice(record)
    t = record["time_s"][sl]
    vv, vh = record["v_v_mps"][sl], record["v_h_mps"][sl]
    k_wp = np.searchsorted(t, r.timeline.time_s)
    dt = np.diff(t)
    pred = np.array([model.energy_required_j(vv[k:-1], vh[k:-1], dt[k:], 0.0) for k in k_wp])
    err = (r.timeline.energy_measured_j - pred) / r.mean_power_w
    return float(np.max(np.abs(err))), float(np.mean(np.abs(err)))


def train(samples: object, seed: int, settings: TrainingSettings) -> tuple[PowerModel, float]:
    t0 = time.perf_counter()
    model = train_power_model(samples, np.random.default_rng(seed), settings=settings)  # type: ignore[arg-type]
    return model, time.perf_counter() - t0


def describe_model(model: PowerModel, seconds: float) -> list[str]:
    t1, t2 = model.training["subsystem1"], model.training["subsystem2"]
    v = model.validation
    return [
        f"  trained in {seconds:.1f} s (workers {model.training['settings']['workers']}); "
        f"MAF window j = {model.maf_window} samples "
        f"({model.maf_window * model.sample_period_s:g} s)",
        f"  subsystem 1: M1 = {t1['clusters']}, m1 = {t1['fcm_exponent_m']:.3f}; "
        f"subsystem 2: M2 = {t2['clusters']}, m2 = {t2['fcm_exponent_m']:.3f}",
        f"  validation |e_p| (subsystem 2): mean {v['mean_abs_error_w']:.2f} W, "
        f"max {v['max_abs_error_w']:.2f} W; subsystem 1: mean "
        f"{v['subsystem1']['mean_abs_error_w']:.2f} W, "
        f"max {v['subsystem1']['max_abs_error_w']:.2f} W",
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--training", type=int, default=8, help="training flights (default 8)")
    ap.add_argument("--duration", type=float, default=300.0, help="training flight length, s")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--train-seed", type=int, default=1, help="seed of the training flights")
    ap.add_argument("--pso-seed", type=int, default=0)
    ap.add_argument("--validation-seed", type=int, default=2)
    ap.add_argument(
        "--seeds",
        default="2,3,4,5,6",
        help="validation seeds for the table across flights (comma-separated)",
    )
    ap.add_argument(
        "--long-window",
        type=int,
        default=0,
        help="diagnostic: also train with this MAF window in samples "
        "(0: skip; default 1200 = 120 s)",
    )
    args = ap.parse_args(argv)
    started = time.perf_counter()
    paper = load_vehicle("paper-hexarotor")
    truth = truth_vehicle(paper.name)

    t0 = time.perf_counter()
    flights = training_flights(
        args.training,
        np.random.default_rng(args.train_seed),
        vehicle=truth,
        nav=paper.navigation,
        duration_s=args.duration,
    )
    samples, sels = power_samples([f.record for f in flights])
    print(
        f"training flights: {len(flights)} simulated in {time.perf_counter() - t0:.1f} s, "
        f"{sum(f.end_time_s for f in flights):.0f} s of flight; {len(samples)} in-flight samples "
        f"kept of {sum(s.total for s in sels)} ({samples.sample_period_s:g} s period)"
    )
    settings = TrainingSettings(
        n_particles=args.particles, n_iterations=args.iterations, workers=args.workers
    )
    print(f"training: PSO {args.particles} particles x {args.iterations} iterations per subsystem")
    model, secs = train(samples, args.pso_seed, settings)
    print("\n".join(describe_model(model, secs)))
    trained = dataclasses.replace(paper, power_model=model)

    val = simulate_validation(paper, args.validation_seed)
    rec = val.record
    ahead = mission_ahead(paper)
    print(
        f"\nvalidation flight (seed {args.validation_seed}): {val.end_reason} at "
        f"{val.end_time_s:.1f} s, true energy {val.energy_j / 3600:.2f} Wh, "
        f"wind {val.metadata['wind_mean_kmh']:.1f} km/h, "
        f"gusts {val.metadata['wind_gust_kmh']:.1f} km/h"
    )
    results: dict[str, ReplayResult] = {}
    for name, veh in (("trained", trained), ("paper", paper)):
        results[f"{name} own"] = replay_flight(rec, veh)
        results[f"{name} mission"] = replay_flight(rec, veh, mission=ahead)
    r = results["trained own"]
    print(
        f"  replayed from {r.timeline.time_s.size} waypoints ({r.waypoint_source}); "
        f"flight time {r.flight_time_s:.1f} s, P_m {r.mean_power_w:.1f} W"
    )
    print("\npaper metric |E_R - E^_R| / P_m (paper: max 7 s, 2 %; target < 3.5 s):")
    print(metric_line("(a) trained model, flight's own velocities", results["trained own"]))
    print(
        metric_line("(b) trained model, mission's remaining segments", results["trained mission"])
    )
    print(metric_line("(a) paper's published model, own velocities", results["paper own"]))
    print(metric_line("(b) paper's published model, mission segments", results["paper mission"]))
    for kind in ("own", "mission"):
        ratio = (
            results[f"trained {kind}"].max_abs_error_s / results[f"paper {kind}"].max_abs_error_s
        )
        print(f"  ratio trained / paper model, max error ({kind}): {ratio:.2f}")
    tl = results["trained own"].timeline
    worst = np.argsort(-np.abs(tl.error_s))[:3]
    print(
        "  worst waypoints (a): "
        + ", ".join(
            f"t={tl.time_s[i]:.0f} s seq {int(tl.mission_seq[i])}: {tl.error_s[i]:+.1f} s "
            f"(e~_p {tl.e_p_smoothed_w[i]:+.1f} W)"
            for i in worst
        )
    )

    # --- margin and SoC against the simulator's truth
    sl = airborne_slice(rec)
    for label, rr in (("trained", results["trained mission"]), ("paper", results["paper mission"])):
        tm = rr.timeline.margin_s
        if val.true_margin_s is not None:
            d = tm - val.true_margin_s
            print(
                f"\nflight-time margin t_m (Eq. 39, {label} model, mission segments) vs true "
                f"{val.true_margin_s:.1f} s (hover to cut-off after the mission): first waypoint "
                f"{tm[0]:.1f} s, last {tm[-1]:.1f} s; error mean {np.mean(d):+.1f} s, "
                f"max |error| {np.max(np.abs(d)):.1f} s"
            )
    true_soc = rec["true_soc"][sl]
    est = results["trained own"].traces.soc_ekf
    cc = results["trained own"].traces.soc_cc
    e_ekf, e_cc = est - true_soc, cc - true_soc
    print(
        f"SoC: EKF vs true SoC RMSE {np.sqrt(np.mean(e_ekf**2)):.4f}, max |error| "
        f"{np.max(np.abs(e_ekf)):.4f}, at landing {e_ekf[-1]:+.4f} (SoC units, 0..1); "
        f"coulomb counting vs true: RMSE {np.sqrt(np.mean(e_cc**2)):.4f}, "
        f"max {np.max(np.abs(e_cc)):.4f}; start SoC estimate {results['trained own'].soc0:.3f} "
        f"(true {true_soc[0]:.3f})"
    )

    # --- diagnostics
    print("\ndiagnostics:")
    t = rec["time_s"][sl]
    tl_m = results["trained mission"].timeline
    k_wp = np.searchsorted(t, tl_m.time_s)
    flown_rest = t[-1] - t[k_wp]
    seq = tl_m.mission_seq
    planned_rest = np.array([np.sum(ahead.duration_s[ahead.item_index >= s + 1]) for s in seq])
    print(
        f"  navigation model: remaining time predicted - flown, from each waypoint: mean "
        f"{np.mean(planned_rest - flown_rest):+.2f} s, max |diff| "
        f"{np.max(np.abs(planned_rest - flown_rest)):.2f} s (profile total "
        f"{np.sum(ahead.duration_s):.1f} s vs flown {t[-1] - t[0]:.1f} s)"
    )
    mx, mn = zero_ep_error_s(rec, model, results["trained own"])
    print(
        f"  (a) with e~_p = 0 (subsystem 2 without the MAF input): max {mx:.2f} s, mean {mn:.2f} s"
    )
    if args.long_window > 0:
        long_settings = dataclasses.replace(settings, maf_window=args.long_window)
        long_model, secs = train(samples, args.pso_seed, long_settings)
        print("  longer MAF window, retrained:")
        print("\n".join("  " + line for line in describe_model(long_model, secs)))
        long_vehicle = dataclasses.replace(paper, power_model=long_model)
        print(metric_line("  (a) own velocities", replay_flight(rec, long_vehicle)))
        print(
            metric_line("  (b) mission segments", replay_flight(rec, long_vehicle, mission=ahead))
        )
    # --- across validation flights: FlightMargin's training against the paper's pairing
    paper_settings = dataclasses.replace(settings, e_p_lead_s=0.0)
    paper_method, secs = train(samples, args.pso_seed, paper_settings)
    print(
        f"\nacross validation flights (baseline trained in the same run with the paper's "
        f"pairing, e_p lead 0 s, {secs:.0f} s): max |E_R - E^_R| / P_m in s, own velocities / "
        "mission segments"
    )
    print(f"  {'seed':>4} | {'lead 60 s (default)':>20} | {'paper pairing':>15} | {'ratio':>5}")
    ratios = []
    for seed in [int(x) for x in args.seeds.split(",") if x.strip()]:
        rec_s = simulate_validation(paper, seed).record
        a = replay_flight(rec_s, trained)
        am = replay_flight(rec_s, trained, mission=ahead)
        b = replay_flight(rec_s, dataclasses.replace(paper, power_model=paper_method))
        bm = replay_flight(
            rec_s, dataclasses.replace(paper, power_model=paper_method), mission=ahead
        )
        ratios.append(b.max_abs_error_s / a.max_abs_error_s)
        print(
            f"  {seed:>4} | {a.max_abs_error_s:>9.1f} / {am.max_abs_error_s:>8.1f} | "
            f"{b.max_abs_error_s:>6.1f} / {bm.max_abs_error_s:>6.1f} | {ratios[-1]:>5.1f}"
        )
    print(f"  median ratio paper pairing / default: {np.median(ratios):.1f}x")

    best = results["trained own"].max_abs_error_s
    verdict = "meets" if best < TARGET_MAX_S else "misses"
    print(
        f"\nresult: max |error| (a) {best:.2f} s {verdict} the {TARGET_MAX_S} s target "
        f"(paper {PAPER_MAX_S} s); total run time {time.perf_counter() - started:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
