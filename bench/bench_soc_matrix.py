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
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.battery.identify import identify_battery
from app.core.battery.model import BatteryModel
from app.core.mission.ahead import MissionAhead
from app.core.replay import replay_flight
from app.core.vehicle import VehicleProfile
from app.profiles import load_vehicle
from app.sim.hppc import HppcSettings, simulate_hppc
from app.sim.simulator import SimConfig, SimResult, Simulator
from app.sim.training import validation_mission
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="soc0 0.8 and 0.4 only")
    args = ap.parse_args()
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
