"""``flightmargin make-vehicle --out VEHICLE.json``: compose a vehicle profile.

Starts from a base profile (default the built-in ``paper-hexarotor``) and replaces what
is given: a battery from ``fit-battery --json``, a power model from ``train-power``, the
pack's cell arrangement, its capacity, the margin limits of Section 3.4 and some
navigation limits. Everything is validated before anything is written, and the file is
written atomically, so a failed run leaves no output (and keeps an older file intact).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.cli import add_json_flags, emit, emit_json

if TYPE_CHECKING:
    from app.services.vehicles import ComposedVehicle

FLAGS = {
    "capacity_ah": "--capacity-ah",
    "cells_series": "--cells-series",
    "cells_parallel": "--cells-parallel",
    "delta_t_max": "--delta-t-max",
    "v_b_s_v": "--v-b-s",
    "soc_s": "--soc-s",
    "cruise_speed_mps": "--cruise-speed-mps",
    "mass_kg": "--mass-kg",
    "name": "--name",
    "flight_model": "--flight-model",
}


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "make-vehicle",
        help="compose a vehicle profile from a base profile, a battery and a power model",
        description=(
            "Write a vehicle profile JSON for evaluate/replay/sim: start from --from "
            "(default paper-hexarotor) and replace the battery (from fit-battery --json), "
            "the power model (from train-power), the cell arrangement, the capacity, the "
            "margin limits or navigation limits given. V_b,s scales with the cells in "
            "series unless --v-b-s is given."
        ),
    )
    p.add_argument("--out", required=True, metavar="VEHICLE.json", help="profile JSON to write")
    p.add_argument(
        "--from",
        dest="base",
        default="paper-hexarotor",
        metavar="PROFILE",
        help="base profile: built-in name or profile JSON (default paper-hexarotor)",
    )
    p.add_argument("--name", help="profile name (default: the --out file name without .json)")
    p.add_argument(
        "--battery", metavar="BATTERY.json", help="battery model from fit-battery --json"
    )
    p.add_argument("--power-model", metavar="MODEL.json", help="power model from train-power")
    p.add_argument(
        "--cells-series", type=int, metavar="S", help="rearrange the battery's cells: S in series"
    )
    p.add_argument(
        "--cells-parallel",
        type=int,
        metavar="P",
        help="rearrange the battery's cells: P in parallel",
    )
    p.add_argument(
        "--capacity-ah",
        type=float,
        metavar="Q",
        help="pack capacity Q_B in Ah (C_T scales with it; R_i, R_d, C_d are kept)",
    )
    p.add_argument("--delta-t-max", type=float, metavar="D", help="delta_T,max, 0-1 (paper 0.78)")
    p.add_argument("--v-b-s", type=float, metavar="V", help="V_b,s in volts (paper 9.6 V for 3S)")
    p.add_argument("--soc-s", type=float, metavar="SOC", help="SoC_s, 0-1 (paper 0.10)")
    p.add_argument("--cruise-speed-mps", type=float, metavar="V", help="mission cruise speed")
    p.add_argument("--mass-kg", type=float, metavar="M", help="take-off mass")
    p.add_argument(
        "--flight-model", metavar="FLIGHT.json", help="flight-time model from fit-flight"
    )
    add_json_flags(p, "print the result as JSON instead of the summary")
    p.set_defaults(func=run, flags=FLAGS)


def compose(args: argparse.Namespace) -> ComposedVehicle:
    """The profile the flags describe, fully validated (raises ServiceError/UserError)."""
    from app.cli import UserError
    from app.cli._common import _with_hint, load_battery_arg, load_power_model_arg, read_json
    from app.profiles import ProfileError, load_vehicle
    from app.services.documents import parse_vehicle
    from app.services.errors import InvalidInput
    from app.services.vehicles import compose_vehicle

    try:
        base = load_vehicle(args.base)
    except ProfileError as exc:
        if Path(args.base).is_file():
            # Say what the file is when it is another kind of document.
            label = f"--from {args.base}"
            try:
                parse_vehicle(read_json(args.base, label=label), source=label)
            except InvalidInput as inner:
                raise _with_hint(inner) from None
        raise UserError(f"--from {exc}") from None
    battery = load_battery_arg(args.battery) if args.battery else None
    power_model = load_power_model_arg(args.power_model) if args.power_model else None
    flight_model = None
    if args.flight_model:
        from app.core.mission.flight_model import FlightModel

        label = f"--flight-model {args.flight_model}"
        try:
            flight_model = FlightModel.from_dict(read_json(args.flight_model, label=label))
        except (TypeError, ValueError) as exc:
            raise UserError(f"{label}: {exc}") from None
    return compose_vehicle(
        base=base,
        battery=battery,
        power_model=power_model,
        cells_series=args.cells_series,
        cells_parallel=args.cells_parallel,
        capacity_ah=args.capacity_ah,
        delta_t_max=args.delta_t_max,
        v_b_s_v=args.v_b_s,
        soc_s=args.soc_s,
        cruise_speed_mps=args.cruise_speed_mps,
        mass_kg=args.mass_kg,
        name=args.name if args.name is not None else Path(args.out).stem,
        battery_label=str(args.battery),
        power_model_label=str(args.power_model),
        flight_model=flight_model,
        flight_model_label=str(args.flight_model),
    )


def run(args: argparse.Namespace) -> int:
    from app.services.documents import dump_vehicle, dumps
    from app.services.files import resolve_output, write_atomic

    label = f"--out {args.out}"
    resolve_output(args.out, label=label)  # a directory or a missing one: before any work
    composed = compose(args)
    write_atomic(args.out, dumps(dump_vehicle(composed.vehicle)) + "\n", label=label)
    if args.json:
        emit_json(composed.to_json(), indent=args.indent)
    else:
        emit(format_summary(composed, str(args.out)))
    return 0


def format_summary(c: ComposedVehicle, out: str) -> str:
    v = c.vehicle
    b = v.battery
    e = b.ecm
    pm = v.power_model
    s1, s2 = pm.subsystem1, pm.subsystem2
    hover_now = float(pm.power_now_w(0.0, 0.0)[0])
    hover_ahead = float(pm.power_ahead_w(0.0, 0.0, 0.0)[0])
    lines = [
        f"wrote vehicle profile {v.name!r} to {out}",
        f"  based on              {c.base.name}"
        + (f"; {'; '.join(c.changes)}" if c.changes else " (unchanged)"),
        f"battery {b.name!r}, {b.cells_series}S{b.cells_parallel}P",
        f"  capacity Q_B          {b.capacity_ah:.3f} Ah",
        f"  nominal voltage       {b.nominal_voltage_v:.3f} V "
        f"({b.nominal_voltage_v / b.cells_series:.3f} V per cell)",
        f"  energy E_T (Eq. 38)   {b.energy_total_j / 1e3:.2f} kJ "
        f"({b.energy_total_j / 3600:.1f} Wh)",
        f"  OCV over SoC 0-1      {float(b.ocv_of_soc(0.0)):.2f}-{float(b.ocv_of_soc(1.0)):.2f} V",
        "  1-RC model (Eqs. 20-23):",
        f"    R_i                 {e.r_i_ohm * 1e3:.3f} mOhm",
        f"    R_d                 {e.r_d_ohm * 1e3:.3f} mOhm",
        f"    C_d                 {e.c_d_f:.1f} F  (tau = R_d C_d = {e.tau_s:.2f} s)",
        f"    C_T                 {e.c_t_f:.0f} F  (Q_B eta = {e.usable_capacity_ah:.3f} Ah)",
    ]
    if c.cell_note:
        lines.append(f"  {c.cell_note}")
    lines += [
        "power model (Section 3.2.2):",
        f"  subsystem 1 (Eq. 13)  M1 = {s1.n_clusters} clusters, m1 = {s1.m:.4f}",
        f"  subsystem 2 (Eq. 16)  M2 = {s2.n_clusters} clusters, m2 = {s2.m:.4f}",
        f"  hover power           {hover_now:.1f} W now (Eq. 13), "
        f"{hover_ahead:.1f} W ahead with e_p = 0 (Eq. 16)",
        f"  MAF window j (Eq. 15) {pm.maf_window} samples x {pm.sample_period_s:g} s",
    ]
    val = pm.validation
    if "mean_abs_error_w" in val:
        lines.append(
            f"  validation |e_p|      mean {val['mean_abs_error_w']:.2f} W, "
            f"max {val.get('max_abs_error_w', float('nan')):.2f} W"
        )
    m = v.margin
    lines += [
        "margin limits (Section 3.4):",
        f"  delta_T,max           {m.delta_t_max:.3f}",
        f"  V_b,s                 {m.v_b_s_v:.2f} V ({m.v_b_s_v / b.cells_series:.3f} V per cell)"
        + (f" {c.v_b_s_note}" if c.v_b_s_note else ""),
        f"  SoC_s                 {m.soc_s:.3f}",
        f"navigation: cruise {v.navigation.cruise_speed_mps:g} m/s, "
        f"max horizontal {v.navigation.max_horizontal_speed_mps:g} m/s, "
        f"climb {v.navigation.climb_speed_mps:g} m/s; mass "
        + ("unknown" if v.mass_kg is None else f"{v.mass_kg:g} kg"),
    ]
    fm = v.flight_model
    lines.append(
        "flight model: none (evaluate uses the PX4-like profile and a wider time band)"
        if fm is None
        else f"flight model: fitted on {fm.source.get('n_flights', '?')} flight(s), "
        f"time error {100 * fm.time_error_rel:.1f} % RMS"
    )
    if v.thrust_voltage_alpha is None and c.base.thrust_voltage_alpha is not None:
        lines.append("  the base profile's Eq. (33) prior was dropped: it belongs to its battery")
    return "\n".join(lines)
