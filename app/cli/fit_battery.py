"""``flightmargin fit-battery``: identify a battery model from a pulse-discharge test CSV."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.cli import add_json_flags, check_png_path, emit, emit_json, save_figure

if TYPE_CHECKING:
    from app.core.battery.identify import BatteryIdentification, DischargeCheck
    from app.core.battery.model import BatteryModel

FLAGS = {
    "n_rules": "--rules",
    "cells_series": "--series",
    "cells_parallel": "--parallel",
    "test_cells_series": "--test-series",
}


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "fit-battery",
        help="fit the 1-RC battery model and fuzzy OCV curves to a pulse-discharge test",
        description=(
            "Identify R_i, R_d, C_d and the fuzzy OCV(SoC)/SoC(OCV) models (paper "
            "Section 3.3) from a cycler CSV of a pulse-discharge (HPPC) test that starts "
            "fully charged and ends at the discharge cut-off."
        ),
    )
    parser.add_argument(
        "csv", metavar="CSV", help="cycler CSV (Time(s), Current(A), Voltage(V), Mode)"
    )
    add_json_flags(parser, "print the battery profile as JSON")
    parser.add_argument(
        "--rules",
        type=int,
        default=8,
        metavar="N",
        help="rules of each fuzzy OCV model (default 8)",
    )
    parser.add_argument(
        "--series",
        type=int,
        default=None,
        metavar="S",
        help="cells in series of the pack to output (default: as tested)",
    )
    parser.add_argument(
        "--parallel",
        type=int,
        default=None,
        metavar="P",
        help="cells in parallel of the pack to output (default: as tested)",
    )
    parser.add_argument(
        "--test-series",
        type=int,
        default=1,
        metavar="S",
        help="cells in series in the tested unit, when the test was of a pack (default 1)",
    )
    parser.add_argument(
        "--validate",
        metavar="CSV2",
        help="a discharge test of the same cell to validate the model on",
    )
    parser.add_argument("--plot", metavar="PNG", help="save measured vs model plots here")
    parser.add_argument("--name", help="name of the battery profile (default from the file)")
    parser.set_defaults(func=run, flags=FLAGS)


def run(args: argparse.Namespace) -> int:
    from app.services.batteries import fit_battery

    if args.plot is not None:
        check_png_path(args.plot)
    fit = fit_battery(
        Path(args.csv),
        source=args.csv,
        validation=None if args.validate is None else Path(args.validate),
        validation_source=args.validate,
        n_rules=args.rules,
        cells_series=args.series,
        cells_parallel=args.parallel,
        name=args.name,
        test_cells_series=args.test_series,
    )
    if args.plot:
        _plot(fit.identification, fit.discharges, args.plot)
    if args.json:
        emit_json(fit.to_json(), indent=args.indent)
    else:
        text = _summary(
            fit.source,
            fit.identification,
            fit.battery,
            fit.discharges,
            validation_source=fit.validation_source,
            pack=fit.is_pack,
        )
        emit(text + "".join(f"\nwarning: {w}" for w in fit.warnings))
    return 0


def _resistance_line(cell: BatteryModel) -> str:
    """The resistance table toward empty (up to 30 % of SoC), or why there is none."""
    scale = cell.resistance_scale
    if scale is None:
        return "none (too few current steps): constant"
    low = [f"{f:.2f} at {100 * x:.0f} %" for x, f in zip(scale.soc, scale.factor, strict=True)
           if x <= 0.3 + 1e-9]  # fmt: skip
    return ", ".join(low) + " of SoC (from the test's current steps; 1 = their median)"


def _summary(
    source: str,
    ident: BatteryIdentification,
    battery: BatteryModel,
    checks: tuple[DischargeCheck, ...],
    *,
    validation_source: str,
    pack: bool,
) -> str:
    cell = ident.battery
    s = cell.fit_stats
    e = cell.ecm
    parts = []
    if s.get("dropped_before_s", 0) > 0:
        parts.append(f"{s['dropped_before_s'] / 3600:.1f} h before it (preconditioning)")
    if s.get("dropped_after_s", 0) > 0:
        parts.append(f"{s['dropped_after_s'] / 3600:.1f} h after it (recharge)")
    dropped = f"; left out {' and '.join(parts)}" if parts else ""
    lines = [
        f"battery model fitted to {source}",
        f"  samples used          {s['n_samples']} over {s['duration_s'] / 3600:.1f} h "
        f"(from the rest at full charge at t = {ident.time_s[0]:.0f} s{dropped})",
        f"  rest (OCV) points     {s['n_rest_points']}",
        "cell 1-RC model (Eqs. 20-23):",
        f"  R_i                   {e.r_i_ohm * 1e3:.3f} mOhm",
        f"  R_d                   {e.r_d_ohm * 1e3:.3f} mOhm",
        f"  C_d                   {e.c_d_f:.0f} F   (tau = R_d C_d = {e.tau_s:.1f} s)",
        f"  C_T                   {e.c_t_f:.0f} F   (Q_B = {cell.capacity_ah:.2f} Ah, eta = 1)",
        f"  nominal voltage       {cell.nominal_voltage_v:.3f} V (mean OCV over SoC 0-1)",
        f"  R_i, R_d x factor     {_resistance_line(cell)}",
        f"fuzzy OCV models: {s['ocv_rules']} rules each, OCV fit error "
        f"{s['ocv_fuzzy_max_abs_error_v'] * 1e3:.1f} mV max, "
        f"round trip SoC(OCV(s)) within {s['round_trip_max_abs_soc']:.3f}, "
        f"{'monotone' if s['ocv_monotone'] else 'NOT monotone: try another --rules'}",
        f"terminal voltage error on the fit data: RMSE {s['rmse_v'] * 1e3:.1f} mV, "
        f"max {s['max_abs_error_v'] * 1e3:.1f} mV",
    ]
    if checks:
        lines.append(f"validation on {validation_source}, each discharge:")
    for c in checks:
        head = f"  discharge {c.number} at t = {c.start_time_s:.0f} s ({c.duration_s:.0f} s):"
        v = c.validation
        if v is None:
            lines.append(f"{head} skipped, {c.skipped_reason}")
        else:
            lines.append(
                f"{head} RMSE {v.rmse_v * 1e3:.1f} mV, max {v.max_abs_error_v * 1e3:.1f} mV "
                f"({v.n_samples} samples, start SoC {v.soc0:.3f})"
            )
    if pack:
        lines.append(
            f"pack {battery.cells_series}S{battery.cells_parallel}P: "
            f"R_i {battery.ecm.r_i_ohm * 1e3:.3f} mOhm, {battery.capacity_ah:.2f} Ah, "
            f"{battery.nominal_voltage_v:.2f} V nominal"
        )
    return "\n".join(lines)


def _plot(ident: BatteryIdentification, checks: tuple[DischargeCheck, ...], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    done = [c for c in checks if c.validation is not None]
    rows = 3 if done else 2
    fig, axes = plt.subplots(rows, 1, figsize=(10, 3.2 * rows))
    t_h = (ident.time_s - ident.time_s[0]) / 3600
    ax = axes[0]
    ax.plot(t_h, ident.voltage_v, lw=0.8, label="measured")
    ax.plot(t_h, ident.model_voltage_v, lw=0.8, label="model")
    rmse = ident.battery.fit_stats["rmse_v"] * 1e3
    ax.set(xlabel="time [h]", ylabel="terminal voltage [V]", title=f"fit: RMSE {rmse:.1f} mV")
    ax.legend()
    ax = axes[1]
    grid = np.linspace(0, 1, 401)
    ax.plot(ident.ocv_curve_soc, ident.ocv_curve_v, lw=1, label="interpolated OCV")
    ax.plot(grid, ident.battery.ocv_of_soc(grid), "--", lw=1, label="fuzzy OCV(SoC)")
    ax.plot(ident.rest_soc, ident.rest_ocv_v, "o", label="rest points")
    ax.set(xlabel="SoC", ylabel="OCV [V]")
    ax.legend()
    if done:
        ax = axes[2]
        for c in done:
            v = c.validation
            assert v is not None
            tv = (v.time_s - v.time_s[0]) / 3600
            ax.plot(tv, v.voltage_v, lw=0.8, label=f"measured, discharge {c.number}")
            ax.plot(tv, v.model_voltage_v, "--", lw=0.8, label=f"model ({v.rmse_v * 1e3:.1f} mV)")
        ax.set(
            xlabel="time from the rest before each discharge [h]",
            ylabel="terminal voltage [V]",
            title="validation on each discharge from full charge",
        )
        ax.legend(fontsize=7)
    save_figure(fig, path)
