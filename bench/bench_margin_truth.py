"""Benchmark: identify the simulator's truth pack from a simulated pulse test, then judge
the EKF SoC and the flight-time margin t_m (Eq. (39)) against the simulator's truth.

Run: ``python bench/bench_margin_truth.py`` (about 1 minute on 2 cores; ``--help``).

1. Simulate a pulse-discharge (HPPC) test of the default truth pack
   (:func:`app.sim.hppc.simulate_hppc`, cycler accuracy), identify it with
   :func:`app.core.battery.identify.identify_battery` (what ``flightmargin fit-battery``
   runs) and print the ECM, the rest points and the voltage errors.
2. Compose ``paper-hexarotor`` with the identified battery (margin settings kept).
3. Simulate the 42-waypoint validation mission (the helpers of
   ``bench/bench_sim_validation.py``) and replay it with the paper's battery (Tables 2-3)
   and the identified one, with the paper's published power model and a model trained
   with a small PSO on simulated training flights. Print EKF SoC against true SoC and t_m
   against the simulator's true margin (hover to cut-off after the mission).
4. ERRATA 8: t_m with the simulator's own end conditions (SoC_s = 0, delta_T,max = 1)
   against the true margin, with the difference split term by term into the SoC estimate,
   the energy prediction, the end-of-discharge point of Eqs. (34)-(36) and the linear
   energy of Eqs. (38)-(39).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sim_validation import airborne_slice, mission_ahead, validation_simulator

from app.core.battery.identify import BatteryIdentification, identify_battery
from app.core.margin import MarginSettings, hover_time_to_limit_s
from app.core.power_training import TrainingSettings, train_power_model
from app.core.replay import MissionAhead, ReplayResult, replay_flight
from app.core.vehicle import VehicleProfile
from app.logs.training import power_samples
from app.profiles import load_vehicle
from app.sim.battery import TruthBattery, cell_ocv_v
from app.sim.hppc import HppcSettings, HppcTest, simulate_hppc
from app.sim.physics import flight_power
from app.sim.simulator import SimResult, Simulator
from app.sim.training import training_flights
from app.sim.vehicle import TruthVehicle, truth_vehicle


@dataclasses.dataclass(frozen=True)
class Hover:
    """The simulator's true margin re-run from the pack's state at mission end."""

    endurance_s: float
    power_w: float
    soc_start: float
    soc_end: float
    energy_j: float
    mean_voltage_v: float
    end_voltage_v: float
    end_current_a: float
    end_ocv_v: float
    end_duty: float
    end_condition: str


def identify_truth_pack(
    seed: int, settings: HppcSettings
) -> tuple[HppcTest, BatteryIdentification, float]:
    t0 = time.perf_counter()
    test = simulate_hppc(TruthVehicle().battery, settings, rng=np.random.default_rng(seed))
    ident = identify_battery(test.time_s, test.current_a, test.voltage_v, name="sim-truth-pack")
    return test, ident, time.perf_counter() - t0


def identified_profile(paper: VehicleProfile, ident: BatteryIdentification) -> VehicleProfile:
    cells = TruthVehicle().battery.cells_series
    battery = dataclasses.replace(
        ident.battery, name="simulated pulse test of the truth pack", cells_series=cells
    )
    return dataclasses.replace(paper, name=f"{paper.name} (identified battery)", battery=battery)


def simulate(vehicle: VehicleProfile, seed: int) -> tuple[SimResult, Simulator]:
    """As ``bench_sim_validation.simulate_validation`` (same seed path), keeping the sim."""
    sim = validation_simulator(vehicle, seed)
    return sim.run(), sim


def hover_after(sim: Simulator) -> Hover:
    """Hover in the mean wind from the pack's end state until an end condition.

    The flight ends 2 s after mission completion (disarm) with the idle draw in between,
    so this reproduces the simulator's ``true_margin_s`` to a fraction of a second.
    """
    veh = sim.vehicle
    dt = sim.config.dt_s
    fp = flight_power(
        np.zeros((1, 3)), np.zeros(3), sim.wind.mean_ned_mps, [sim.home_alt_amsl_m], veh
    )
    p, v_m = float(fp.electrical_power_w[0]), float(fp.motor_voltage_v[0])
    bat: TruthBattery = sim.battery.copy()
    soc_start = bat.soc
    need = max(round(sim.config.end_persistence_s / dt), 1)
    steps = []
    while True:
        bs = bat.step(np.full(2000, p), dt)
        steps.append(bs)
        bad = (~bs.ok) | (bs.voltage_v <= veh.v_b_s_v) | (v_m / bs.voltage_v >= 1.0)
        if bad.any():
            break
    cur = np.concatenate([s.current_a for s in steps])
    vb = np.concatenate([s.voltage_v for s in steps])
    ocv = np.concatenate([s.ocv_v for s in steps])
    soc = np.concatenate([s.soc for s in steps])
    ok = np.concatenate([s.ok for s in steps])
    k = int(np.flatnonzero((~ok) | (vb <= veh.v_b_s_v) | (v_m / vb >= 1.0))[0])
    end = min(k + need, vb.size - 1)
    cond = (
        "power limit" if not ok[k] else ("V_b <= V_b,s" if vb[k] <= veh.v_b_s_v else "delta_T >= 1")
    )
    return Hover(
        endurance_s=(k + need) * dt,
        power_w=p,
        soc_start=soc_start,
        soc_end=float(soc[end]),
        energy_j=p * (k + need) * dt,
        mean_voltage_v=float(np.mean(vb[: end + 1])),
        end_voltage_v=float(vb[k]),
        end_current_a=float(cur[k]),
        end_ocv_v=float(ocv[k]),
        end_duty=float(v_m / vb[k]),
        end_condition=cond,
    )


def soc_errors(rec_true_soc: np.ndarray, r: ReplayResult) -> tuple[float, float, float]:
    e = r.traces.soc_ekf - rec_true_soc
    return float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e))), float(e[-1])


def soc_line(label: str, err: tuple[float, float, float]) -> str:
    return (
        f"  {label:<34} EKF - true SoC: RMSE {err[0]:.4f}, max |error| {err[1]:.4f}, "
        f"at landing {err[2]:+.4f} (SoC units)"
    )


def margin_line(label: str, tm: np.ndarray, true_s: float) -> str:
    d = tm - true_s
    return (
        f"  {label:<34} t_m first {tm[0]:6.1f} s, last {tm[-1]:6.1f} s; error mean "
        f"{np.mean(d):+6.1f} s, last {d[-1]:+6.1f} s, max |error| {np.max(np.abs(d)):5.1f} s"
    )


def decompose(
    r: ReplayResult, rec_t: np.ndarray, rec_soc: np.ndarray, veh: VehicleProfile, hv: Hover
) -> list[str]:
    """Split ``t_m - T_true`` at the last waypoint into terms that add up exactly."""
    tl = r.timeline
    k = tl.time_s.size - 1
    p = float(tl.mean_power_ahead_w[k])
    e_t = veh.battery.energy_total_j
    s_k = float(np.interp(tl.time_s[k], rec_t, rec_soc))
    s_me = hv.soc_start
    e_r, e_hat = float(tl.energy_measured_j[k]), float(tl.energy_predicted_j[k])
    t_m = float(tl.margin_s[k])
    terms = [
        ("SoC estimate (EKF - true) E_T / P_m", (float(tl.soc_ekf[k]) - s_k) * e_t / p),
        ("energy prediction (E_R - E^_R) / P_m", (e_r - e_hat) / p),
        (
            "end point: (true SoC at cut-off - SoC_min) E_T / P_m",
            (hv.soc_end - float(tl.soc_min[k])) * e_t / p,
        ),
        (
            "E_R in SoC with V_nom: (SoC_k - E_R/E_T - SoC_end of mission) E_T / P_m",
            (s_k - e_r / e_t - s_me) * e_t / p,
        ),
        (
            "E_T linear: (SoC_me - SoC_cut) E_T / P_m - E_hover / P_m",
            (s_me - hv.soc_end) * e_t / p - hv.energy_j / p,
        ),
        (
            "P_m vs hover power: E_hover / P_m - E_hover / P_hover",
            hv.energy_j / p - hv.energy_j / hv.power_w,
        ),
    ]
    total = sum(v for _, v in terms)
    lines = [
        f"    last waypoint t = {tl.time_s[k]:.1f} s: t_m {t_m:.1f} s, "
        f"true {hv.endurance_s:.1f} s, "
        f"difference {t_m - hv.endurance_s:+.1f} s = sum of (check {total:+.1f} s):"
    ]
    lines += [f"      {name:<72} {v:+7.1f} s" for name, v in terms]
    r_sum = veh.battery.ecm.r_i_ohm + veh.battery.ecm.r_d_ohm
    v_min = float(veh.margin.v_b_s_v)
    soc_of = veh.battery.soc_of_ocv
    s_hover_i = float(soc_of(v_min + hv.power_w / v_min * r_sum))
    r_eff = (hv.end_ocv_v - hv.end_voltage_v) / hv.end_current_a
    s_true_r = float(soc_of(hv.end_ocv_v))
    lines.append(
        "      end point split: current P_m / V_b,min -> hover P / V_b,min "
        f"{(s_hover_i - float(tl.soc_min[k])) * e_t / p:+.1f} s; R_i + R_d -> the truth's "
        f"{1000 * r_eff:.1f} mOhm at cut-off (polarisation included) "
        f"{(s_true_r - s_hover_i) * e_t / p:+.1f} s; model SoC(OCV) vs true SoC at that OCV "
        f"{(hv.soc_end - s_true_r) * e_t / p:+.1f} s"
    )
    lines.append(
        f"      Eq. (35): V_oc,min = {v_min:.2f} V + P_m / V_b,min ({p / v_min:.1f} A) x "
        f"(R_i + R_d) {1000 * r_sum:.1f} mOhm = {v_min + p / v_min * r_sum:.3f} V -> SoC_min "
        f"{float(tl.soc_min[k]):.4f}; truth at cut-off ({hv.end_condition}): OCV "
        f"{hv.end_ocv_v:.3f} V, I {hv.end_current_a:.1f} A, V_b {hv.end_voltage_v:.2f} V, "
        f"delta_T {hv.end_duty:.3f}, true SoC {hv.soc_end:.4f}"
    )
    lines.append(
        f"      Eq. (38): E_T = Q_B V_nom = {veh.battery.capacity_ah:.3f} Ah x "
        f"{veh.battery.nominal_voltage_v:.3f} V = {e_t / 3600:.1f} Wh; hover drew "
        f"{hv.energy_j / 3600:.2f} Wh over SoC {s_me:.4f} -> {hv.soc_end:.4f} "
        f"({hv.energy_j / max(s_me - hv.soc_end, 1e-9) / 3600:.1f} Wh per unit SoC, mean V_b "
        f"{hv.mean_voltage_v:.2f} V); P_m ahead {p:.1f} W vs hover {hv.power_w:.1f} W"
    )
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hppc-seed", type=int, default=0)
    ap.add_argument("--validation-seed", type=int, default=2)
    ap.add_argument("--seeds", default="2,3,4,5,6", help="validation seeds for the SoC table")
    ap.add_argument("--training", type=int, default=8, help="training flights (0: skip)")
    ap.add_argument("--particles", type=int, default=12)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    started = time.perf_counter()
    paper = load_vehicle("paper-hexarotor")
    truth = TruthVehicle().battery

    # --- 1. pulse test and identification
    test, ident, secs = identify_truth_pack(args.hppc_seed, HppcSettings())
    b = ident.battery
    st = b.fit_stats
    print(
        f"simulated pulse test of the truth pack ({truth.name}): {test.n_samples} samples over "
        f"{test.time_s[-1] / 3600:.2f} h, {int(np.max(test.step))} steps, ended "
        f"'{test.end_reason}' (cut-off {test.cutoff_v:.2f} V; min measured "
        f"{np.min(test.voltage_v):.3f} V), true charge drawn {test.charge_removed_ah:.4f} Ah; "
        f"simulated and identified in {secs:.1f} s"
    )
    r0_mid = truth.r0_ohm * truth.cells_series
    print(
        f"  identified: Q_B {b.capacity_ah:.4f} Ah (truth {truth.capacity_ah:.4f} Ah, "
        f"{100 * (b.capacity_ah / truth.capacity_ah - 1):+.2f} %), R_i {1000 * b.ecm.r_i_ohm:.2f} "
        f"mOhm, R_d {1000 * b.ecm.r_d_ohm:.2f} mOhm, C_d {b.ecm.c_d_f:.0f} F "
        f"(tau {b.ecm.tau_s:.1f} s), V_nom {b.nominal_voltage_v:.3f} V"
    )
    print(
        f"  truth (pack, mid SoC): R0 {1000 * r0_mid:.1f} mOhm, R1 "
        f"{1000 * truth.r1_ohm * truth.cells_series:.1f} mOhm (tau1 {truth.tau1_s:g} s), R2 "
        f"{1000 * truth.r2_ohm * truth.cells_series:.1f} mOhm (tau2 {truth.tau2_s:g} s), x (1 + "
        f"{truth.low_soc_rise:g} exp(-SoC/{truth.low_soc_scale:g})); paper Table 2: R_i "
        f"{1000 * paper.battery.ecm.r_i_ohm:.1f} mOhm, "
        f"R_d {1000 * paper.battery.ecm.r_d_ohm:.1f} mOhm"
    )
    print(
        f"  terminal voltage, fuzzy-OCV model vs measured: RMSE {1000 * st['rmse_v']:.1f} mV, "
        f"max |error| {1000 * st['max_abs_error_v']:.1f} mV; {st['n_rest_points']} rest points "
        f"(OCV fuzzy fit RMSE {1000 * st['ocv_fuzzy_rmse_v']:.1f} mV)"
    )
    ts = test.true_soc[ident.start_index :]
    e_soc = ident.soc - ts
    print(
        f"  identified SoC axis vs true SoC along the test: max |error| {np.max(np.abs(e_soc)):.4f}"
    )
    rest_true_ocv = truth.cells_series * cell_ocv_v(st["rest_soc"])
    print("  rest points  SoC:  " + " ".join(f"{x:6.3f}" for x in st["rest_soc"]))
    print("               OCV V:" + " ".join(f"{x:6.3f}" for x in st["rest_ocv_v"]))
    print("     truth OCV chart:" + " ".join(f"{x:6.3f}" for x in rest_true_ocv))
    grid = np.array([0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9])
    print(
        "  OCV(SoC) at SoC "
        + "/".join(f"{x:g}" for x in grid)
        + ": identified "
        + "/".join(f"{x:.2f}" for x in b.ocv_of_soc(grid))
        + " V, paper Table 3 "
        + "/".join(f"{x:.2f}" for x in paper.battery.ocv_of_soc(grid))
        + " V, truth "
        + "/".join(f"{x:.2f}" for x in truth.cells_series * cell_ocv_v(grid))
        + " V"
    )
    ident_veh = identified_profile(paper, ident)
    schedules = {
        "paper Exp. 1 (1C, 15 min rests)": HppcSettings(),
        "HPPC pulses 5C/-3.75C, 1C steps": HppcSettings(pulses=True),
        "C/2 steps": HppcSettings(step_current_a=0.5 * truth.capacity_ah),
        "flight current 5C steps": HppcSettings(step_current_a=5.0 * truth.capacity_ah),
    }

    # --- power models
    models: dict[str, VehicleProfile] = {"published": paper}
    if args.training > 0:
        t0 = time.perf_counter()
        flights = training_flights(
            args.training,
            np.random.default_rng(1),
            vehicle=truth_vehicle(paper.name),
            nav=paper.navigation,
        )
        samples, _ = power_samples([f.record for f in flights])
        model = train_power_model(
            samples,
            np.random.default_rng(0),
            settings=TrainingSettings(
                n_particles=args.particles, n_iterations=args.iterations, workers=args.workers
            ),
        )
        print(
            f"\npower model trained on {args.training} simulated flights, PSO {args.particles} x "
            f"{args.iterations} per subsystem, in {time.perf_counter() - t0:.1f} s"
        )
        models["trained"] = dataclasses.replace(paper, power_model=model)

    # --- 3. validation flight
    val, sim = simulate(paper, args.validation_seed)
    rec = val.record
    sl = airborne_slice(rec)
    true_soc = rec["true_soc"][sl]
    t_air = rec["time_s"][sl]
    ahead: MissionAhead = mission_ahead(paper)
    hv = hover_after(sim)
    assert val.true_margin_s is not None
    print(
        f"\nvalidation flight (seed {args.validation_seed}): {val.end_reason} at "
        f"{val.end_time_s:.1f} s, true SoC at landing {true_soc[-1]:.4f}; true margin "
        f"{val.true_margin_s:.1f} s (hover {hv.power_w:.1f} W to {hv.end_condition}; "
        f"re-run here {hv.endurance_s:.1f} s)"
    )
    print("EKF SoC and t_m (Eq. 39, mission segments, paper margin settings) against the truth:")
    results: dict[tuple[str, str], ReplayResult] = {}
    for mname, mveh in models.items():
        for bname, bat in (
            ("paper battery", paper.battery),
            ("identified battery", ident_veh.battery),
        ):
            veh = dataclasses.replace(mveh, battery=bat)
            r = replay_flight(rec, veh, mission=ahead)
            results[(mname, bname)] = r
            print(soc_line(f"{mname} model, {bname}", soc_errors(true_soc, r)))
            print(margin_line("", r.timeline.margin_s, val.true_margin_s))
    for mname in models:
        a = soc_errors(true_soc, results[(mname, "paper battery")])
        c = soc_errors(true_soc, results[(mname, "identified battery")])
        ma = np.mean(
            np.abs(results[(mname, "paper battery")].timeline.margin_s - val.true_margin_s)
        )
        mc = np.mean(
            np.abs(results[(mname, "identified battery")].timeline.margin_s - val.true_margin_s)
        )
        print(
            f"  ratio identified / paper battery ({mname} model): SoC RMSE {c[0] / a[0]:.2f}, "
            f"|SoC error at landing| {abs(c[2]) / abs(a[2]):.2f}, mean |t_m error| "
            f"{mc / ma:.2f} ({mc:.1f} s vs {ma:.1f} s)"
        )

    # --- SoC across seeds (no training needed: the EKF does not use the power model)
    print("\nEKF SoC RMSE across validation flights (paper battery / identified battery):")
    rows = []
    for seed in [int(x) for x in args.seeds.split(",") if x.strip()]:
        v2, _ = simulate(paper, seed)
        ts2 = v2.record["true_soc"][airborne_slice(v2.record)]
        ra = soc_errors(ts2, replay_flight(v2.record, paper))
        rc = soc_errors(ts2, replay_flight(v2.record, ident_veh))
        rows.append((ra[0], rc[0]))
        print(
            f"  seed {seed}: RMSE {ra[0]:.4f} / {rc[0]:.4f}, at landing {ra[2]:+.4f} / {rc[2]:+.4f}"
        )
    arr = np.array(rows)
    print(
        f"  worst RMSE {arr[:, 0].max():.4f} / {arr[:, 1].max():.4f}; median ratio "
        f"{np.median(arr[:, 1] / arr[:, 0]):.2f}"
    )

    # --- test schedule: the 1-RC fit of a 2-RC pack follows the test's time scales
    print("\ntest schedule vs identified 1-RC and EKF on the validation flight:")
    for label, hs in schedules.items():
        t_k, id_k, _ = identify_truth_pack(args.hppc_seed, hs)
        bk = id_k.battery
        err = soc_errors(true_soc, replay_flight(rec, identified_profile(paper, id_k)))
        print(
            f"  {label:<33} ended {t_k.end_reason:<14} Q_B {bk.capacity_ah:.3f} Ah, R_i "
            f"{1000 * bk.ecm.r_i_ohm:4.1f} mOhm, R_d {1000 * bk.ecm.r_d_ohm:4.1f} mOhm, tau "
            f"{bk.ecm.tau_s:5.0f} s, V RMSE {1000 * bk.fit_stats['rmse_v']:4.1f} mV; EKF RMSE "
            f"{err[0]:.4f}, at landing {err[2]:+.4f}"
        )

    # --- 4. ERRATA 8: like-for-like end conditions
    like = MarginSettings(delta_t_max=1.0, v_b_s_v=paper.margin.v_b_s_v, soc_s=0.0)
    print(
        f"\nERRATA 8: t_m with the simulator's end conditions (SoC_s = 0, delta_T,max = 1, "
        f"V_b,s = {like.v_b_s_v:g} V) against the true margin {val.true_margin_s:.1f} s:"
    )
    best = "trained" if "trained" in models else "published"
    for mname in dict.fromkeys([best, "published"]):
        for bname, bat in (
            ("identified battery", ident_veh.battery),
            ("paper battery", paper.battery),
        ):
            veh = dataclasses.replace(models[mname], battery=bat, margin=like)
            r = replay_flight(rec, veh, mission=ahead)
            print(margin_line(f"{mname} model, {bname}", r.timeline.margin_s, val.true_margin_s))
            if bname == "identified battery":
                print("\n".join(decompose(r, t_air, true_soc, veh, hv)))
                # The circuit-based hover time (beyond the paper) at the last waypoint.
                last = -1
                hover_w = float(
                    veh.power_model.power_ahead_w([0.0], [0.0], r.timeline.e_p_smoothed_w[last])[0]
                )
                direct = float(
                    hover_time_to_limit_s(
                        battery=veh.battery, settings=like, soc_start=r.timeline.soc_final[last],
                        power_w=hover_w, v_b_min_v=like.v_b_s_v,
                    )
                )  # fmt: skip
                print(
                    f"    hover on the battery circuit (hover_time_to_limit_s) from the last "
                    f"waypoint: {direct:.1f} s vs true {val.true_margin_s:.1f} s "
                    f"({direct - val.true_margin_s:+.1f} s; Eq. 39 "
                    f"{r.timeline.margin_s[last] - val.true_margin_s:+.1f} s)"
                )
    print(f"\ntotal run time {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
