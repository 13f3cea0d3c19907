"""``flightmargin sim``: fly a mission on the simulated vehicle (live MAVLink or offline)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from app.cli import UserError

VALIDATION_NAME = "validation"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sim",
        help="fly a mission on the simulated hexarotor (MAVLink on 127.0.0.1, or --offline)",
        description=(
            "Simulate a multirotor flying MISSION_FILE (QGC .plan, QGC WPL, or 'validation' for "
            "the included 42-waypoint validation mission). Live: speaks MAVLink (PX4, "
            "AUTO.MISSION) to --url on the loopback interface. --offline: runs as fast as "
            "possible and writes the "
            "normalised flight record plus truth columns to --log."
        ),
    )
    p.add_argument(
        "mission", metavar="MISSION_FILE", nargs="?", help="mission file, or 'validation'"
    )
    p.add_argument(
        "--vehicle", default="paper-hexarotor", help="vehicle profile (default paper-hexarotor)"
    )
    p.add_argument(
        "--aged-pack",
        action="store_true",
        help="fly an aged battery (85%% capacity, 1.5x resistance)",
    )
    p.add_argument(
        "--navigator",
        choices=("px4", "ardupilot"),
        default="px4",
        help="how the simulated autopilot flies the legs: px4 (default) or ardupilot "
        "(slows at corners, S-curve accelerations, ArduCopter climb/descent speeds)",
    )
    p.add_argument("--url", default="udpout:127.0.0.1:14540", help="MAVLink URL, loopback only")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--wind-kmh", type=float, default=5.0, help="mean wind (default 5 km/h)")
    p.add_argument("--gust-kmh", type=float, default=22.0, help="peak gust (default 22 km/h)")
    p.add_argument("--wind-from-deg", type=float, default=270.0, help="wind direction, from (deg)")
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND=VALUE@TIME",
        help="inject a fault: rotor-efficiency=0.85@120, payload=0.5@60, wind=2@100, "
        "cell-resistance=3@200, dropout=10@150 (repeatable)",
    )
    p.add_argument("--soc0", type=float, default=1.0, help="initial state of charge (default 1)")
    p.add_argument(
        "--hover-after-mission",
        action="store_true",
        help="if the mission ends in the air, hover there until the battery ends the flight",
    )
    p.add_argument(
        "--ground-s",
        type=float,
        default=2.0,
        help="seconds armed on the ground before take-off (default 2)",
    )
    p.add_argument("--log", type=Path, help="write the flight record CSV (with truth columns) here")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--offline", action="store_true", help="no network: simulate as fast as possible"
    )
    p.add_argument(
        "--max-wall-s", type=float, default=None, help="live: stop after this many wall seconds"
    )
    p.add_argument(
        "--training",
        type=int,
        default=0,
        metavar="N",
        help="instead of a mission, simulate N training flights (paper's Experiment 2) "
        "offline into --out-dir",
    )
    p.add_argument("--out-dir", type=Path, help="directory for --training records")
    p.set_defaults(func=run, flags={"soc0": "--soc0"})


def _build(args: argparse.Namespace) -> tuple[Any, ...]:
    from app.cli._common import load_mission_arg
    from app.profiles import load_vehicle
    from app.services.evaluation import check_soc0
    from app.sim.faults import parse_fault
    from app.sim.training import validation_mission
    from app.sim.vehicle import truth_vehicle
    from app.sim.wind import WindSettings

    profile = load_vehicle(args.vehicle)
    try:
        truth = truth_vehicle(profile.name)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.aged_pack:
        from dataclasses import replace

        truth = replace(truth, battery=truth.battery.aged())
    try:
        faults = [parse_fault(f) for f in args.fault]
        wind = WindSettings(
            mean_kmh=args.wind_kmh, gust_kmh=args.gust_kmh, from_deg=args.wind_from_deg
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    # The same rule as evaluate: a start SoC in (0, 1].
    check_soc0(args.soc0, name="soc0")
    mission = None
    if args.mission is not None:
        mission = (
            validation_mission()
            if args.mission == VALIDATION_NAME
            else load_mission_arg(args.mission)
        )
    return profile, truth, faults, wind, mission


def _summary(res: Any) -> str:
    mc = "-" if res.mission_complete_time_s is None else f"{res.mission_complete_time_s:.1f} s"
    tm = "-" if res.true_margin_s is None else f"{res.true_margin_s:.1f} s"
    soc = res.record["true_soc"][-1]
    return (
        f"end: {res.end_reason} at {res.end_time_s:.1f} s; mission complete: {mc}; "
        f"true margin: {tm}; energy {res.energy_j / 3600:.2f} Wh; final true SoC {soc:.3f}"
    )


def _write_record(record: Any, path: Path, label: str) -> None:
    """Atomically: a failed write (disk full) leaves no partial record."""
    from app.logs.csv_record import write_record_csv
    from app.services.files import atomic_output

    with atomic_output(path, label=label) as tmp:
        write_record_csv(record, tmp, with_metadata=True)


def run(args: argparse.Namespace) -> int:
    from app.services.files import resolve_output
    from app.sim.simulator import SimConfig, Simulator
    from app.sim.training import training_flights

    for name in ("speedup", "wind_kmh", "gust_kmh", "wind_from_deg"):
        value = getattr(args, name)
        if not math.isfinite(value):
            raise UserError(f"--{name.replace('_', '-')} must be a finite number, got {value}")
    if args.log is not None:
        resolve_output(args.log, label=f"--log {args.log}")
    profile, truth, faults, wind, mission = _build(args)
    import numpy as np

    rng = np.random.default_rng(args.seed)
    if args.training:
        if args.out_dir is None:
            raise UserError("--training needs --out-dir")
        args.out_dir.mkdir(parents=True, exist_ok=True)
        results = training_flights(args.training, rng, vehicle=truth, nav=profile.navigation)
        for k, res in enumerate(results):
            path = args.out_dir / f"training-{k:03d}.csv"
            _write_record(res.record, path, str(path))
            print(f"{path}: {len(res.record)} samples, {res.end_time_s:.0f} s, {res.end_reason}")
        return 0
    if mission is None:
        raise UserError("give a MISSION_FILE (or 'validation'), or --training N")
    if not (math.isfinite(args.ground_s) and 0 <= args.ground_s <= 3600):
        raise UserError(f"--ground-s must be 0 to 3600 seconds, got {args.ground_s}")
    config = SimConfig(
        soc0=args.soc0, hover_after_mission=args.hover_after_mission, ground_idle_s=args.ground_s
    )
    try:
        sim = Simulator(
            mission,
            vehicle=truth,
            nav=profile.navigation,
            wind=wind,
            rng=rng,
            faults=faults,
            config=config,
            navigator=args.navigator,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.offline:
        if args.log is None:
            raise UserError("--offline needs --log FILE for the flight record")
        res = sim.run()
    else:
        from app.sim.mavlink_vehicle import MavlinkVehicle

        try:
            vehicle = MavlinkVehicle(sim, url=args.url, sysid=args.sysid, speedup=args.speedup)
        except (ValueError, OSError) as exc:
            raise UserError(str(exc)) from None
        print(
            f"flying {mission.source} as system {args.sysid} on {args.url} "
            f"(x{args.speedup:g}); Ctrl-C stops"
        )
        try:
            vehicle.run(max_wall_s=args.max_wall_s)
        finally:
            vehicle.close()
        if not sim.finished:
            sim.end_reason, sim.end_time_s = "time_limit", sim.time_s
        if sim.step_index == 0:
            print("stopped before the simulation started")
            return 0
        res = sim.result()
    if args.log is not None:
        _write_record(res.record, args.log, f"--log {args.log}")
    print(_summary(res))
    return 0
