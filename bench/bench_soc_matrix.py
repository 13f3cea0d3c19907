"""EKF SoC from unknown starts: the test matrix of issue 9, printed as a table.

For every initial true SoC in {1.0, 0.9, 0.8, 0.6, 0.4}, a fresh and an aged truth pack
(85 % capacity, 1.5x resistance, :meth:`app.sim.vehicle.TruthBatteryParams.aged`) and two
battery models - one fitted (``identify_battery``) to a simulated pulse test of *that* pack
(:func:`app.sim.hppc.simulate_hppc`, HPPC pulses, cycler noise) and the paper's - the
42-waypoint validation flight is simulated and replayed (``replay_flight`` with the
mission, the live case) with the initial SoC taken from the first voltage, not given.

Columns: SoC RMSE over the flight, max |error| after 60 s, error at landing, the largest
EKF - coulomb-counting disagreement, the filter's 3-sigma at landing, and the verdicts:
``false NO-GO`` counts waypoints predicted infeasible while the flight completed with a
true margin > 0; ``false GO`` waypoints predicted feasible while it did not.

Run: ``.venv/bin/python bench/bench_soc_matrix.py [--seed 3] [--quick]``.

``--issue18`` (issue 18: SoC from any start, on any pack) flies another matrix: soc0 in
{1.0, 0.8, 0.6, 0.4, 0.25} x {fresh, aged pack (85 % capacity, 1.5x resistance)} on the
project's simulator (the paper hexarotor's truth, the validation flight) and on population
vehicles (:mod:`app.sim.population`, their own 42-waypoint plan), each with a battery fitted
to a pulse test of the *fresh* pack (an aged pack is then a pack weaker than its profile,
untold) and with the paper's profile (rescaled to the pack's cells and rated capacity). It
scores the SoC |error| after 60 s of flight two ways: ``replay`` (``replay_flight``, the SoC
read before take-off) and ``live`` (the online estimator fed from the first sample, after
``--ground-s`` on the ground at rest, as a live link delivers them), and prints the max per
flight, its p90 over flights, and the pack estimates the new code makes. ``--baseline DIR``
runs the same matrix with the code of the checkout in DIR (e.g. ``git worktree add
/tmp/ref-main-soc main``) in a subprocess and prints its figures beside: today's code and
the new in one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# The code under test: this checkout, or the one named by FLIGHTMARGIN_BENCH_CODE (a baseline).
sys.path.insert(
    0, os.environ.get("FLIGHTMARGIN_BENCH_CODE") or str(Path(__file__).resolve().parents[1])
)

from typing import Any

from app.core.battery.identify import identify_battery
from app.core.battery.initial import initial_soc
from app.core.battery.model import BatteryModel
from app.core.battery.pack import rescale_pack, scale_to_pack
from app.core.mission.ahead import MissionAhead
from app.core.mission.parse import parse_mission_text
from app.core.online import OnlineEstimator
from app.core.record import FlightRecord
from app.core.replay import replay_flight
from app.core.vehicle import VehicleProfile
from app.profiles import load_vehicle
from app.sim.hppc import HppcSettings, simulate_hppc
from app.sim.population import PopulationRanges, draw_vehicle, make_simulator
from app.sim.simulator import SimConfig, SimResult, Simulator
from app.sim.training import validation_mission, validation_plan
from app.sim.vehicle import TruthBatteryParams, truth_vehicle
from app.sim.wind import WindSettings

SOC0 = (1.0, 0.9, 0.8, 0.6, 0.4)


@dataclass(frozen=True)
class SocCase:
    soc0: float
    pack: str
    model: str
    rmse: float
    max_after_60s: float
    final_error: float
    ekf_vs_cc_max: float
    three_sigma_final: float
    false_no_go: int
    false_go: int
    n_waypoints: int
    true_margin_s: float | None
    final_margin_s: float
    flight_s: float
    end_reason: str
    flags: str
    within_3_sigma: float


def fitted_battery(pack: TruthBatteryParams, seed: int = 0) -> BatteryModel:
    """Identify the pack from a simulated HPPC test of it, as a user would."""
    test = simulate_hppc(pack, HppcSettings(pulses=True), rng=np.random.default_rng(seed))
    b = identify_battery(test.time_s, test.current_a, test.voltage_v, name="fitted").battery
    return dataclasses.replace(b, cells_series=pack.cells_series)


def fly(pack: TruthBatteryParams, soc0: float, seed: int, vehicle: VehicleProfile) -> SimResult:
    """The validation flight on the truth vehicle with ``pack``, from true SoC ``soc0``."""
    truth = dataclasses.replace(truth_vehicle(vehicle.name), battery=pack)
    rng = np.random.default_rng(seed)
    return Simulator(
        validation_mission(),
        vehicle=truth,
        nav=vehicle.navigation,
        wind=WindSettings.paper(rng),
        rng=rng,
        config=SimConfig(soc0=soc0),
    ).run()


def run_case(res: SimResult, vehicle: VehicleProfile, soc0: float, *, labels: tuple) -> SocCase:
    """Replay one simulated flight with ``vehicle``'s battery model and score the SoC."""
    rec = res.record
    ahead = MissionAhead.from_mission(validation_mission(), vehicle.navigation)
    r = replay_flight(rec, vehicle, mission=ahead)
    air = np.flatnonzero(rec["in_air"] == 1)
    true_soc = rec["true_soc"][air[0] : air[-1] + 1]
    t = r.traces.time_s
    err = r.traces.soc_ekf - true_soc
    late = t - t[0] >= 60.0
    completed = res.mission_complete_time_s is not None and (res.true_margin_s or 0.0) > 0
    infeasible = r.timeline.margin_s < 0
    std = r.traces.soc_std
    return SocCase(
        soc0=soc0,
        pack=labels[0],
        model=labels[1],
        rmse=float(np.sqrt(np.mean(err**2))),
        max_after_60s=float(np.max(np.abs(err[late]))) if late.any() else float("nan"),
        final_error=float(err[-1]),
        ekf_vs_cc_max=r.soc_ekf_vs_cc_max_abs,
        three_sigma_final=float(3 * std[-1]),
        false_no_go=int(np.count_nonzero(infeasible)) if completed else 0,
        false_go=0 if completed else int(np.count_nonzero(~infeasible)),
        n_waypoints=int(r.timeline.time_s.size),
        true_margin_s=res.true_margin_s if res.mission_complete_time_s is not None else None,
        final_margin_s=float(r.timeline.margin_s[-1]),
        flight_s=float(t[-1] - t[0]),
        end_reason=res.end_reason,
        flags=",".join(
            name
            for name, key in (("mismatch", "far from what"), ("ekf-cc", "disagree more"))
            if any(key in w for w in r.warnings)
        )
        or "-",
        within_3_sigma=float(np.mean(np.abs(err) <= 3 * std)),
    )


def matrix(seed: int, soc0s: tuple[float, ...] = SOC0) -> list[SocCase]:
    paper = load_vehicle("paper-hexarotor")
    fresh = TruthBatteryParams()
    cases = []
    for pack_name, pack in (("fresh", fresh), ("aged", fresh.aged())):
        fitted = dataclasses.replace(paper, battery=fitted_battery(pack))
        for soc0 in soc0s:
            res = fly(pack, soc0, seed, paper)
            for model_name, vehicle in (("fitted", fitted), ("paper", paper)):
                cases.append(run_case(res, vehicle, soc0, labels=(pack_name, model_name)))
    return cases


def table(cases: list[SocCase]) -> str:
    head = (
        "| soc0 | pack | model | RMSE | max err after 60 s | err at landing | max EKF-CC | "
        "3 sigma at landing | false NO-GO | false GO | t_m last wp [s] | true margin [s] | "
        "flight | flags | share within 3 sigma |"
    )
    rows = [head, "|" + "---|" * 15]
    for c in cases:
        tm = "-" if c.true_margin_s is None else f"{c.true_margin_s:.0f}"
        rows.append(
            f"| {c.soc0:.1f} | {c.pack} | {c.model} | {c.rmse:.3f} | {c.max_after_60s:.3f} | "
            f"{c.final_error:+.3f} | {c.ekf_vs_cc_max:.3f} | {c.three_sigma_final:.3f} | "
            f"{c.false_no_go}/{c.n_waypoints} | {c.false_go}/{c.n_waypoints} | "
            f"{c.final_margin_s:.0f} | {tm} | {c.flight_s:.0f} s, {c.end_reason} | {c.flags} | "
            f"{100 * c.within_3_sigma:.1f} % |"
        )
    return "\n".join(rows)


# --------------------------------------------------------------------------- issue 18

SOC0_18 = (1.0, 0.8, 0.6, 0.4, 0.25)


def paper_battery_for(pack: TruthBatteryParams, paper: BatteryModel) -> BatteryModel:
    """The paper's profile battery as an operator would set it for ``pack``: its cells and
    its rated (fresh) capacity."""
    b = paper
    if pack.cells_series != b.cells_series:
        b = rescale_pack(b, pack.cells_series, 1)
    k = pack.capacity_ah / b.capacity_ah
    if abs(k - 1.0) > 1e-9:
        ecm = dataclasses.replace(
            b.ecm, c_t_f=b.ecm.c_t_f * k, r_i_ohm=b.ecm.r_i_ohm / k, r_d_ohm=b.ecm.r_d_ohm / k,
            c_d_f=b.ecm.c_d_f * k,
        )  # fmt: skip
        b = dataclasses.replace(b, capacity_ah=pack.capacity_ah, ecm=ecm)
    return b


def fitted_cell_pack(pack: TruthBatteryParams, seed: int) -> BatteryModel:
    """As the population's operators do: one cell tested, fitted and scaled to the pack."""
    cells = pack.cells_series
    cell = dataclasses.replace(
        pack, cells_series=1, nominal_voltage_v=pack.nominal_voltage_v / cells
    )
    test = simulate_hppc(cell, HppcSettings(pulses=True), rng=np.random.default_rng(seed))
    fit = identify_battery(test.time_s, test.current_a, test.voltage_v, name="fitted").battery
    return scale_to_pack(fit, cells, 1, name="fitted")


def live_feed(
    rec: FlightRecord, vehicle: VehicleProfile, ground_s: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """The online estimator fed as live feeds it: from the first sample, after ``ground_s``
    on the ground at rest (rested voltage, the current sensor's offset), the EKF started
    from that first sample. Returns airborne time, EKF SoC, true SoC and the final pack
    estimates (empty for code without them)."""
    rng = np.random.default_rng(seed)
    t = np.asarray(rec["time_s"], dtype=float)
    n0 = round(ground_s * 10)
    ocv0 = float(rec["true_ocv_v"][0])
    tg = t[0] - ground_s + 0.1 * np.arange(n0)
    vg = np.round(ocv0 + rng.normal(0.0, 0.005, n0), 3)
    ig = np.round(0.05 + rng.normal(0.0, 0.02, n0), 2)
    tt = np.concatenate([tg, t])
    vv = np.concatenate([vg, np.asarray(rec["voltage_v"], dtype=float)])
    ii = np.concatenate([ig, np.asarray(rec["current_a"], dtype=float)])
    v_v = np.concatenate([np.zeros(n0), np.asarray(rec["v_v_mps"], dtype=float)])
    v_h = np.concatenate([np.zeros(n0), np.asarray(rec["v_h_mps"], dtype=float)])
    thr = np.concatenate([np.zeros(n0), np.asarray(rec["thrust"], dtype=float)])
    air = np.concatenate([np.zeros(n0), np.asarray(rec["in_air"], dtype=float)]) == 1
    truth = np.concatenate([np.full(n0, float(rec["true_soc"][0])), rec["true_soc"]])
    est = OnlineEstimator(
        vehicle, sample_period_s=0.1, soc0=initial_soc(vehicle.battery, vv[0], ii[0])
    )
    soc = np.empty(tt.size)
    state: Any = None
    for k in range(tt.size):
        ok = bool(np.isfinite(vv[k]) and np.isfinite(ii[k]))
        state = est.update(
            time_s=float(tt[k]), v_v_mps=float(v_v[k]), v_h_mps=float(v_h[k]),
            power_w=float(vv[k] * ii[k]) if ok else 0.0, voltage_v=float(vv[k]),
            current_a=float(ii[k]), thrust=float(thr[k]), battery_valid=ok,
        )  # fmt: skip
        soc[k] = state.soc
    pack: dict[str, Any] = {}
    for key in ("capacity_factor", "capacity_factor_std", "resistance_factor",
                "resistance_factor_std", "pack_weaker"):  # fmt: skip
        if hasattr(state, key):
            val = getattr(state, key)
            pack[key] = bool(val) if isinstance(val, bool | np.bool_) else float(val)
    a = np.flatnonzero(air)
    sl = slice(int(a[0]), int(a[-1]) + 1)
    return tt[sl], soc[sl], truth[sl], pack


def _after_60(t: np.ndarray, err: np.ndarray) -> float:
    late = t - t[0] >= 60.0
    return float(np.max(np.abs(err[late]))) if late.any() else float("nan")


def issue18_flights(
    seed: int, n_population: int, soc0s: tuple[float, ...]
) -> list[tuple[str, str, TruthBatteryParams, Any]]:
    """``(source, pack label, pack, fly(soc0) -> (SimResult, mission))`` of the matrix."""
    paper = load_vehicle("paper-hexarotor")
    out: list[tuple[str, str, TruthBatteryParams, Any]] = []
    fresh = TruthBatteryParams()
    for label, pack in (("fresh", fresh), ("aged", fresh.aged())):
        out.append(
            ("sim", label, pack, lambda s0, p=pack: (fly(p, s0, seed, paper), validation_mission()))
        )
    rng = np.random.default_rng([2026, seed])
    ranges = PopulationRanges(aged_probability=0.0)
    for k in range(n_population):
        pv = draw_vehicle(rng, k, ranges)
        plan = validation_plan(pv.home)
        mission = parse_mission_text(json.dumps(plan), f"pop-{k}-validation.plan")
        base = pv.truth.battery
        for label, pack in (("fresh", base), ("aged", base.aged())):

            def fly_pop(
                s0: float, p: TruthBatteryParams = pack, v: Any = pv, m: Any = mission
            ) -> Any:
                veh = dataclasses.replace(v, truth=dataclasses.replace(v.truth, battery=p))
                r = np.random.default_rng([seed, v.index, round(100 * s0)])
                return make_simulator(veh, m, r, soc0=s0).run(), m

            out.append((f"pop-{k}", label, pack, fly_pop))
    return out


def issue18_matrix(
    seed: int, n_population: int, soc0s: tuple[float, ...], ground_s: float
) -> list[dict[str, Any]]:
    paper = load_vehicle("paper-hexarotor")
    rows: list[dict[str, Any]] = []
    fitted_cache: dict[str, BatteryModel] = {}
    for source, label, pack, fly_fn in issue18_flights(seed, n_population, soc0s):
        fresh_key = source
        if fresh_key not in fitted_cache:  # fitted once, to the fresh pack
            fitted_cache[fresh_key] = fitted_cell_pack(pack, seed)
        models = {
            "fitted": fitted_cache[fresh_key],
            "paper": paper_battery_for(pack if label == "fresh" else fresh_of(pack), paper.battery),
        }
        for soc0 in soc0s:
            res, mission = fly_fn(soc0)
            rec = res.record
            air = np.flatnonzero(rec["in_air"] == 1)
            for model_name, battery in models.items():
                vehicle = dataclasses.replace(paper, battery=battery)
                row: dict[str, Any] = {
                    "source": source, "pack": label, "model": model_name, "soc0": soc0,
                    "flight_s": float(rec["time_s"][air[-1]] - rec["time_s"][air[0]]),
                    "end": res.end_reason,
                }  # fmt: skip
                try:
                    ahead = MissionAhead.from_mission(mission, vehicle.navigation)
                    r = replay_flight(rec, vehicle, mission=ahead)
                    truth = rec["true_soc"][air[0] : air[-1] + 1]
                    tr = r.traces.time_s
                    row["replay_err60"] = _after_60(tr, r.traces.soc_ekf - truth)
                    row["replay_start_err"] = float(r.traces.soc_ekf[0] - truth[0])
                    row["tm_last_wp_s"] = float(r.timeline.margin_s[-1])
                    complete = res.mission_complete_time_s is not None
                    row["true_margin_s"] = float(res.true_margin_s) if complete else float("nan")
                except ValueError as exc:
                    row["replay_err60"], row["replay_error"] = float("nan"), str(exc)
                tl, sl, truth_l, pack_est = live_feed(rec, vehicle, ground_s, seed)
                row["live_err60"] = _after_60(tl, sl - truth_l)
                row["live_max_soc"] = float(np.max(sl))
                row.update(pack_est)
                rows.append(row)
    return rows


def fresh_of(pack: TruthBatteryParams) -> TruthBatteryParams:
    """The pack before ageing (its rated capacity): what an operator sets a profile from."""
    return dataclasses.replace(pack, capacity_ah=pack.capacity_ah / 0.85)


def _p90(x: list[float]) -> float:
    v = np.asarray([a for a in x if np.isfinite(a)], dtype=float)
    return float(np.percentile(v, 90)) if v.size else float("nan")


def issue18_table(rows: list[dict[str, Any]], base: list[dict[str, Any]] | None) -> str:
    """Per (simulator or population) x pack x model: p90 and max over flights of the max
    |SoC error| after 60 s, replay and live, today's beside the new."""

    def group(rs: list[dict[str, Any]], src: str, pack: str, model: str) -> list[dict[str, Any]]:
        return [r for r in rs if (r["source"] == "sim") == (src == "sim") and r["pack"] == pack
                and r["model"] == model]  # fmt: skip

    head = ("| vehicles | pack | model | flights | replay p90 / max, today | replay p90 / max, new "
            "| live p90 / max, today | live p90 / max, new | capacity factor (new) | "
            "resistance factor (new) | pack_weaker (new) |")  # fmt: skip
    out = [head, "|" + "---|" * 11]
    margins: list[str] = []
    for src in ("sim", "population"):
        for pack in ("fresh", "aged"):
            for model in ("fitted", "paper"):
                new = group(rows, src, pack, model)
                old = group(base, src, pack, model) if base else []
                if not new:
                    continue

                def pm(rs: list[dict[str, Any]], key: str) -> str:
                    vals = [r[key] for r in rs if np.isfinite(r.get(key, np.nan))]
                    return "-" if not vals else f"{_p90(vals):.3f} / {max(vals):.3f}"

                for label, rs in (("today", old), ("new", new)):
                    err = [r["tm_last_wp_s"] - r["true_margin_s"] for r in rs
                           if np.isfinite(r.get("true_margin_s", np.nan))]  # fmt: skip
                    if err:
                        margins.append(
                            f"| {src} | {pack} | {model} | {label} | {len(err)} | "
                            f"{np.median(err):+.0f} | {max(err):+.0f} |"
                        )
                cf = [r["capacity_factor"] for r in new if "capacity_factor" in r]
                rf = [r["resistance_factor"] for r in new if "resistance_factor" in r]
                weak = [r["pack_weaker"] for r in new if "pack_weaker" in r]
                out.append(
                    f"| {src} | {pack} | {model} | {len(new)} | {pm(old, 'replay_err60')} | "
                    f"{pm(new, 'replay_err60')} | {pm(old, 'live_err60')} | "
                    f"{pm(new, 'live_err60')} | "
                    + (
                        f"{np.nanmedian(cf):.2f} ({np.nanmin(cf):.2f}-{np.nanmax(cf):.2f})"
                        if cf
                        else "-"
                    )
                    + " | "
                    + (
                        f"{np.nanmedian(rf):.2f} ({np.nanmin(rf):.2f}-{np.nanmax(rf):.2f})"
                        if rf
                        else "-"
                    )
                    + " | "
                    + (f"{sum(weak)}/{len(weak)}" if weak else "-")
                    + " |"
                )
    if margins:
        out += [
            "",
            "t_m at the last waypoint minus the true margin (completed flights; + optimistic):",
            "",
            "| vehicles | pack | model | code | flights | median [s] | max [s] |",
            "|---|---|---|---|---|---|---|",
            *margins,
        ]
    return "\n".join(out)


def issue18_main(args: argparse.Namespace) -> None:
    t0 = time.perf_counter()
    soc0s = (0.8, 0.4) if args.quick else SOC0_18
    if args.child:
        rows = issue18_matrix(args.seed, args.population, soc0s, args.ground_s)
        print(json.dumps(rows))
        return
    base = None
    if args.baseline:
        env = dict(os.environ, FLIGHTMARGIN_BENCH_CODE=str(Path(args.baseline).resolve()),
                   PYTHONPATH=str(Path(args.baseline).resolve()))  # fmt: skip
        cmd = [sys.executable, __file__, "--issue18", "--child", "--seed", str(args.seed),
               "--population", str(args.population), "--ground-s", str(args.ground_s)]  # fmt: skip
        if args.quick:
            cmd.append("--quick")
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        base = json.loads(done.stdout.strip().splitlines()[-1])
    rows = issue18_matrix(args.seed, args.population, soc0s, args.ground_s)
    if args.json_out:
        Path(args.json_out).write_text(json.dumps({"new": rows, "today": base}, indent=1))
    print(issue18_table(rows, base))
    print(f"\n{len(rows)} cases; {time.perf_counter() - t0:.0f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="soc0 0.8 and 0.4 only")
    ap.add_argument("--issue18", action="store_true", help="the matrix of issue 18 (docstring)")
    ap.add_argument("--population", type=int, default=2, help="population vehicles (--issue18)")
    ap.add_argument("--ground-s", type=float, default=20.0, help="rest before take-off, live feed")
    ap.add_argument("--baseline", metavar="DIR", help="checkout of today's code to run beside")
    ap.add_argument("--json-out", metavar="PATH", help="write every case as JSON")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.issue18:
        issue18_main(args)
        return
    t0 = time.perf_counter()
    cases = matrix(args.seed, (0.8, 0.4) if args.quick else SOC0)
    print(table(cases))
    fitted = [c for c in cases if c.model == "fitted"]
    paper = [c for c in cases if c.model == "paper"]
    print(
        f"\nfitted model: worst RMSE {max(c.rmse for c in fitted):.3f} (aim 0.02), worst "
        f"|err| after 60 s {max(c.max_after_60s for c in fitted):.3f} (aim 0.03); "
        f"paper model: false NO-GO in {sum(c.false_no_go > 0 for c in paper)} of {len(paper)} "
        f"flights; {time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
