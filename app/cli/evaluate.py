"""``flightmargin evaluate MISSION_FILE``: is there enough battery for this mission?

Exit status 0 feasible (GO), 1 infeasible (NO-GO), 2 bad input (error on stderr), 3 an
internal error.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from app.cli import add_json_flags, check_png_path, emit, emit_json, save_figure

if TYPE_CHECKING:
    from app.core.mission.evaluate import MissionEvaluation

FLAGS = {
    "soc0": "--soc0",
    "rested_voltage_v": "--rested-voltage",
    "extra_hover_s": "--extra-hover-s",
    "wind_mps": "--wind-mps",
    "payload_kg": "--payload-kg",
}


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="go/no-go, energy and flight-time margin for a mission file",
        description=(
            "Read a QGroundControl .plan, a 'QGC WPL 110' waypoint file or a native mission "
            "JSON, predict the velocity profile, and answer whether the battery suffices "
            "(paper Eqs. 17, 34-39). Exit status 0 GO, 1 NO-GO, 2 bad input, 3 internal error."
        ),
    )
    p.add_argument("mission_file", metavar="MISSION_FILE", help=".plan or .waypoints file")
    p.add_argument(
        "--vehicle",
        default="paper-hexarotor",
        help="built-in profile name or profile JSON path (default: paper-hexarotor)",
    )
    start = p.add_mutually_exclusive_group()
    start.add_argument(
        "--soc0", type=float, default=None, help="state of charge at take-off, 0-1 (default 1)"
    )
    start.add_argument(
        "--rested-voltage",
        type=float,
        default=None,
        metavar="V",
        help="pack voltage after rest, V: the start SoC comes from the fuzzy SoC(OCV)",
    )
    p.add_argument(
        "--extra-hover-s",
        type=float,
        default=0.0,
        metavar="S",
        help="hover this long at the last waypoint before landing (default 0)",
    )
    p.add_argument(
        "--wind-mps",
        type=float,
        default=None,
        metavar="M_S",
        help="forecast mean wind, m/s: checked against the power model's training flights "
        "(a warning when it has not seen such wind; it does not change E_R)",
    )
    p.add_argument(
        "--payload-kg",
        type=float,
        default=None,
        metavar="KG",
        help="payload carried, kg: an input of a power model trained with --mass-kg "
        "(flagged, with a wider band, outside the payloads it was trained on)",
    )
    p.add_argument(
        "--pack",
        default=None,
        metavar="NAME_OR_ID",
        help="a physical pack stored in the database (DATABASE_URL; the dashboard's Packs "
        "page): the check uses its capacity and resistance estimated from its recorded flights, "
        "with their doubt in the band, instead of the profile's battery",
    )
    add_json_flags(p, "print one JSON object instead of tables")
    p.add_argument(
        "--plot",
        metavar="PNG",
        help="also draw the mission: path with the point of no return, SoC along the flight, "
        "and the return reserve at every waypoint",
    )
    p.set_defaults(func=run, flags=FLAGS)


def run(args: argparse.Namespace) -> int:
    from app.cli._common import load_mission_arg, load_vehicle_arg
    from app.services.evaluation import evaluate

    if args.plot is not None:
        check_png_path(args.plot)
    vehicle = load_vehicle_arg(args.vehicle)
    mission = load_mission_arg(args.mission_file)
    kwargs: dict[str, Any] = {
        "soc0": args.soc0, "rested_voltage_v": args.rested_voltage,
        "extra_hover_s": args.extra_hover_s, "wind_mps": args.wind_mps,
        "payload_kg": args.payload_kg,
    }  # fmt: skip
    if args.pack is None:
        report = evaluate(mission, vehicle, **kwargs)
    else:
        report = _evaluate_on_pack(mission, vehicle, args.pack, kwargs)
    if args.plot:
        plot_evaluation(report.evaluation, args.plot, vehicle_name=vehicle.name)
    if args.json:
        emit_json(report.to_json(), indent=args.indent)
    else:
        emit(format_report(report.evaluation, vehicle_name=vehicle.name))
        if report.pack is not None:
            emit(format_pack(report.pack))
    return 0 if report.feasible else 1


def format_pack(pack: dict[str, Any]) -> str:
    """The pack line of the table: its estimate (units) and its health."""
    e, h = pack["estimate"], pack["pack_health"]

    def pm(v: float | None, s: float | None, scale: float, unit: str) -> str:
        if v is None:
            return "nominal (no flight has estimated it)"
        return f"{v * scale:.2f} +/- {(s or 0.0) * scale:.2f} {unit}"

    health = "BELOW THRESHOLD: " + "; ".join(h["reasons"]) if h["flag"] else "OK"
    return (
        f"Pack {pack['name']!r} ({e['n_flights']} flights): capacity "
        f"{pm(e['capacity_ah'], e['capacity_std_ah'], 1.0, 'Ah')}, resistance "
        f"{pm(e['resistance_ohm'], e['resistance_std_ohm'], 1000.0, 'mOhm')}; pack health {health}"
    )


def _evaluate_on_pack(mission: Any, vehicle: Any, ref: str, kwargs: dict[str, Any]) -> Any:
    """``evaluate --pack``: the pack from the database, as ``pack`` of the API's evaluation."""
    from sqlalchemy.exc import SQLAlchemyError

    from app.api.settings import Settings
    from app.cli import UserError
    from app.db import packs as packs_db
    from app.db.engine import make_engine, make_session_factory
    from app.services.packs import check_pack_fits, evaluate_on_pack, thresholds_from

    try:
        settings = Settings()
        url = settings.resolved_database_url()
    except ValueError as exc:
        raise UserError(f"bad setting in the environment: {exc}") from None
    th = thresholds_from(settings.pack_min_capacity_fraction, settings.pack_max_resistance_ratio)
    engine = make_engine(url, pool=False)
    try:
        with make_session_factory(engine)() as session:
            row = packs_db.find_pack(session, ref, location=("--pack",))
            battery = packs_db.pack_battery(row)
            check_pack_fits(battery, vehicle.battery.cells_series, field="--pack")
            state = packs_db.pack_state(session, row, th)
            pack_id, name = row.id, row.name
    except SQLAlchemyError as exc:
        shown = url.split("@")[-1] if "@" in url else url  # never print a password
        raise UserError(f"{shown}: cannot read the pack: {type(exc).__name__}") from None
    finally:
        engine.dispose()
    return evaluate_on_pack(
        mission, vehicle, state, pack_battery=battery, pack_id=pack_id, pack_name=name, **kwargs
    )


def format_report(r: MissionEvaluation, *, vehicle_name: str = "", max_rows: int = 60) -> str:
    """Readable report: summary, per-waypoint table; every number carries its unit."""
    lo, hi = r.energy_required_band_j
    tlo, thi = r.flight_time_margin_band_s
    elo, ehi = r.flight_time_margin_eq39_band_s
    pnr = (
        "none (no waypoint allows a return)"
        if r.point_of_no_return_index is None
        else (f"item {r.point_of_no_return_index} (leg {r.point_of_no_return_leg})")
    )
    # A negative SoC is a way of saying "the battery runs out"; print it as such.
    soc_end = f"{r.soc_final * 100:.1f} %" if r.soc_final >= 0 else "empty before the end (< 0 %)"
    extra_hover = (
        f"{r.extra_hover_time_s:10.1f} s  (on the battery circuit: "
        f"{r.extra_hover_time_direct_s:.1f} s)"
        if r.feasible
        else "      none (the mission does not fit)"
    )
    lines = [
        f"Mission   {r.mission.source}  ({len(r.mission.items)} items, {len(r.legs)} legs, "
        f"{r.profile.duration_s.size} segments)",
        f"Vehicle   {vehicle_name}",
        f"Verdict   {'GO' if r.feasible else 'NO-GO'}: {r.reason}",
        "",
        f"  Mission time             {r.mission_time_s:10.1f} s  ({r.mission_time_s / 60:.1f} min)"
        f"  [{r.mission_time_band_s[0]:.1f} s, {r.mission_time_band_s[1]:.1f} s]",
        f"  Flight model             {r.flight_model_note}",
        f"  Path length              {r.distance_m / 1000:10.3f} km (horizontal "
        f"{r.horizontal_distance_m / 1000:.3f} km)",
        f"  Energy required E_R      {r.energy_required_j / 1000:10.2f} kJ  "
        f"[{lo / 1000:.2f} kJ, {hi / 1000:.2f} kJ]",
        f"  Battery energy E_T       {r.energy_total_j / 1000:10.2f} kJ",
        f"  Mean power P_m           {r.mean_power_w:10.1f} W  (hover {r.hover_power_w:.1f} W)",
        f"  SoC start / end / min    {r.soc0 * 100:6.1f} % / {soc_end} / {r.soc_min * 100:.1f} %",
        f"  Flight-time margin t_m   {r.flight_time_margin_s:10.1f} s  [{tlo:.1f} s, {thi:.1f} s]"
        + "  (battery circuit"
        + ("" if r.flight_time_margin_s >= 0 else "; negative: missing")
        + ")",
        f"  t_m of Eq. (39)          {r.flight_time_margin_eq39_s:10.1f} s  "
        f"[{elo:.1f} s, {ehi:.1f} s]",
        "  Band sources (down/up)   "
        + ", ".join(
            f"{k} {d:.0f}/{u:.0f} s" for k, (d, u) in r.flight_time_margin_sources_s.items()
        ),
        f"  Extra hover time         {extra_hover}",
        f"  Point of no return       {pnr}",
        f"  Band                     {r.band_method}",
        "",
    ]
    wp = r.waypoints
    header = (
        f"{'leg':>5} {'item':>5} {'kind':<10} {'time':>11} {'distance':>11} {'energy':>11} "
        f"{'SoC':>8} {'return':>11} {'home?':>5}"
    )
    lines.append(header)
    n = wp.leg_index.size
    rows = (
        list(range(n))
        if n <= max_rows
        else [*range(max_rows // 2), -1, *range(n - max_rows // 2, n)]
    )
    for k in rows:
        if k < 0:
            lines.append(f"{'...':>5} ({n - max_rows} legs not shown; --json has them all)")
            continue
        lines.append(
            f"{k:5d} {wp.item_index[k]:5d} {wp.kind[k]:<10} {wp.arrival_time_s[k]:9.1f} s "
            f"{wp.distance_m[k]:9.1f} m {wp.energy_j[k] / 1000:8.2f} kJ {wp.soc[k] * 100:6.1f} % "
            f"{wp.return_energy_j[k] / 1000:8.2f} kJ {'yes' if wp.can_return[k] else 'NO':>5}"
        )
    if r.warnings:
        lines.append("")
        lines.extend(f"warning: {w}" for w in r.warnings)
    return "\n".join(lines) + "\n"


def plot_evaluation(r: MissionEvaluation, path: str, *, vehicle_name: str = "") -> None:
    """Three panels an operator reads at a glance.

    1. The path seen from above (east/north from home, m), legs coloured by whether a return
       home is still possible from their end, the point of no return marked.
    2. SoC along the flight (%, against mission time), with SoC_min and, at the end, the
       band of SoC_f from the band on E_R.
    3. At every waypoint: SoC on arrival and SoC after flying home from there, against
       SoC_min: where the second falls below the line, a return is no longer possible.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    wp = r.waypoints
    legs = r.legs
    fig, axes = plt.subplots(3, 1, figsize=(9, 12))
    verdict = "GO" if r.feasible else "NO-GO"
    fig.suptitle(
        f"{r.mission.source} on {vehicle_name}: {verdict}, "
        f"E_R {r.energy_required_j / 1000:.1f} kJ, t_m {r.flight_time_margin_s:.0f} s",
        fontsize=10,
    )

    ax = axes[0]
    east = np.concatenate([[0.0], [lg.east_m for lg in legs]])
    north = np.concatenate([[0.0], [lg.north_m for lg in legs]])
    for k in range(len(legs)):
        ok = bool(wp.can_return[k])
        ax.plot(east[k : k + 2], north[k : k + 2], color="tab:green" if ok else "tab:red", lw=1.5)
    ax.plot(0.0, 0.0, "k^", ms=9, label="home")
    ax.plot(east[1:], north[1:], "o", color="tab:blue", ms=3)
    title = "path: a return home is possible from every waypoint"
    if not wp.can_return.all():
        title = "path (red: legs after which a return home is no longer possible)"
        if r.point_of_no_return_leg is not None:
            k = r.point_of_no_return_leg
            ax.plot(east[k + 1], north[k + 1], "X", color="tab:red", ms=11,
                    label="point of no return")  # fmt: skip
    ax.set(xlabel="east of home [m]", ylabel="north of home [m]", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)

    ax = axes[1]
    t_end = np.cumsum(r.profile.duration_s)
    ax.plot(np.concatenate([[0.0], t_end]), 100 * np.concatenate([[r.soc0], r.segment_soc_after]),
            label="SoC, Eq. (37) along the mission")  # fmt: skip
    ax.axhline(100 * r.soc_min, color="tab:red", ls="--", label="SoC_min, Eq. (36)")
    e_t = r.energy_total_j
    lo, hi = r.energy_required_band_j
    ax.errorbar([t_end[-1]], [100 * r.soc_final],
                yerr=[[100 * (hi - r.energy_required_j) / e_t],
                      [100 * (r.energy_required_j - lo) / e_t]],
                fmt="o", color="k", capsize=4, label="SoC_f with the band")  # fmt: skip
    ax.set(xlabel="mission time [s]", ylabel="state of charge [%]", title="charge along the flight")
    ax.legend(fontsize=8)

    ax = axes[2]
    idx = np.arange(wp.leg_index.size)
    ax.plot(idx, 100 * wp.soc, "o-", label="SoC on arrival")
    after = 100 * (wp.soc - wp.return_energy_j / e_t)
    ax.plot(idx, after, "s-", label="SoC after returning home from there")
    ax.axhline(100 * r.soc_min, color="tab:red", ls="--", label="SoC_min")
    ax.set_xticks(idx, [str(int(i)) for i in wp.item_index], fontsize=7)
    ax.set(xlabel="mission item at the end of each leg", ylabel="state of charge [%]",
           title="return reserve")  # fmt: skip
    ax.legend(fontsize=8)
    save_figure(fig, path)
