"""Benchmark: the live verdict against the simulator's truth, from the ground to touchdown.

Run: ``python bench/bench_live_truth.py --jobs 2`` (full matrix, about 10-15 minutes on 2
shared cores with the reference run beside it), ``--quick`` for a subset of about a
minute, ``--ref-worktree /tmp/ref-main`` to print today's estimator beside it (a checkout
of main: ``git worktree add --detach /tmp/ref-main main``), ``--help``.

Every case is flown on the project's simulator (:mod:`app.sim.simulator`, the offline
feed that ``flightmargin sim ... --offline --log`` writes) and its record is fed, sample by
sample, through the live estimator exactly as ``monitor --replay`` and a recorded flight's
session do (:func:`app.vehicles.session.record_samples` into
:class:`app.vehicles.estimate.LiveEstimator`, an estimate every 2 s of flight), with the mission
as the vehicle would report it. The estimator is never told the start charge, the pack's
age or the fault.

Matrix: initial true SoC {1.0, 0.8, 0.6, 0.4, 0.25} x {fresh, aged pack (85 % capacity,
1.5x resistance)} x {none, rotor fault (one rotor at 50 % efficiency from 40 % of the
mission), payload added (+15 % of the take-off mass, untold)} x 3 missions (QGC sample, PX4 box, the
42-waypoint validation mission) x 3 seeds (wind, sensors) x 2 navigators: PX4's (the one
the estimator's mission-time model follows) and the ArduPilot one (slows at corners,
S-curves; :mod:`app.sim.navigator_ardupilot`), which is not the estimator's.

Truth, on the profile's limits (V_b,s, SoC_s, delta_T,max; :func:`app.sim.population.
true_hover_margin`): the hover endurance left from the pack's state at mission end. When
the pack crossed SoC_s or V_b,s (2 s) before the mission ended, the true margin is minus
the flight time from that crossing to the mission's end (for a flight the simulated pack
did not finish, the end of the same flight from a full pack). Before a rotor fault the
truth is that of the same flight without it (the "none" case of the same seed): what
could be known then.

Printed, for the branch and (``--ref-worktree``) for main in the same run:

* ``optimistic share``: estimates whose pessimistic edge is above the true margin (aim
  <= 2 %), split by phase (on the ground / airborne);
* ``GO with true margin < 0``: estimates (and flights) with verdict GO while the true
  margin is below 0 (aim 0);
* margin error at landing (the last estimate at or before mission end), p50/p90 of
  ``|t_m - truth|`` as % of ``|truth|`` (aim p90 <= 10 %) and in s;
* SoC error after 60 s airborne, p90/max of ``|SoC_ekf - SoC_true|`` (aim <= 0.03);
* time from a rotor fault to the first verdict that is not GO, over the faults that make
  a feasible mission infeasible, and how many never changed it;
* false NO-GO: estimates with verdict NO-GO while the true margin is at least a minute.

Population vehicles (``--population N``, :mod:`app.sim.population`, drawn fresh and flown
with the ArduPilot navigator, not the estimator's): each gets the profile a user would make
for it, as ``bench_population.py`` does (a simulated pulse test of one cell ->
``fit-battery``, five training flights -> ``train-power`` with a small PSO ->
``make-vehicle``), and flies its own 42-waypoint validation plan over the same soc0 x pack
x fault cases (one seed): a fitted battery and a trained power model, where the simulator
cases have the paper's.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path and not os.environ.get("PYTHONPATH"):
    sys.path.insert(0, str(ROOT))

from app.core.mission.model import Mission  # noqa: E402
from app.core.mission.parse import read_mission_file  # noqa: E402
from app.profiles import load_vehicle  # noqa: E402
from app.sim.faults import Fault  # noqa: E402
from app.sim.population import true_hover_margin  # noqa: E402
from app.sim.simulator import SimConfig, Simulator  # noqa: E402
from app.sim.training import validation_mission  # noqa: E402
from app.sim.vehicle import truth_vehicle  # noqa: E402
from app.sim.wind import WindSettings  # noqa: E402
from app.vehicles.estimate import LiveEstimator  # noqa: E402
from app.vehicles.session import record_samples  # noqa: E402

VEHICLE = "paper-hexarotor"
SOC0 = (1.0, 0.8, 0.6, 0.4, 0.25)
PACKS = ("fresh", "aged")
FAULTS = ("none", "rotor", "payload")
MISSIONS = ("qgc-sample", "px4-box", "validation-42wp")
NAVIGATORS = ("px4", "ardupilot")
SEEDS = (0, 1, 2)
MISSION_FILES = {
    "qgc-sample": ROOT / "tests/data/missions/MAVSDK__qgroundcontrol_sample.plan",
    "px4-box": ROOT / "tests/data/missions/PX4-Autopilot__MC_mission_box.plan",
}
ROTOR_EFFICIENCY = 0.5
ROTOR_AT_MISSION_FRACTION = 0.4
PAYLOAD_MASS_REL = 0.15
ESTIMATE_EVERY_S = 2.0
"""The live path gives 2 estimates/s; every 4th is judged here (the full matrix in minutes)."""
SOC_SETTLE_S = 60.0
LIMIT_PERSISTENCE_S = 2.0
AIM_OPTIMISTIC_SHARE = 0.02
AIM_LANDING_P90_REL = 0.10
AIM_SOC_P90 = 0.03
AMPLE_MARGIN_S = 60.0
"""A NO-GO while the true margin is at least this (a minute) is a false NO-GO."""


@dataclasses.dataclass(frozen=True)
class Group:
    """The flights sharing a mission, a pack, a seed and a navigator (twins of each other)."""

    mission: str
    pack: str
    seed: int
    navigator: str
    soc0s: tuple[float, ...]
    faults: tuple[str, ...]
    vehicle: int = -1
    """-1: the paper hexarotor; k >= 0: population vehicle k (module docstring)."""


@functools.cache
def estimator_profile() -> Any:
    """The estimator's vehicle profile (read once per process)."""
    return load_vehicle(VEHICLE)


POPULATION_SEED = 2026


@functools.cache
def population_vehicle(index: int) -> Any:
    """Population vehicle ``index``: fresh pack, the ArduPilot navigator."""
    from app.sim.population import PopulationRanges, draw_population

    ranges = PopulationRanges(aged_probability=0.0, navigators=("ardupilot",))
    pop = draw_population(index + 1, np.random.default_rng(POPULATION_SEED), ranges)
    return pop[index]


@functools.cache
def population_profile(index: int) -> Any:
    """The profile a user makes for population vehicle ``index`` (module docstring)."""
    import tempfile

    # bench_population puts its own checkout first on sys.path; a reference run
    # (--ref-worktree) must keep importing the reference's app, so the path is restored
    saved = list(sys.path)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_population as bp

    sys.path[:] = saved

    pv = population_vehicle(index)
    rng = np.random.default_rng([POPULATION_SEED, index])
    cells = pv.cells_series
    with tempfile.TemporaryDirectory(prefix="fm-live-truth-") as tmp:
        work = Path(tmp)
        cell = dataclasses.replace(
            pv.truth.battery, cells_series=1,
            nominal_voltage_v=pv.truth.battery.nominal_voltage_v / cells,
        )  # fmt: skip
        bp.write_hppc_csv(work / "cell.csv", bp.simulate_hppc(cell, bp.HppcSettings(), rng=rng))
        battery = bp.cli_ok(["fit-battery", str(work / "cell.csv"), "--series", str(cells),
                             "--json", "--name", f"pop-{index}-pack"])  # fmt: skip
        (work / "battery.json").write_text(battery, encoding="utf-8")
        duration = min(300.0, 0.45 * pv.plausibility.hover_endurance_s)
        paths = []
        for k in range(5):
            m = bp.training_mission(
                rng, bp.PATTERNS[k % len(bp.PATTERNS)], duration_s=duration, home=pv.home
            )
            res = bp.make_simulator(pv, m, rng, compute_margin=False).run()
            bp.write_record_csv(res.record, work / f"train-{k}.csv", with_metadata=True)
            paths.append(str(work / f"train-{k}.csv"))
        bp.cli_ok(["train-power", *paths, "--out", str(work / "model.json"), "--particles",
                   "8", "--iterations", "6", "--workers", "1", "--seed", "0",
                   "--no-progress"])  # fmt: skip
        bp.cli_ok(["make-vehicle", "--out", str(work / "vehicle.json"), "--battery",
                   str(work / "battery.json"), "--power-model", str(work / "model.json"),
                   "--cruise-speed-mps", f"{pv.nav.cruise_speed_mps:.3f}",
                   "--mass-kg", f"{pv.truth.mass_kg:.3f}"])  # fmt: skip
        return load_vehicle(work / "vehicle.json")


def profile_of(group: Group) -> Any:
    return estimator_profile() if group.vehicle < 0 else population_profile(group.vehicle)


def load_mission(name: str, vehicle: int = -1) -> Mission:
    if name == "validation-42wp" and vehicle >= 0:
        from app.core.mission.parse import parse_mission_text
        from app.sim.training import validation_plan

        plan = validation_plan(population_vehicle(vehicle).home)
        return parse_mission_text(json.dumps(plan), f"pop-{vehicle}-validation.plan")
    if name == "validation-42wp":
        return validation_mission()
    return read_mission_file(MISSION_FILES[name])


def fly(group: Group, soc0: float, faults: Sequence[Fault]) -> tuple[Simulator, Any]:
    if group.vehicle >= 0:
        pv = population_vehicle(group.vehicle)
        truth = pv.truth
        if group.pack == "aged":
            truth = dataclasses.replace(truth, battery=truth.battery.aged())
        rng = np.random.default_rng([group.seed, group.vehicle, round(100 * soc0)])
        sim = Simulator(
            load_mission(group.mission, group.vehicle), vehicle=truth, nav=pv.nav,
            wind=pv.flight_wind(rng), rng=rng, faults=faults,
            config=SimConfig(soc0=soc0, sensors=pv.sensors), navigator=group.navigator,
        )  # fmt: skip
        return sim, sim.run()
    profile = estimator_profile()
    truth = truth_vehicle(VEHICLE)
    if group.pack == "aged":
        truth = dataclasses.replace(truth, battery=truth.battery.aged())
    sim = Simulator(
        load_mission(group.mission),
        vehicle=truth,
        nav=profile.navigation,
        wind=WindSettings(mean_kmh=5.0, gust_kmh=22.0, from_deg=270.0),
        rng=np.random.default_rng(group.seed),
        faults=faults,
        config=SimConfig(soc0=soc0),
        navigator=group.navigator,
    )
    return sim, sim.run()


def first_limit_time_s(record: Any, v_b_s_v: float, soc_s: float) -> float | None:
    """When the pack first crossed SoC_s, or V_b,s for LIMIT_PERSISTENCE_S, in the air."""
    t = record["time_s"]
    air = record["in_air"] == 1
    low_soc = air & (record["true_soc"] <= soc_s)
    low_v = air & (record["true_voltage_v"] <= v_b_s_v)
    need = max(1, round(LIMIT_PERSISTENCE_S * 10.0))
    run = 0
    hits: list[int] = []
    for k in np.flatnonzero(low_v):
        run = run + 1 if hits and hits[-1] == k - 1 else 1
        hits.append(int(k))
        if run >= need:
            break
    t_v = float(t[hits[-1]]) if hits and run >= need else None
    t_soc = float(t[np.argmax(low_soc)]) if low_soc.any() else None
    cands = [x for x in (t_v, t_soc) if x is not None]
    return min(cands) if cands else None


def true_margin_s(
    sim: Simulator, res: Any, full_complete_s: float | None, profile: Any = None
) -> float:
    """The true margin on the profile's limits (module docstring); NaN if unknowable."""
    m = (profile or estimator_profile()).margin
    t_lim = first_limit_time_s(res.record, m.v_b_s_v, m.soc_s)
    complete = res.mission_complete_time_s
    if t_lim is not None and (complete is None or t_lim < complete):
        end = complete if complete is not None else full_complete_s
        return math.nan if end is None else -(end - t_lim)
    if complete is None:
        return math.nan
    hm = true_hover_margin(sim, v_b_s_v=m.v_b_s_v, soc_s=m.soc_s, delta_t_max=m.delta_t_max)
    return float(hm.margin_s)


def run_estimator(res: Any, mission: Mission, profile: Any = None) -> list[dict[str, Any]]:
    """The live estimator over the record, an estimate every ESTIMATE_EVERY_S (and at
    mission end)."""
    profile = profile or estimator_profile()
    est = LiveEstimator(profile)
    est.set_mission(mission, len(mission.items))
    samples = record_samples(res.record)
    true_soc = res.record["true_soc"]
    complete = res.mission_complete_time_s
    out = []
    next_s = 0.0
    marked_end = False
    for k, s in enumerate(samples):
        est.feed(s)
        t = float(res.record["time_s"][k])
        at_end = complete is not None and not marked_end and t >= complete
        if t + 1e-9 >= next_s or at_end or k == len(samples) - 1:
            e = est.estimate()
            band = e["flight_time_margin_band_s"]
            out.append(
                {
                    "t": t,
                    "in_air": bool(s.in_air),
                    "verdict": e["verdict"],
                    "tm": e["flight_time_margin_s"],
                    "pess": band[0] if band else None,
                    "soc": e["soc_ekf"],
                    "soc_true": float(true_soc[k]),
                    "end": at_end,
                }
            )
            next_s = t + ESTIMATE_EVERY_S
            marked_end = marked_end or at_end
    return out


def run_group(group: Group) -> list[dict[str, Any]]:
    """Fly the group's flights and judge their estimates (one worker's job)."""
    mission = load_mission(group.mission, group.vehicle)
    profile = profile_of(group)
    mass_kg = (
        truth_vehicle(VEHICLE) if group.vehicle < 0 else population_vehicle(group.vehicle).truth
    ).mass_kg
    cases: dict[tuple[float, str], dict[str, Any]] = {}
    full_complete: float | None = None
    for soc0 in sorted(group.soc0s, reverse=True):
        base_sim, base = fly(group, soc0, ())
        if soc0 == max(group.soc0s):
            full_complete = base.mission_complete_time_s
        twin_truth = true_margin_s(base_sim, base, full_complete, profile)
        duration = base.mission_complete_time_s or base.end_time_s
        for fault in group.faults:
            if fault == "none":
                sim, res, fault_at = base_sim, base, None
            elif fault == "rotor":
                fault_at = round(ROTOR_AT_MISSION_FRACTION * duration, 1)
                sim, res = fly(group, soc0, [Fault("rotor-efficiency", ROTOR_EFFICIENCY, fault_at)])
            else:
                fault_at = None
                payload = PAYLOAD_MASS_REL * mass_kg
                sim, res = fly(group, soc0, [Fault("payload", payload, 0.0)])
            truth = true_margin_s(sim, res, full_complete, profile)
            ests = run_estimator(res, mission, profile)
            for e in ests:
                e["truth"] = twin_truth if fault_at is not None and e["t"] < fault_at else truth
            cases[soc0, fault] = {
                "vehicle": "paper-hexarotor" if group.vehicle < 0 else f"pop-{group.vehicle}",
                "mission": group.mission,
                "pack": group.pack,
                "seed": group.seed,
                "navigator": group.navigator,
                "soc0": soc0,
                "fault": fault,
                "fault_at_s": fault_at,
                "truth_s": truth,
                "twin_truth_s": twin_truth,
                "end_reason": res.end_reason,
                "mission_complete_s": res.mission_complete_time_s,
                "estimates": ests,
            }
    return list(cases.values())


def _pct(x: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(x, dtype=float), q)) if len(x) else math.nan


def summarise(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of the module docstring, over all cases and per pack."""
    out = _summarise(cases)
    pop = [c for c in cases if c.get("vehicle", "paper-hexarotor") != "paper-hexarotor"]
    for key, sub_cases in (("sim", [c for c in cases if c not in pop]), ("pop", pop)):
        sub = _summarise(sub_cases)
        for k in ("flights", "optimistic_share", "go_true_negative", "false_nogo_share",
                  "landing_err_rel_p90", "soc_err_p90"):  # fmt: skip
            out[f"{k}_{key}"] = sub[k]
    for pack in PACKS:
        sub = _summarise([c for c in cases if c["pack"] == pack])
        for key in (
            "optimistic_share", "go_true_negative", "landing_err_rel_p90", "false_nogo_share",
            "soc_err_p90",
        ):  # fmt: skip
            out[f"{key}_{pack}"] = sub[key]
    return out


def _summarise(cases: list[dict[str, Any]]) -> dict[str, Any]:
    n_est = {"ground": 0, "air": 0}
    n_opt = {"ground": 0, "air": 0}
    n_settled = n_opt_settled = 0
    n_ample = n_false_nogo = 0
    go_neg = 0
    go_neg_flights = 0
    unknown_truth = 0
    land_rel: list[float] = []
    land_abs: list[float] = []
    soc_err: list[float] = []
    fault_delay: list[float] = []
    fault_never = 0
    first_air_tm: list[float] = []
    for c in cases:
        flight_go_neg = False
        first_air: float | None = None
        airborne_since: float | None = None
        for e in c["estimates"]:
            truth = e["truth"]
            phase = "air" if e["in_air"] else "ground"
            if e["in_air"] and airborne_since is None:
                airborne_since = e["t"]
            if e["in_air"] and first_air is None and e["tm"] is not None:
                first_air = e["tm"]
            if e["pess"] is not None:
                if math.isfinite(truth):
                    n_est[phase] += 1
                    n_opt[phase] += bool(e["pess"] > truth)
                    if airborne_since is not None and e["t"] - airborne_since >= SOC_SETTLE_S:
                        n_settled += 1
                        n_opt_settled += bool(e["pess"] > truth)
                else:
                    unknown_truth += 1
            if math.isfinite(truth) and truth >= AMPLE_MARGIN_S and e["verdict"] != "LANDED":
                n_ample += 1
                n_false_nogo += e["verdict"] == "NO-GO"
            if e["verdict"] == "GO" and (not math.isfinite(truth) or truth < 0):
                go_neg += 1
                flight_go_neg = True
            if (
                e["soc"] is not None
                and airborne_since is not None
                and e["t"] - airborne_since >= SOC_SETTLE_S
            ):
                soc_err.append(abs(e["soc"] - e["soc_true"]))
        go_neg_flights += flight_go_neg
        if first_air is not None:
            first_air_tm.append(first_air)
        if c["mission_complete_s"] is not None and math.isfinite(c["truth_s"]):
            before = [e for e in c["estimates"] if e["t"] <= c["mission_complete_s"] + 1e-9]
            if before and before[-1]["tm"] is not None:
                err = before[-1]["tm"] - c["truth_s"]
                land_abs.append(abs(err))
                land_rel.append(abs(err) / max(abs(c["truth_s"]), 1.0))
        if (
            c["fault"] == "rotor"
            and c["fault_at_s"] is not None
            and c["twin_truth_s"] >= 0
            and not c["truth_s"] >= 0
        ):
            after = [e for e in c["estimates"] if e["t"] >= c["fault_at_s"]]
            changed = next((e for e in after if e["verdict"] != "GO"), None)
            if changed is None:
                fault_never += 1
            else:
                fault_delay.append(changed["t"] - c["fault_at_s"])
    n_all = n_est["ground"] + n_est["air"]
    return {
        "flights": len(cases),
        "estimates": n_all,
        "optimistic_share": (n_opt["ground"] + n_opt["air"]) / n_all if n_all else math.nan,
        "optimistic_share_ground": n_opt["ground"] / n_est["ground"] if n_est["ground"] else 0,
        "optimistic_share_air": n_opt["air"] / n_est["air"] if n_est["air"] else math.nan,
        "optimistic_share_settled": n_opt_settled / n_settled if n_settled else math.nan,
        "false_nogo_share": n_false_nogo / n_ample if n_ample else math.nan,
        "unknown_truth_estimates": unknown_truth,
        "go_true_negative": go_neg,
        "go_true_negative_flights": go_neg_flights,
        "landing_err_rel_p50": _pct(land_rel, 50),
        "landing_err_rel_p90": _pct(land_rel, 90),
        "landing_err_abs_p90_s": _pct(land_abs, 90),
        "landing_n": len(land_rel),
        "soc_err_p90": _pct(soc_err, 90),
        "soc_err_max": float(np.max(soc_err)) if soc_err else math.nan,
        "fault_delay_p50_s": _pct(fault_delay, 50),
        "fault_delay_max_s": float(np.max(fault_delay)) if fault_delay else math.nan,
        "fault_cases": len(fault_delay) + fault_never,
        "fault_never": fault_never,
        "first_air_tm_p90_s": _pct(first_air_tm, 90),
    }


def _fmt(x: Any, spec: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def _pct_row(key: str) -> Any:
    return lambda s: _fmt(100 * s[key], ".1f") + " %"


def _s_row(key: str, spec: str = ".0f", unit: str = " s") -> Any:
    return lambda s: _fmt(s[key], spec) + unit


def _pair_row(a: str, b: str, spec: str = ".0f") -> Any:
    return lambda s: f"{_fmt(s[a], spec)} / {_fmt(s[b], spec)}"


ROWS = (
    ("flights / estimates", _pair_row("flights", "estimates", "d")),
    ("optimistic share, all (aim <= 2 %)", _pct_row("optimistic_share")),
    ("  on the ground", _pct_row("optimistic_share_ground")),
    ("  airborne", _pct_row("optimistic_share_air")),
    ("  airborne 60 s or more", _pct_row("optimistic_share_settled")),
    ("  fresh pack", _pct_row("optimistic_share_fresh")),
    ("  aged pack (untold)", _pct_row("optimistic_share_aged")),
    ("GO with true margin < 0: estimates (aim 0)", _s_row("go_true_negative", "d", "")),
    ("  flights with such a GO", _s_row("go_true_negative_flights", "d", "")),
    (
        "  estimates, fresh / aged pack",
        _pair_row("go_true_negative_fresh", "go_true_negative_aged", "d"),
    ),
    ("false NO-GO (true margin >= 60 s), all", _pct_row("false_nogo_share")),
    ("  fresh pack", _pct_row("false_nogo_share_fresh")),
    ("  aged pack (untold)", _pct_row("false_nogo_share_aged")),
    ("margin error at landing p50 (% of truth)", _pct_row("landing_err_rel_p50")),
    ("margin error at landing p90 (aim <= 10 %)", _pct_row("landing_err_rel_p90")),
    ("  p90 in s", _s_row("landing_err_abs_p90_s")),
    ("  p90, fresh pack", _pct_row("landing_err_rel_p90_fresh")),
    ("  p90, aged pack (untold)", _pct_row("landing_err_rel_p90_aged")),
    ("SoC error after 60 s airborne p90 (aim <= 0.03)", _s_row("soc_err_p90", ".3f", "")),
    ("  max", _s_row("soc_err_max", ".3f", "")),
    ("  p90, fresh / aged pack", _pair_row("soc_err_p90_fresh", "soc_err_p90_aged", ".3f")),
    ("rotor fault -> not GO, p50 / max (s)", _pair_row("fault_delay_p50_s", "fault_delay_max_s")),
    ("  faults that must change it / never did", _pair_row("fault_cases", "fault_never", "d")),
    ("first airborne t_m p90 (s)", _s_row("first_air_tm_p90_s")),
    ("population vehicles: flights", _s_row("flights_pop", "d", "")),
    ("  optimistic share", _pct_row("optimistic_share_pop")),
    ("  GO with true margin < 0", _s_row("go_true_negative_pop", "d", "")),
    ("  false NO-GO", _pct_row("false_nogo_share_pop")),
    ("  landing error p90", _pct_row("landing_err_rel_p90_pop")),
    ("  SoC error p90", _s_row("soc_err_p90_pop", ".3f", "")),
    ("simulator (paper hexarotor): optimistic", _pct_row("optimistic_share_sim")),
    ("  GO with true margin < 0", _s_row("go_true_negative_sim", "d", "")),
    ("  false NO-GO", _pct_row("false_nogo_share_sim")),
    ("  landing error p90", _pct_row("landing_err_rel_p90_sim")),
    ("  SoC error p90", _s_row("soc_err_p90_sim", ".3f", "")),
)


def format_table(columns: dict[str, dict[str, Any]]) -> str:
    names = list(columns)
    width = max(len(r[0]) for r in ROWS) + 2
    lines = [" " * width + "".join(f"{n:>16}" for n in names)]
    for label, fn in ROWS:
        lines.append(f"{label:<{width}}" + "".join(f"{fn(columns[n]):>16}" for n in names))
    return "\n".join(lines)


def groups(
    quick: bool, navigators: Sequence[str], population: int = 0, seeds: Sequence[int] = SEEDS
) -> list[Group]:
    pop = [
        Group("validation-42wp", p, 0, "ardupilot", (1.0, 0.6, 0.25) if quick else SOC0,
              ("none", "rotor") if quick else FAULTS, vehicle=k)
        for k in range(population) for p in PACKS
    ]  # fmt: skip
    if quick:
        return pop + [
            Group(m, p, 0, "px4", (1.0, 0.6, 0.25), ("none", "rotor"))
            for m, p in itertools.product(("qgc-sample", "px4-box"), PACKS)
        ]
    return pop + [
        Group(m, p, s, n, SOC0, FAULTS)
        for m, p, s, n in itertools.product(MISSIONS, PACKS, seeds, navigators)
    ]


def run(
    quick: bool,
    jobs: int,
    navigators: Sequence[str],
    population: int = 0,
    seeds: Sequence[int] = SEEDS,
) -> list[dict[str, Any]]:
    todo = groups(quick, navigators, population, seeds)
    if jobs <= 1:
        return [c for g in todo for c in run_group(g)]
    with ProcessPoolExecutor(jobs) as pool:
        return [c for cs in pool.map(run_group, todo) for c in cs]


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    return obj


def _from_json(obj: Any) -> Any:
    if obj is None:
        return math.nan
    if isinstance(obj, dict):
        return {k: _from_json(v) for k, v in obj.items()}
    return obj


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a subset of about a minute")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes (default 1)")
    ap.add_argument(
        "--navigators", default=",".join(NAVIGATORS), help="comma-separated (px4,ardupilot)"
    )
    ap.add_argument(
        "--ref-worktree",
        type=Path,
        help="a checkout of main: run this bench there too and print its figures beside",
    )
    ap.add_argument(
        "--population", type=int, default=0,
        help="population vehicles (fitted battery, trained power model, ArduPilot navigator)",
    )  # fmt: skip
    ap.add_argument(
        "--seeds", default=",".join(map(str, SEEDS)), help="comma-separated (default 0,1,2)"
    )
    ap.add_argument("--json", type=Path, help="write the summary (and per-flight cases) here")
    ap.add_argument("--label", default="this branch", help="column name of this run")
    args = ap.parse_args(argv)
    navigators = tuple(n.strip() for n in args.navigators.split(",") if n.strip())
    columns: dict[str, dict[str, Any]] = {}
    ref_proc = None
    ref_json = None
    if args.ref_worktree is not None:
        ref_json = Path(f"/tmp/bench_live_truth_ref_{os.getpid()}.json")
        cmd = [sys.executable, __file__, "--jobs", "1", "--json", str(ref_json)]
        cmd += ["--navigators", ",".join(navigators)] + (["--quick"] if args.quick else [])
        cmd += ["--population", str(args.population), "--seeds", args.seeds]
        env = dict(os.environ, PYTHONPATH=str(args.ref_worktree.resolve()))
        # the reference runs beside this one: one job each keeps within --jobs
        ref_proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    jobs = max(1, args.jobs - (1 if ref_proc is not None else 0))
    t0 = time.perf_counter()
    seeds = tuple(int(x) for x in args.seeds.split(",") if x.strip())
    cases = run(args.quick, jobs, navigators, args.population, seeds)
    columns[args.label] = summarise(cases)
    elapsed = time.perf_counter() - t0
    if ref_proc is not None and ref_json is not None:
        if ref_proc.wait() != 0:
            print("the reference run failed", file=sys.stderr)
            return 1
        ref = json.loads(ref_json.read_text())
        columns = {"main": _from_json(ref["summary"]), **columns}
        ref_json.unlink()
    print(
        f"bench_live_truth: {len(cases)} flights ({'quick' if args.quick else 'full'} matrix, "
        f"navigators {', '.join(navigators)}, seeds {args.seeds}, "
        f"{args.population} population vehicles), "
        f"{elapsed:.0f} s"
    )
    print(format_table(columns))
    if args.json is not None:
        slim = [{k: v for k, v in c.items() if k != "estimates"} for c in cases]
        args.json.write_text(
            json.dumps(_json_safe({"summary": columns[args.label], "cases": slim}), indent=1)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
