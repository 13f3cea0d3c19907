"""Benchmark: FlightMargin on a population of simulated vehicles it has never seen (issue 9).

Run: ``python bench/bench_population.py`` (6-10 minutes on 2 shared cores;
``--quick`` for a smoke run of about a minute; ``--help``).

For every vehicle drawn by :func:`app.sim.population.draw_population` (mass, payload, drag,
propellers, motor and ESC efficiency, pack size, cells in series, ageing, power-module
calibration, site altitude, wind climate, navigation limits), the bench runs the workflow
a user runs, through the ``flightmargin`` command line itself (in-process, files in a
temporary directory), so it measures whatever those commands do on the branch it runs on:

1. a simulated pulse test of one cell of the vehicle's pack (:func:`app.sim.hppc.simulate_hppc`,
   cycler accuracy) -> ``flightmargin fit-battery CELL.csv --series S --json``;
2. ``--flights`` simulated training flights (the training patterns of
   :mod:`app.sim.training`, the site's wind) -> ``flightmargin train-power`` (small PSO,
   ``--paper-pso`` for the paper's 30 x 100);
3. ``flightmargin make-vehicle --battery --power-model --cruise-speed-mps --mass-kg``
   (what an operator knows: the cruise speed set in the autopilot and the take-off mass);
4. held-out validation flights on missions that training never saw - the 42-waypoint
   validation mission moved to the vehicle's site (full pack), one random survey planned
   to 45-95 % of the pack's nominal hover endurance (the go/no-go cases) and random waypoint
   missions (speeds, altitudes, holds; RTL or land), from a state of charge drawn in [0.4, 1] -
   each judged by ``flightmargin evaluate MISSION --soc0 S0 --json`` (the operator is told
   the true start charge) and ``flightmargin replay FLIGHT --mission MISSION --json``
   (the estimator is *not* told it: the EKF starts from the first voltage).

Truth (:mod:`app.sim.population`): the simulator's own electrical energy from take-off to
landing, and the true hover margin - from the pack's state at mission end, hover in the
mean wind until the first of the profile's limits (V_b,s, SoC_s, delta_T,max).

Baselines, fitted on the same training flights (the same in-flight samples,
:func:`app.logs.training.power_samples`): constant power (the mean) and a linear regression
of power on (v_v, v_h, v_h^2). They predict the energy of the same velocity profile
(``evaluate``'s segments, so they share FlightMargin's navigation model), and t_m the way
``evaluate`` does with the profile's battery and limits: on the battery circuit
(:func:`app.core.margin.circuit_flight_time_margin`, the hover at the baseline's power at
rest) where the core has it, else Eqs. (34)-(39). Their band is ``bias +/- 1.96 sd`` of the
per-flight mean power error of leave-one-flight-out fits, and their verdict is taken at its
pessimistic edge, as ``evaluate``'s. In flight they predict the remaining segments at each
waypoint, with no correction. A false NO-GO is also counted among missions whose true
margin is at least ``AMPLE_MARGIN_S`` (a minute).

Figures over held-out cases: pre-flight t_m error (median, p90, max of the signed error in s
and in % of the true margin; optimistic = predicted > true), in-flight
max |E_R - E^_R| / P_m per flight (median, p90, max), EKF SoC error from an unknown start
(beside coulomb counting from the same first voltage), coverage of the stated E_R and t_m
bands and their width, and go/no-go outcomes (a GO for a mission the vehicle cannot
finish within its limits is a false GO). Nothing here is tuned to the simulator: the
ranges are component data and the bench only measures.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.cli import main as flightmargin
from app.core.margin import flight_time_margin

try:  # the circuit margin (issue 9); absent on older branches
    from app.core.margin import circuit_flight_time_margin
except ImportError:  # pragma: no cover
    circuit_flight_time_margin = None  # type: ignore[assignment]
from app.core.mission.parse import mission_to_native, read_mission_file
from app.core.record import FlightRecord
from app.logs.csv_record import write_record_csv
from app.logs.training import power_samples
from app.profiles import load_vehicle
from app.sim.hppc import HppcSettings, simulate_hppc, write_hppc_csv
from app.sim.population import (
    PopulationRanges,
    PopulationVehicle,
    airborne_energy_j,
    available_navigators,
    draw_population,
    make_simulator,
    random_waypoint_mission,
    true_hover_margin,
)
from app.sim.training import PATTERNS, training_mission, validation_plan

AIM_TM_P90_PCT = 15.0
AIM_INFLIGHT_P90_S = 7.0
AIM_INFLIGHT_MEDIAN_S = 3.5
AIM_COVERAGE = 0.90
BAND_K = 1.96
SOC_SETTLE_S = 60.0
AMPLE_MARGIN_S = 60.0
"""A true margin of at least a minute of hover is ample: a NO-GO there is a false alarm
whatever the band's width; below it a NO-GO at the pessimistic edge is the band working."""
METHODS = ("flightmargin", "constant", "linear")


@dataclasses.dataclass(frozen=True)
class BenchSettings:
    """What one run does (the command-line options)."""

    vehicles: int = 6
    flights: int = 5
    validation: int = 5
    particles: int = 8
    iterations: int = 6
    seed: int = 2026
    jobs: int = 1
    train_duration_s: float = 300.0
    keep_dir: str | None = None
    navigators: tuple[str, ...] | None = None  # None: every navigator the simulator has


# --------------------------------------------------------------------------- the CLI


def cli(argv: Sequence[str]) -> tuple[int, str, str]:
    """Run ``flightmargin ARGV`` in this process; returns (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = flightmargin(list(argv))
    return status, out.getvalue(), err.getvalue()


def cli_ok(argv: Sequence[str], *, ok: Sequence[int] = (0,)) -> str:
    status, out, err = cli(argv)
    if status not in ok:
        raise RuntimeError(f"flightmargin {' '.join(argv)} exited {status}: {err.strip()}")
    return out


def cli_has(command: str, flag: str | None = None) -> bool:
    """Whether ``flightmargin COMMAND`` exists (and takes ``flag``) on this branch."""
    from app import cli as cli_package

    try:
        parser = cli_package.build_parser([command])
    except TypeError:  # a CLI that builds every command's parser at once
        parser = cli_package.build_parser()  # type: ignore[call-arg]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices.get(command)
            if sub is None:
                return False
            return flag is None or any(flag in a.option_strings for a in sub._actions)
    return False


# --------------------------------------------------------------------------- baselines


@dataclasses.dataclass(frozen=True, eq=False)
class Baseline:
    """A power model in closed form: ``P = features(v_v, v_h) . coef``, with its band in W."""

    name: str
    coef: np.ndarray
    band_w: tuple[float, float]

    @staticmethod
    def features(name: str, v_v: np.ndarray, v_h: np.ndarray) -> np.ndarray:
        v_v, v_h = np.asarray(v_v, dtype=float), np.asarray(v_h, dtype=float)
        one = np.ones_like(v_h)
        if name == "constant":
            return one[:, None]
        return np.column_stack([one, v_v, v_h, v_h * v_h])

    def power_w(self, v_v: np.ndarray, v_h: np.ndarray) -> np.ndarray:
        return np.asarray(self.features(self.name, v_v, v_h) @ self.coef)

    def to_dict(self) -> dict[str, Any]:
        return {"coef": self.coef.tolist(), "band_w": list(self.band_w)}


def fit_baseline(name: str, records: Sequence[FlightRecord]) -> Baseline:
    """Fit on the in-flight samples of ``records``; band from leave-one-flight-out fits."""
    samples, _ = power_samples(records)

    def fit(mask: np.ndarray) -> np.ndarray:
        x = Baseline.features(name, samples.v_v_mps[mask], samples.v_h_mps[mask])
        return np.linalg.lstsq(x, samples.power_w[mask], rcond=None)[0]

    everything = np.ones(len(samples), dtype=bool)
    coef = fit(everything)
    # Held-out flights, not samples: a flight's error is mostly one slow offset (wind, the
    # pack's state), which is what the band has to cover over a mission.
    per_record = np.concatenate(
        [np.full(int(power_samples([r])[0].power_w.size), k) for k, r in enumerate(records)]
    )
    errors = []
    for k in range(len(records)):
        held = per_record == k
        if held.all() or not held.any():
            continue
        c = fit(~held)
        x = Baseline.features(name, samples.v_v_mps[held], samples.v_h_mps[held])
        errors.append(float(np.mean(samples.power_w[held] - x @ c)))
    e = np.asarray(errors)
    bias = float(np.mean(e)) if e.size else 0.0
    sd = float(np.std(e, ddof=1)) if e.size > 1 else float(abs(bias))
    band = (min(0.0, bias - BAND_K * sd), max(0.0, bias + BAND_K * sd))
    return Baseline(name=name, coef=coef, band_w=band)


def baseline_preflight(
    base: Baseline, segments: list[dict[str, Any]], profile: Any, soc0: float
) -> dict[str, Any]:
    """E_R, t_m and their bands for ``evaluate``'s segments.

    t_m the way ``evaluate`` computes it on this branch, so that only the power model
    differs: on the battery circuit (:func:`app.core.margin.circuit_flight_time_margin`,
    the mission at P_m then a hover at the baseline's power at rest) when the core has it,
    with the band's power offset on every instant; Eq. (39) beside it (``t_m_eq39_s``).
    """
    vv = np.array([s["v_v_mps"] for s in segments])
    vh = np.array([s["v_h_mps"] for s in segments])
    dur = np.array([s["duration_s"] for s in segments])
    t_total = float(np.sum(dur))
    e_r = float(np.sum(base.power_w(vv, vh) * dur))
    lo, hi = e_r + base.band_w[0] * t_total, e_r + base.band_w[1] * t_total
    energies = np.array([hi, e_r, lo])
    alpha = profile.thrust_voltage_alpha
    res = flight_time_margin(
        battery=profile.battery,
        settings=profile.margin,
        soc0=soc0,
        energy_required_j=energies,
        mean_power_w=np.maximum(energies / t_total, 1e-6),
        alpha=None if alpha is None else np.asarray(alpha, dtype=float),
    )
    tm = res.flight_time_margin_s
    out = {
        "energy_j": e_r,
        "energy_band_j": [lo, hi],
        "t_m_s": float(tm[1]),
        "t_m_band_s": [float(tm[0]), float(tm[2])],
        "t_m_eq39_s": float(tm[1]),
        "feasible": bool(res.feasible[1]),
        "feasible_pessimistic": bool(res.feasible[0]),
    }
    if circuit_flight_time_margin is not None:
        offsets = np.array([base.band_w[1], 0.0, base.band_w[0]])
        p_m = e_r / t_total
        hover = float(base.power_w(np.zeros(1), np.zeros(1))[0])
        c = circuit_flight_time_margin(
            battery=profile.battery,
            settings=profile.margin,
            soc0=soc0,
            energy_required_j=energies,
            mean_power_w=np.maximum(p_m + offsets, 1e-6),
            hover_power_w=np.maximum(hover + offsets, 1e-6),
            v_b_min_v=res.v_b_min_v,
        )
        ct = c.flight_time_margin_s
        out.update(
            t_m_s=float(ct[1]),
            t_m_band_s=[float(ct[0]), float(ct[2])],
            feasible=bool(ct[0] >= 0),  # the verdict at the pessimistic edge, as evaluate's
            feasible_pessimistic=bool(ct[0] >= 0),
        )
    return out


def baseline_inflight(
    base: Baseline,
    segments: list[dict[str, Any]],
    timeline: list[dict[str, Any]],
    p_m: float,
    seq_offset: int,
) -> float:
    """max |E_R - E^_R| / P_m over the replay's waypoints, remaining segments predicted."""
    item = np.array([s["item_index"] for s in segments])
    energy = base.power_w(
        np.array([s["v_v_mps"] for s in segments]), np.array([s["v_h_mps"] for s in segments])
    ) * np.array([s["duration_s"] for s in segments])
    errs = []
    for row in timeline:
        ahead = item >= row["mission_seq"] + seq_offset
        errs.append((row["energy_measured_j"] - float(np.sum(energy[ahead]))) / p_m)
    return float(np.max(np.abs(errs))) if errs else math.nan


# --------------------------------------------------------------------------- one vehicle


def _write_mission(path: Path, mission_dict: dict[str, Any]) -> Any:
    path.write_text(json.dumps(mission_dict, indent=1) + "\n", encoding="utf-8")
    return read_mission_file(path)


def run_vehicle(vehicle: PopulationVehicle, settings: BenchSettings) -> dict[str, Any]:
    """The whole workflow for one vehicle; returns its cases (JSON-ready)."""
    started = time.perf_counter()
    rng = np.random.default_rng([settings.seed, vehicle.index])
    truth = vehicle.truth
    cells = vehicle.cells_series
    with contextlib.ExitStack() as stack:
        if settings.keep_dir:
            work = Path(settings.keep_dir) / f"vehicle-{vehicle.index:03d}"
            work.mkdir(parents=True, exist_ok=True)
        else:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="fm-pop-")))
        timings: dict[str, float] = {}

        # 1. pulse test of one cell, fitted and scaled to the pack as a user does
        t0 = time.perf_counter()
        cell = dataclasses.replace(
            truth.battery, cells_series=1, nominal_voltage_v=truth.battery.nominal_voltage_v / cells
        )
        test = simulate_hppc(cell, HppcSettings(), rng=rng)
        write_hppc_csv(work / "cell-hppc.csv", test)
        battery_json = cli_ok(
            [
                "fit-battery",
                str(work / "cell-hppc.csv"),
                "--series",
                str(cells),
                "--json",
                "--name",
                f"pop-{vehicle.index}-pack",
            ]
        )
        (work / "battery.json").write_text(battery_json, encoding="utf-8")
        timings["battery_s"] = time.perf_counter() - t0

        # 2. training flights and the power model
        t0 = time.perf_counter()
        duration = min(settings.train_duration_s, 0.45 * vehicle.plausibility.hover_endurance_s)
        train_records, train_paths = [], []
        for k in range(settings.flights):
            mission = training_mission(
                rng, PATTERNS[k % len(PATTERNS)], duration_s=duration, home=vehicle.home
            )
            # The mission file too: what a flight-time model learns from beside the log.
            mission = _write_mission(work / f"train-{k}-mission.json", mission_to_native(mission))
            res = make_simulator(vehicle, mission, rng, compute_margin=False).run()
            path = work / f"train-{k}.csv"
            write_record_csv(res.record, path, with_metadata=True)
            train_records.append(res.record)
            train_paths.append(str(path))
        timings["training_flights_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        train_out = cli_ok(
            [
                "train-power",
                *train_paths,
                "--out",
                str(work / "model.json"),
                "--particles",
                str(settings.particles),
                "--iterations",
                str(settings.iterations),
                "--workers",
                "1",
                "--seed",
                "0",
                "--no-progress",
            ]
        )
        timings["train_power_s"] = time.perf_counter() - t0
        baselines = {name: fit_baseline(name, train_records) for name in ("constant", "linear")}

        # 3. the vehicle profile
        profile_path = work / "vehicle.json"
        cli_ok(
            [
                "make-vehicle",
                "--out",
                str(profile_path),
                "--battery",
                str(work / "battery.json"),
                "--power-model",
                str(work / "model.json"),
                "--cruise-speed-mps",
                f"{vehicle.nav.cruise_speed_mps:.3f}",
                "--mass-kg",
                f"{truth.mass_kg:.3f}",
            ]
        )
        # 3b. the vehicle's flight-time model from its training logs, when the CLI has one
        flight_model = cli_has("fit-flight") and cli_has("make-vehicle", "--flight-model")
        flight_model_error = None
        if flight_model:
            t0 = time.perf_counter()
            missions = [a for k in range(settings.flights)
                        for a in ("--mission", str(work / f"train-{k}-mission.json"))]  # fmt: skip
            with_flight = work / "vehicle-flight.json"
            try:
                cli_ok(["fit-flight", *train_paths, *missions, "--vehicle", str(profile_path),
                        "--out", str(work / "flight.json")])  # fmt: skip
                cli_ok(["make-vehicle", "--from", str(profile_path), "--flight-model",
                        str(work / "flight.json"), "--out", str(with_flight)])  # fmt: skip
                profile_path = with_flight
            except RuntimeError as exc:
                # A user would fly on without one: measured, and reported.
                flight_model, flight_model_error = False, str(exc)
            timings["fit_flight_s"] = time.perf_counter() - t0
        profile = load_vehicle(profile_path)
        limits = profile.margin

        # 4. held-out validation flights
        cases = []
        t0 = time.perf_counter()
        for j in range(settings.validation):
            if j == 0:
                mission_path = work / "val-0-validation-42wp.plan"
                mission = _write_mission(mission_path, validation_plan(vehicle.home))
                soc0, kind = 1.0, "validation-42wp"
            else:
                # Flight 1 is a survey planned to the pack (nominal time 45-95 % of the
                # usable hover endurance): near the limit is where a go/no-go matters.
                long = j == 1
                mission_path = work / f"val-{j}-random{'-long' if long else ''}.json"
                soc0 = float(rng.uniform(0.4, 1.0))
                usable_s = vehicle.plausibility.hover_endurance_s * max(soc0 - 0.1, 0.0)
                drawn = random_waypoint_mission(
                    rng,
                    vehicle.home,
                    leg_m=(50.0, 180.0) if long else (20.0, 130.0),
                    duration_s=float(rng.uniform(0.45, 0.95)) * usable_s if long else None,
                    cruise_speed_mps=vehicle.nav.cruise_speed_mps,
                    source=mission_path.name,
                )
                mission = _write_mission(mission_path, mission_to_native(drawn))
                kind = "random-long" if long else "random-waypoints"
            sim = make_simulator(vehicle, mission, rng, soc0=soc0)
            res = sim.run()
            flight_path = work / f"val-{j}.csv"
            write_record_csv(res.record, flight_path, with_metadata=True)
            hover = true_hover_margin(
                sim, v_b_s_v=limits.v_b_s_v, soc_s=limits.soc_s, delta_t_max=limits.delta_t_max
            )
            completed = res.mission_complete_time_s is not None
            true_e = airborne_energy_j(res.record)
            # Feasible for the truth: the mission ends, and within the profile's limits.
            truth_feasible = completed and hover.limit != "not_completed" and hover.margin_s > 0

            ev = json.loads(
                cli_ok(
                    [
                        "evaluate",
                        str(mission_path),
                        "--vehicle",
                        str(profile_path),
                        "--soc0",
                        f"{soc0:.6f}",
                        "--json",
                    ],
                    ok=(0, 1),
                )
            )
            rp = json.loads(
                cli_ok(
                    [
                        "replay",
                        str(flight_path),
                        "--vehicle",
                        str(profile_path),
                        "--mission",
                        str(mission_path),
                        "--json",
                    ]
                )
            )
            rec = res.record
            t_rec, soc_true = rec["time_s"], rec["true_soc"]
            tl = rp["timeline"]
            t_wp = np.array([row["time_s"] for row in tl])
            soc_t = np.interp(t_wp, t_rec, soc_true)
            ekf = np.array([row["soc_ekf"] for row in tl], dtype=float) - soc_t
            cc = np.array([row["soc_cc"] for row in tl], dtype=float) - soc_t
            t_takeoff = float(t_rec[np.flatnonzero(rec["in_air"] == 1)[0]])
            late = t_wp - t_takeoff >= SOC_SETTLE_S
            margins_in_flight = np.array(
                [np.nan if row["margin_s"] is None else row["margin_s"] for row in tl], dtype=float
            )
            offset = _seq_offset(rec)
            seg = ev["segments"]
            case: dict[str, Any] = {
                "vehicle": vehicle.index,
                "navigator": vehicle.navigator,
                "flight": j,
                "mission": kind,
                "soc0": soc0,
                "end_reason": res.end_reason,
                "completed": completed,
                "flight_time_s": res.end_time_s,
                "truth": {
                    "energy_j": true_e,
                    "energy_measured_j": _measured_airborne_energy_j(res.record),
                    "t_m_s": hover.margin_s,
                    "t_m_limit": hover.limit,
                    "hover_power_w": hover.hover_power_w,
                    "soc_end_of_mission": hover.soc_start,
                    "sim_margin_to_cutoff_s": res.true_margin_s,
                    "feasible": truth_feasible,
                    "mission_time_s": (
                        None if not completed else float(res.mission_complete_time_s or 0.0)
                    ),
                },
                "flightmargin": {
                    "energy_j": ev["energy_required_j"],
                    "energy_band_j": ev["energy_required_band_j"],
                    "t_m_s": ev["flight_time_margin_s"],
                    "t_m_band_s": ev["flight_time_margin_band_s"],
                    "hover_on_circuit_s": ev["extra_hover_time_direct_s"],
                    "hover_power_w": ev["hover_power_w"],
                    "t_m_eq39_s": ev.get("flight_time_margin_eq39_s"),
                    "t_m_band_sources_s": ev.get("flight_time_margin_sources_s"),
                    "mission_time_s": ev["mission_time_s"],
                    "feasible": bool(ev["feasible"]),
                    "feasible_pessimistic": _pessimistic_go(ev),
                    "band_method": ev["band_method"],
                    "inflight_max_s": rp["max_abs_error_s"],
                    "inflight_mean_s": rp["mean_abs_error_s"],
                    "inflight_t_m_max_abs_error_s": (
                        float(np.nanmax(np.abs(margins_in_flight - hover.margin_s)))
                        if completed and np.isfinite(hover.margin_s)
                        else None
                    ),
                    "inflight_false_nogo": bool(
                        truth_feasible and np.nanmin(margins_in_flight) < 0
                    ),
                    # how steady the answer is: GO/NO-GO changes between successive
                    # waypoints, and the median |change| of t_m from one to the next
                    "inflight_verdict_changes": _verdict_changes(margins_in_flight),
                    "inflight_t_m_step_s": _median_step(margins_in_flight),
                    "replay_warnings": rp.get("warnings", []),
                },
                "soc": {
                    "start_estimate": rp["soc"]["soc0"],
                    "ekf_rmse": _rms(ekf),
                    "ekf_max_abs_after_60s": _max_abs(ekf[late]),
                    "ekf_final": float(ekf[-1]) if ekf.size else None,
                    "cc_rmse": _rms(cc),
                    "cc_max_abs_after_60s": _max_abs(cc[late]),
                    "n_points": int(ekf.size),
                },
            }
            for name, base in baselines.items():
                pre = baseline_preflight(base, seg, profile, soc0)
                pre["inflight_max_s"] = baseline_inflight(
                    base, seg, tl, float(rp["mean_power_w"]), offset
                )
                case[name] = pre
            cases.append(case)
        timings["validation_s"] = time.perf_counter() - t0
    return {
        "vehicle": vehicle.summary(),
        "profile": {
            "flight_model": flight_model,
            "flight_model_error": flight_model_error,
            "battery_capacity_ah": profile.battery.capacity_ah,
            "r_i_ohm": profile.battery.ecm.r_i_ohm,
            "hover_power_w": float(profile.power_model.power_ahead_w(0.0, 0.0, 0.0)[0]),
            "clusters": [
                profile.power_model.subsystem1.n_clusters,
                profile.power_model.subsystem2.n_clusters,
            ],
            "train_power_output": train_out.strip().splitlines()[-12:],
        },
        "baselines": {k: b.to_dict() for k, b in baselines.items()},
        "cases": cases,
        "timings_s": {**timings, "total": time.perf_counter() - started},
    }


def _measured_airborne_energy_j(record: FlightRecord) -> float:
    """The power module's energy (``power_w``) from take-off to landing, for reference."""
    air = np.flatnonzero(record["in_air"] == 1)
    sl = slice(int(air[0]), int(air[-1]) + 1)
    t, p = record["time_s"][sl], record["power_w"][sl]
    return float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)))


def _seq_offset(record: FlightRecord) -> int:
    """``item_index - mission_seq`` as replay reads it (the module may move; PX4 otherwise)."""
    try:
        from app.core.replay import mission_seq_offset
    except ImportError:
        meta = record.metadata or {}
        return (
            1
            if "item_index-1" in str(meta.get("mission_seq_convention", "")).replace(" ", "")
            else 0
        )
    return int(mission_seq_offset(record)[0])


def _pessimistic_go(ev: dict[str, Any]) -> bool:
    """GO on the band's pessimistic edge: the t_m band's low end is >= 0."""
    lo = ev["flight_time_margin_band_s"][0]
    return lo is not None and lo >= 0


def _verdict_changes(margins_s: np.ndarray) -> int:
    go = margins_s[np.isfinite(margins_s)] >= 0
    return int(np.count_nonzero(go[1:] != go[:-1]))


def _median_step(margins_s: np.ndarray) -> float | None:
    m = margins_s[np.isfinite(margins_s)]
    return float(np.median(np.abs(np.diff(m)))) if m.size > 1 else None


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _max_abs(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else None


# --------------------------------------------------------------------------- summary


def _pct(x: Sequence[float], q: float) -> float:
    a = np.asarray([v for v in x if v is not None and np.isfinite(v)], dtype=float)
    return float(np.percentile(a, q)) if a.size else math.nan


def _stats(x: Sequence[float]) -> dict[str, float]:
    a = np.asarray([v for v in x if v is not None and np.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"n": 0, "median": math.nan, "p90": math.nan, "max": math.nan}
    return {
        "n": int(a.size),
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "max": float(np.max(a)),
    }


def _signed_stats(x: Sequence[float]) -> dict[str, float]:
    """Median, p90 and max of |x|, the median signed error and the share optimistic (x > 0)."""
    a = np.asarray([v for v in x if v is not None and np.isfinite(v)], dtype=float)
    out = _stats(list(np.abs(a)))
    out["median_signed"] = float(np.median(a)) if a.size else math.nan
    out["share_optimistic"] = float(np.mean(a > 0)) if a.size else math.nan
    out["max_signed"] = float(np.max(a)) if a.size else math.nan
    out["min_signed"] = float(np.min(a)) if a.size else math.nan
    return out


def summarise(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """Population figures per method (see the module docstring)."""
    # Error and coverage need a true margin: the mission completed within the limits.
    done = [c for c in cases if c["truth"]["feasible"]]
    # % of the true margin only where there is a margin worth a percentage (>= 30 s).
    pct_cases = [c for c in done if c["truth"]["t_m_s"] >= 30.0]
    out: dict[str, Any] = {
        "cases": len(cases),
        "completed": len(done),
        "not_completed": len(cases) - len(done),
        "methods": {},
    }
    for m in METHODS:
        err_s = [c[m]["t_m_s"] - c["truth"]["t_m_s"] for c in done]
        err_pct = [
            100.0 * (c[m]["t_m_s"] - c["truth"]["t_m_s"]) / c["truth"]["t_m_s"] for c in pct_cases
        ]
        beyond = [max(0.0, c[m]["t_m_band_s"][0] - c["truth"]["t_m_s"]) for c in done]
        e_in = [
            c[m]["energy_band_j"][0] <= c["truth"]["energy_j"] <= c[m]["energy_band_j"][1]
            for c in done
        ]
        t_in = [c[m]["t_m_band_s"][0] <= c["truth"]["t_m_s"] <= c[m]["t_m_band_s"][1] for c in done]
        low_ok = [c[m]["t_m_band_s"][0] <= c["truth"]["t_m_s"] for c in done]
        e_err_pct = [
            100.0 * (c[m]["energy_j"] - c["truth"]["energy_j"]) / c["truth"]["energy_j"]
            for c in done
        ]
        e_width = [
            100.0 * (c[m]["energy_band_j"][1] - c[m]["energy_band_j"][0]) / c[m]["energy_j"]
            for c in done
        ]
        t_width = [c[m]["t_m_band_s"][1] - c[m]["t_m_band_s"][0] for c in done]
        false_go = sum(1 for c in cases if c[m]["feasible"] and not c["truth"]["feasible"])
        false_go_p = sum(
            1 for c in cases if c[m]["feasible_pessimistic"] and not c["truth"]["feasible"]
        )
        false_nogo = sum(1 for c in cases if not c[m]["feasible"] and c["truth"]["feasible"])
        false_nogo_ample = sum(
            1
            for c in cases
            if not c[m]["feasible"]
            and c["truth"]["feasible"]
            and c["truth"]["t_m_s"] >= AMPLE_MARGIN_S
        )
        out["methods"][m] = {
            "t_m_error_s": _signed_stats(err_s),
            "t_m_error_pct": _signed_stats(err_pct),
            "optimistic_beyond_band_s": _stats(beyond),
            "energy_error_pct": _signed_stats(e_err_pct),
            "inflight_max_s": _stats([c[m]["inflight_max_s"] for c in done]),
            "coverage_energy": float(np.mean(e_in)) if e_in else math.nan,
            "coverage_t_m": float(np.mean(t_in)) if t_in else math.nan,
            "coverage_t_m_low_edge": float(np.mean(low_ok)) if low_ok else math.nan,
            "energy_band_width_pct": _stats(e_width),
            "t_m_band_width_s": _stats(t_width),
            "false_go": false_go,
            "false_go_pessimistic_edge": false_go_p,
            "false_nogo": false_nogo,
            "false_nogo_ample_margin": false_nogo_ample,
            "false_nogo_true_margins_s": sorted(
                round(c["truth"]["t_m_s"], 1)
                for c in cases
                if not c[m]["feasible"] and c["truth"]["feasible"]
            ),
        }
    soc_cases = [c for c in cases if c["mission"] != "validation-42wp"]
    out["soc"] = {
        "cases_unknown_start": len(soc_cases),
        "ekf_rmse": _stats([c["soc"]["ekf_rmse"] for c in soc_cases]),
        "ekf_max_abs_after_60s": _stats([c["soc"]["ekf_max_abs_after_60s"] for c in soc_cases]),
        "cc_rmse": _stats([c["soc"]["cc_rmse"] for c in soc_cases]),
        "cc_max_abs_after_60s": _stats([c["soc"]["cc_max_abs_after_60s"] for c in soc_cases]),
        "ekf_rmse_all_cases": _stats([c["soc"]["ekf_rmse"] for c in cases]),
        "inflight_false_nogo": sum(1 for c in cases if c["flightmargin"]["inflight_false_nogo"]),
        "inflight_t_m_max_abs_error_s": _stats(
            [c["flightmargin"]["inflight_t_m_max_abs_error_s"] for c in cases]
        ),
        "inflight_verdict_changes": _stats(
            [c["flightmargin"].get("inflight_verdict_changes") for c in cases]
        ),
        "inflight_flights_with_verdict_changes": sum(
            1 for c in cases if c["flightmargin"].get("inflight_verdict_changes")
        ),
        "inflight_t_m_step_s": _stats(
            [c["flightmargin"].get("inflight_t_m_step_s") for c in cases]
        ),
    }
    fm = out["methods"]["flightmargin"]
    out["aims"] = {
        "t_m_p90_within_15pct": fm["t_m_error_pct"]["p90"] <= AIM_TM_P90_PCT,
        "never_optimistic_beyond_band": fm["optimistic_beyond_band_s"]["max"] <= 0.0,
        "inflight_p90_le_7s": fm["inflight_max_s"]["p90"] <= AIM_INFLIGHT_P90_S,
        "inflight_median_le_3_5s": fm["inflight_max_s"]["median"] <= AIM_INFLIGHT_MEDIAN_S,
        "coverage_energy_ge_90pct": fm["coverage_energy"] >= AIM_COVERAGE,
        "coverage_t_m_ge_90pct": fm["coverage_t_m"] >= AIM_COVERAGE,
    }
    return out


def format_table(summary: dict[str, Any]) -> str:
    """The population figures, FlightMargin beside the baselines."""
    ms = summary["methods"]

    def row(label: str, fn: Any) -> str:
        return f"  {label:<46}" + "".join(f"{fn(ms[m]):>22}" for m in METHODS)

    def f3(d: dict[str, float], unit: str, signed: bool = False) -> str:
        if d["n"] == 0:
            return "n/a"
        return f"{d['median']:.1f}/{d['p90']:.1f}/{d['max']:.1f} {unit}"

    lines = [
        f"workflow failures (vehicles a command refused): {summary.get('workflow_failures', 0)}",
        f"held-out cases: {summary['cases']} ({summary['completed']} missions completed within "
        f"the profile's limits, {summary['not_completed']} not: the battery ended them first or "
        "the pack was below a limit at the end; those count only in go/no-go)",
        f"  {'':<46}" + "".join(f"{m:>22}" for m in METHODS),
        row("pre-flight |t_m error| med/p90/max", lambda d: f3(d["t_m_error_s"], "s")),
        row("pre-flight |t_m error| % (true t_m >= 30 s)", lambda d: f3(d["t_m_error_pct"], "%")),
        row(
            "  median signed t_m error (+ = optimistic)",
            lambda d: f"{d['t_m_error_s']['median_signed']:+.1f} s",
        ),
        row(
            "  share of cases optimistic",
            lambda d: f"{100 * d['t_m_error_s']['share_optimistic']:.0f} %",
        ),
        row(
            "  signed t_m error max / min",
            lambda d: (
                f"{d['t_m_error_s']['max_signed']:+.0f} / {d['t_m_error_s']['min_signed']:+.0f} s"
            ),
        ),
        row(
            "  optimistic beyond the band: max",
            lambda d: f"{d['optimistic_beyond_band_s']['max']:.1f} s",
        ),
        row(
            "pre-flight E_R error % med signed",
            lambda d: f"{d['energy_error_pct']['median_signed']:+.1f} %",
        ),
        row("in flight max|E_R-E^_R|/P_m med/p90/max", lambda d: f3(d["inflight_max_s"], "s")),
        row("coverage of the E_R band", lambda d: f"{100 * d['coverage_energy']:.0f} %"),
        row("coverage of the t_m band", lambda d: f"{100 * d['coverage_t_m']:.0f} %"),
        row(
            "  t_m band's low edge <= truth", lambda d: f"{100 * d['coverage_t_m_low_edge']:.0f} %"
        ),
        row("E_R band width % med/p90/max", lambda d: f3(d["energy_band_width_pct"], "%")),
        row("t_m band width med/p90/max", lambda d: f3(d["t_m_band_width_s"], "s")),
        row(
            "false GO / on pessimistic edge",
            lambda d: f"{d['false_go']} / {d['false_go_pessimistic_edge']}",
        ),
        row(
            f"false NO-GO / with true t_m >= {AMPLE_MARGIN_S:.0f} s",
            lambda d: f"{d['false_nogo']} / {d.get('false_nogo_ample_margin', '?')}",
        ),
    ]
    for nav, d in summary.get("by_navigator", {}).items():
        lines.append(
            f"  FlightMargin, {nav} navigator: |t_m error| med/p90 "
            f"{d['t_m_error_s']['median']:.0f}/{d['t_m_error_s']['p90']:.0f} s (median signed "
            f"{d['t_m_error_s']['median_signed']:+.0f} s), in flight med/p90 "
            f"{d['inflight_max_s']['median']:.1f}/{d['inflight_max_s']['p90']:.1f} s, t_m band "
            f"coverage {100 * d['coverage_t_m']:.0f} % ({d['t_m_error_s']['n']} cases)"
        )
    if "flight_model_vehicles" in summary:
        lines.append(
            f"  vehicles with a flight model fitted from their training logs: "
            f"{summary['flight_model_vehicles']} of {summary['vehicles']}"
        )
    s = summary["soc"]

    def soc3(d: dict[str, float]) -> str:
        return "n/a" if d["n"] == 0 else f"{d['median']:.3f}/{d['p90']:.3f}/{d['max']:.3f}"

    lines += [
        f"SoC from an unknown start (soc0 in [0.4, 1], {s['cases_unknown_start']} flights; "
        "SoC units, med/p90/max over flights):",
        f"  EKF RMSE {soc3(s['ekf_rmse'])}, max |error| after {SOC_SETTLE_S:.0f} s "
        f"{soc3(s['ekf_max_abs_after_60s'])}",
        f"  coulomb counting from the first voltage: RMSE {soc3(s['cc_rmse'])}, "
        f"max |error| after {SOC_SETTLE_S:.0f} s {soc3(s['cc_max_abs_after_60s'])}",
        f"  in-flight t_m vs the true margin, max |error| per flight med/p90/max "
        f"{f3(s['inflight_t_m_max_abs_error_s'], 's')}; false NO-GO in flight: "
        f"{s['inflight_false_nogo']}",
        f"  in-flight steadiness: GO/NO-GO changes per flight med/p90/max "
        f"{f3(s['inflight_verdict_changes'], '').strip()} "
        f"({s['inflight_flights_with_verdict_changes']} of {summary['cases']} flights with any); "
        f"|t_m step| between waypoints, median per flight, med/p90/max "
        f"{f3(s['inflight_t_m_step_s'], 's')}",
        "aims: " + ", ".join(f"{k} {'MET' if v else 'missed'}" for k, v in summary["aims"].items()),
    ]
    return "\n".join(lines)


def run(settings: BenchSettings, *, progress: bool = True) -> dict[str, Any]:
    """Draw the population, run every vehicle, summarise."""
    started = time.perf_counter()
    ranges = PopulationRanges(navigators=settings.navigators)
    population = draw_population(settings.vehicles, np.random.default_rng(settings.seed), ranges)
    results: list[dict[str, Any]] = []
    failures: list[dict[str, Any]] = []

    def collect(v: PopulationVehicle, get: Any) -> None:
        try:
            results.append(get())
        except RuntimeError as exc:  # a command of the workflow refused this vehicle
            failures.append({"vehicle": v.summary(), "error": str(exc)})
            if progress:
                print(f"vehicle {v.index}: workflow failed: {exc}", file=sys.stderr, flush=True)
            return
        _progress(progress, results[-1], len(results) + len(failures), len(population))

    if settings.jobs > 1:
        with ProcessPoolExecutor(max_workers=settings.jobs) as pool:
            futures = [pool.submit(run_vehicle, v, settings) for v in population]
            for v, fut in zip(population, futures, strict=True):
                collect(v, fut.result)
    else:
        for v in population:
            collect(v, lambda v=v: run_vehicle(v, settings))
    cases = [c for r in results for c in r["cases"]]
    summary = summarise(cases)
    summary["workflow_failures"] = len(failures)
    summary["flight_model_vehicles"] = sum(1 for r in results if r["profile"]["flight_model"])
    summary["vehicles"] = len(results)
    summary["by_navigator"] = {}
    for nav in sorted({c["navigator"] for c in cases}):
        fm = summarise([c for c in cases if c["navigator"] == nav])["methods"]["flightmargin"]
        summary["by_navigator"][nav] = {
            "t_m_error_s": fm["t_m_error_s"],
            "inflight_max_s": fm["inflight_max_s"],
            "coverage_t_m": fm["coverage_t_m"],
        }
    return {
        "settings": dataclasses.asdict(settings),
        "navigators": list(settings.navigators or available_navigators()),
        "summary": summary,
        "failures": failures,
        "vehicles": results,
        "run_time_s": time.perf_counter() - started,
    }


def _progress(on: bool, r: dict[str, Any], k: int, n: int) -> None:
    if not on:
        return
    v = r["vehicle"]
    tms = ", ".join(
        f"{c['flightmargin']['t_m_s']:.0f}/{c['truth']['t_m_s']:.0f}" for c in r["cases"]
    )
    print(
        f"[{k}/{n}] vehicle {v['index']}: {v['mass_kg']:.2f} kg, {v['cells_series']}S "
        f"{v['capacity_ah']:.1f} Ah{' aged' if v['aged'] else ''}, "
        f"hover {v['hover_power_w']:.0f} W "
        f"at {v['home_alt_amsl_m']:.0f} m; t_m predicted/true s: {tms} "
        f"({r['timings_s']['total']:.0f} s)",
        file=sys.stderr,
        flush=True,
    )


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    d = BenchSettings()
    ap.add_argument("--vehicles", type=int, default=d.vehicles, help=f"default {d.vehicles}")
    ap.add_argument(
        "--flights",
        type=int,
        default=d.flights,
        help=f"training flights per vehicle (default {d.flights})",
    )
    ap.add_argument(
        "--validation",
        type=int,
        default=d.validation,
        help=f"held-out validation flights per vehicle (default {d.validation})",
    )
    ap.add_argument("--particles", type=int, default=d.particles)
    ap.add_argument("--iterations", type=int, default=d.iterations)
    ap.add_argument(
        "--paper-pso",
        action="store_true",
        help="the paper's PSO: 30 particles x 100 iterations (slow)",
    )
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument(
        "--jobs",
        type=int,
        default=d.jobs,
        help="vehicles in parallel processes (default 1: the machine is shared)",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="smoke run: 3 vehicles, 4 training and 2 validation flights, PSO 6 x 5",
    )
    ap.add_argument("--keep-dir", help="keep every vehicle's files (CSV, profiles) here")
    ap.add_argument(
        "--navigators",
        help="comma-separated simulated navigators to fly, in turn (default: all the "
        f"simulator has: {', '.join(available_navigators())})",
    )
    ap.add_argument("--out", help="write the results JSON here")
    args = ap.parse_args(argv)
    s = BenchSettings(
        vehicles=args.vehicles,
        flights=args.flights,
        validation=args.validation,
        particles=args.particles,
        iterations=args.iterations,
        seed=args.seed,
        jobs=args.jobs,
        keep_dir=args.keep_dir,
        navigators=tuple(n.strip() for n in args.navigators.split(","))
        if args.navigators
        else None,
    )
    if args.quick:
        s = dataclasses.replace(s, vehicles=3, flights=4, validation=2, particles=6, iterations=5)
    if args.paper_pso:
        s = dataclasses.replace(s, particles=30, iterations=100)
    if s.vehicles < 1 or s.flights < 2 or s.validation < 1:
        ap.error("--vehicles >= 1, --flights >= 2 and --validation >= 1 are needed")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    result = run(s)
    print(format_table(result["summary"]))
    print(f"total run time {result['run_time_s']:.0f} s")
    if args.out:
        Path(args.out).write_text(
            json.dumps(_finite(result), indent=1, default=_json_default) + "\n", encoding="utf-8"
        )
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
