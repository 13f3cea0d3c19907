"""Flight time on a navigator the prediction does not know: fitted model and in-flight correction.

For each simulated navigator (PX4-like, ArduPilot-like), train flights (random corner
missions) fit a flight model (``fit_flight_model``); held-out flights (other corner
missions and the 42-waypoint validation mission, other wind) are then predicted

* before take-off: mission time by the PX4-like default profile and by the fitted model;
* in flight (replay with the mission, the live case): max / mean ``|E_R - E^_R| / P_m``
  over the waypoints, with the default profile and with the fitted one, each without and
  with the in-flight time correction (``app.core.mission.timing``).

The vehicle profile is the simulator's own (paper-hexarotor), so the power model is the
same in every column and the differences are the time's.

Run: ``.venv/bin/python bench/bench_flight_time.py [--train 5] [--test 4]``
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from app.core.mission.flight_model import FlightLog, fit_flight_model
from app.core.mission.legs import plan_legs
from app.core.mission.profile import velocity_profile
from app.core.replay import MissionAhead, ReplaySettings, replay_flight
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, Simulator
from app.sim.survey import corner_mission
from app.sim.training import validation_mission
from app.sim.vehicle import TruthVehicle
from app.sim.wind import WindSettings


def fly(mission, navigator: str, seed: int):
    sim = Simulator(
        mission,
        vehicle=TruthVehicle(),
        nav=load_vehicle("paper-hexarotor").navigation,
        wind=WindSettings(mean_kmh=5.0, gust_kmh=15.0, from_deg=float(seed * 37 % 360)),
        rng=np.random.default_rng(seed),
        config=SimConfig(compute_margin=False),
        navigator=navigator,
    )
    return sim.run()


def ahead(mission, vehicle) -> MissionAhead:
    nav = vehicle.navigation
    prof = velocity_profile(plan_legs(mission, nav), nav, vehicle.flight_model)
    return MissionAhead(prof.v_v_mps, prof.v_h_mps, prof.duration_s, prof.item_index)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=int, default=5)
    ap.add_argument("--test", type=int, default=3, help="held-out corner missions (+ validation)")
    args = ap.parse_args()
    base = load_vehicle("paper-hexarotor")
    nav = base.navigation
    t0 = time.perf_counter()
    for navigator in ("ardupilot", "px4"):
        train = []
        for k in range(args.train):
            m = corner_mission(np.random.default_rng(1000 + k))
            train.append(FlightLog(fly(m, navigator, k).record, plan_legs(m, nav), 1))
        model = fit_flight_model(train, nav)
        fitted = dataclasses.replace(base, flight_model=model)
        print(
            f"\n== navigator {navigator}: model from {args.train} flights, time error claimed "
            f"{100 * model.time_error_rel:.1f} %"
        )
        print(
            f"{'mission':<22} {'flown s':>8} {'default':>8} {'fitted':>8} | "
            "replay max / mean |E_R - E^_R| / P_m [s]: default  default+corr  fitted  fitted+corr"
        )
        tests = [
            (f"corner-{k}", corner_mission(np.random.default_rng(2000 + k)))
            for k in range(args.test)
        ]
        tests.append(("validation-42wp", validation_mission()))
        agg: dict[str, list[tuple[float, float]]] = {}
        t_err: dict[str, list[float]] = {"default": [], "fitted": []}
        for j, (name, m) in enumerate(tests):
            res = fly(m, navigator, 500 + j)
            rec = res.record
            air = rec["time_s"][rec["in_air"] == 1]
            flown = float(air[-1] - air[0])
            legs = plan_legs(m, nav)
            p_def = velocity_profile(legs, nav).total_time_s
            p_fit = velocity_profile(legs, nav, model).total_time_s
            t_err["default"].append((p_def - flown) / flown)
            t_err["fitted"].append((p_fit - flown) / flown)
            cells = []
            for label, veh in (("default", base), ("fitted", fitted)):
                for corr in (False, True):
                    r = replay_flight(
                        rec, veh, settings=ReplaySettings(correct_time=corr), mission=ahead(m, veh)
                    )
                    key = label + ("+corr" if corr else "")
                    agg.setdefault(key, []).append((r.max_abs_error_s, r.mean_abs_error_s))
                    cells.append(f"{r.max_abs_error_s:5.1f}/{r.mean_abs_error_s:5.1f}")
            print(
                f"{name:<22} {flown:8.1f} {100 * t_err['default'][-1]:+7.1f}% "
                f"{100 * t_err['fitted'][-1]:+7.1f}% | " + "  ".join(cells)
            )
        print(
            f"{'mean |time error|':<22} {'':>8} {100 * np.mean(np.abs(t_err['default'])):7.1f}% "
            f"{100 * np.mean(np.abs(t_err['fitted'])):7.1f}%"
        )
        for key, vals in agg.items():
            a = np.asarray(vals)
            print(
                f"  replay {key:<14} max over flights {a[:, 0].max():6.1f} s, median of max "
                f"{np.median(a[:, 0]):6.1f} s, mean of mean {a[:, 1].mean():6.1f} s"
            )
    print(f"\n(wall {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
