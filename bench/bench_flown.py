"""What a flight report calls "flown", against the truth, and the calibration on the M100.

1. ``margin``: the margin left at landing (:func:`app.core.flown.flown_summary`: coulomb
   counting to touchdown, then a hover on the profile's battery circuit at the flight's hover
   power) against the simulator's true hover endurance at mission end, on 3 missions x start
   SoC {1, 0.8, 0.6} x 2 seeds x {fresh, aged pack untold}; beside it the linear-energy
   baseline ``(SoC_landing - SoC_s) E_T / P_hover`` (Eq. (39)'s form) and the same flown
   margin at the power model's hover power.
2. ``m100``: the pre-flight prediction of M100 flights uploaded as history
   (:func:`app.services.flights.history_from_log`) with the paper's hexarotor rescaled to the
   M100's pack, judged against what was flown (:func:`app.services.flights.compare`); beside
   it the baseline "the other flights' mean measured power x the predicted mission time".

    python bench/bench_flown.py [margin|m100|all]
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.core.battery.initial import initial_soc_at  # noqa: E402
from app.core.flown import flown_summary  # noqa: E402
from app.core.mission.parse import read_mission_file  # noqa: E402
from app.core.vehicle import NavigationLimits  # noqa: E402
from app.profiles import load_vehicle  # noqa: E402
from app.services.flights import compare, flown_of, history_from_log, prediction_of  # noqa: E402
from app.services.vehicles import compose_vehicle  # noqa: E402
from app.sim.simulator import SimConfig, Simulator  # noqa: E402
from app.sim.training import validation_mission  # noqa: E402
from app.sim.vehicle import TruthVehicle, truth_vehicle  # noqa: E402
from app.sim.wind import WindSettings  # noqa: E402

MISSIONS = ROOT / "tests" / "data" / "missions"
M100 = ROOT.parent / "shared" / "data" / "flights" / "cmu-m100"


def bench_margin() -> None:
    veh = load_vehicle("paper-hexarotor")
    missions = {
        "qgc-sample": read_mission_file(MISSIONS / "MAVSDK__qgroundcontrol_sample.plan"),
        "box": read_mission_file(MISSIONS / "PX4-Autopilot__MC_mission_box.plan"),
        "validation": validation_mission(),
    }
    rows = []
    for mname, mission in missions.items():
        for pack in ("fresh", "aged"):
            for soc0 in (1.0, 0.8, 0.6):
                for seed in (1, 2):
                    tv = (
                        TruthVehicle() if pack == "fresh" else truth_vehicle("paper-hexarotor-aged")
                    )
                    sim = Simulator(mission, vehicle=tv, nav=NavigationLimits(),
                                    wind=WindSettings(), rng=np.random.default_rng(seed),
                                    config=SimConfig(soc0=soc0))  # fmt: skip
                    res = sim.run()
                    if res.true_margin_s is None:  # the battery ended the flight first
                        continue
                    r = res.record
                    ok = r.valid["voltage_v"] & r.valid["current_a"]
                    air = np.flatnonzero(r["in_air"] == 1)
                    v = np.where(ok, r["voltage_v"], np.nan)
                    i = np.where(ok, r["current_a"], np.nan)
                    s0 = initial_soc_at(veh.battery, r["time_s"], v, i, at_index=int(air[0])).soc
                    common = dict(time_s=r["time_s"], voltage_v=r["voltage_v"],
                                  current_a=r["current_a"], battery_valid=ok,
                                  in_air=r["in_air"] == 1, soc0=s0)  # fmt: skip
                    f = flown_summary(veh, **common, v_v_mps=r["v_v_mps"], v_h_mps=r["v_h_mps"])
                    g = flown_summary(veh, **common)  # the power model's hover
                    assert f is not None and g is not None
                    base = (max(f.soc_landing - veh.margin.soc_s, 0) * veh.battery.energy_total_j
                            / f.hover_power_w)  # fmt: skip
                    rows.append((mname, pack, soc0, seed, res.true_margin_s, f.margin_left_s,
                                 g.margin_left_s, base))  # fmt: skip
    print(f"{'mission':11} {'pack':5} {'soc0':>4} {'seed':>4} {'truth s':>8} {'flown s':>8} "
          f"{'model-hover s':>13} {'baseline s':>10}")  # fmt: skip
    for x in rows:
        print(f"{x[0]:11} {x[1]:5} {x[2]:4.1f} {x[3]:4d} {x[4]:8.1f} {x[5]:8.1f} {x[6]:13.1f} "
              f"{x[7]:10.1f}")  # fmt: skip
    for pack in ("fresh", "aged"):
        sel = [x for x in rows if x[1] == pack]
        print(
            f"{pack} pack, {len(sel)} flights: |error| of the true margin, median / p90, optimistic"
        )
        for name, col in (("flown", 5), ("flown at the model's hover", 6), ("baseline", 7)):
            rel = np.array([(x[col] - x[4]) / x[4] for x in sel])
            med, p90 = 100 * np.median(abs(rel)), 100 * np.percentile(abs(rel), 90)
            print(f"  {name:28} {med:5.1f} % / {p90:5.1f} %  {int(np.sum(rel > 0))} of {len(sel)}")


def bench_m100() -> None:
    params = {r["flight"]: r for r in csv.DictReader(open(M100 / "parameters.csv"))}
    veh = compose_vehicle(
        base=load_vehicle("paper-hexarotor"), battery=None, power_model=None, cells_series=6,
        cells_parallel=None, capacity_ah=4.5, delta_t_max=None, v_b_s_v=None, soc_s=None,
        cruise_speed_mps=None, mass_kg=3.4, name="m100-like", battery_label="built-in",
        power_model_label="built-in",
    ).vehicle  # fmt: skip
    rows = []
    for n in ("10", "12", "93", "108", "150", "170"):
        path = M100 / f"{n}.csv.gz"
        pay = float(params[n]["payload"]) / 1000
        h = history_from_log(veh, path.name, path, payload_kg=pay)
        r = h.record
        ok = r.valid["voltage_v"] & r.valid["current_a"]
        samples = {"time_s": list(r["time_s"]), "voltage_v": list(r["voltage_v"]),
                   "current_a": list(r["current_a"]), "battery_valid": list(ok),
                   "in_air": list(r["in_air"] == 1), "v_v_mps": list(r["v_v_mps"]),
                   "v_h_mps": list(r["v_h_mps"])}  # fmt: skip
        fl = flown_of(veh, samples, soc0=h.report.soc0)
        assert fl is not None
        pred = prediction_of(h.report.to_json())
        rows.append((n, pay, compare(pred, fl), fl, pred))
    pm = np.array([x[3].mean_power_w for x in rows])
    for k, (n, pay, c, fl, pred) in enumerate(rows):
        base = np.delete(pm, k).mean() * pred["mission_time_s"]
        print(f"flight {n:>4} payload {pay:.1f} kg: E_R {c['energy']['error_pct']:+6.1f} % "
              f"({c['energy']['side']}, in band {c['energy']['inside_band']}), time "
              f"{c['time']['error_pct']:+5.1f} %, t_m {c['margin']['error_s']:+7.1f} s; baseline E "
              f"{100 * (base - fl.energy_j) / fl.energy_j:+6.1f} %")  # fmt: skip


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "all"
    if what in ("margin", "all"):
        bench_margin()
    if what in ("m100", "all"):
        bench_m100()
