"""``flightmargin replay LOG --vehicle PROFILE``: the paper's validation (Section 4.3).

Runs the online estimator (:mod:`app.core.replay`) over a recorded flight and prints
the timeline and the error of the energy still needed, in seconds at mean power.
LOG may be ``LOG@START:END`` to replay only a window of the record.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from app.cli import add_json_flags, check_png_path, emit, emit_json, save_figure

if TYPE_CHECKING:
    from app.core.replay import ReplayResult

FLAGS = {"interval_s": "--interval", "soc0": "--soc0"}
SEQ_OFFSETS = {"px4": 1, "ardupilot": 0}
"""``item_index - mission_seq`` by autopilot (:func:`app.core.replay.mission_seq_offset`)."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "replay",
        help="replay a flight log through the online estimator (EKF, RLS, power model)",
        description=(
            "Replay a recorded flight sample by sample: EKF SoC, RLS on (thrust, voltage), "
            "subsystem 1 with the moving-average error, and at each waypoint subsystem 2 "
            "over the rest of the flight. Prints max and mean |E_R - E^_R| / P_m in seconds."
        ),
    )
    p.add_argument("log", help="flight log (LOG@START:END for a window)")
    p.add_argument("--vehicle", required=True, help="vehicle profile JSON or built-in name")
    p.add_argument("--power-model", help="power model JSON (from train-power) to use instead")
    p.add_argument("--mission", help="mission file: predict with its remaining segments")
    p.add_argument(
        "--interval",
        type=float,
        default=10.0,
        help="seconds between evaluations when there is no mission (default 10)",
    )
    p.add_argument("--soc0", type=float, default=None, help="initial SoC (default: from voltage)")
    p.add_argument(
        "--mission-numbering",
        choices=("px4", "ardupilot"),
        default=None,
        help="with a mission: how the record's mission_seq counts the items (px4: no home "
        "item, seq = item - 1; ardupilot: home = 0); default what the record's metadata says",
    )
    p.add_argument(
        "--no-time-correction",
        action="store_true",
        help="with --mission: predict the rest at the planned pace (no in-flight correction "
        "of the mission time by the items flown)",
    )
    add_json_flags(p, "print one JSON object")
    p.add_argument("--plot", help="write Fig. 14 / Fig. 17 counterparts to this PNG")
    p.set_defaults(func=run, flags=FLAGS)


def run(args: argparse.Namespace) -> int:
    from app.cli import UserError
    from app.cli._common import load_mission_arg, load_power_model_arg, load_vehicle_arg
    from app.logs import LogError
    from app.logs.selection import load_log_argument
    from app.services.replay import replay

    if args.plot is not None:
        check_png_path(args.plot)
    vehicle = load_vehicle_arg(args.vehicle)
    model = load_power_model_arg(args.power_model) if args.power_model else None
    mission = load_mission_arg(args.mission) if args.mission else None
    try:
        record = load_log_argument(args.log)
    except LogError as exc:
        raise UserError(str(exc)) from None
    report = replay(
        record, vehicle, power_model=model, mission=mission, interval_s=args.interval,
        soc0=args.soc0, correct_time=not args.no_time_correction,
        seq_offset=None if args.mission_numbering is None else SEQ_OFFSETS[args.mission_numbering],
    )  # fmt: skip
    if args.plot:
        plot_replay(report.result, args.plot, title=record.source)
    if args.json:
        emit_json(report.to_json(), indent=args.indent)
        return 0
    text = format_replay(report.result, record.source, report.vehicle.name)
    emit(text + (f"\nwrote {args.plot}" if args.plot else ""))
    return 0


def format_replay(r: ReplayResult, source: str, vehicle: str) -> str:
    tl = r.timeline
    lines = [
        f"replay of {source} with vehicle {vehicle!r}",
        f"flight time {r.flight_time_s:.1f} s, energy used {r.energy_used_j / 3600:.2f} Wh, "
        f"mean power P_m {r.mean_power_w:.1f} W",
        f"waypoints: {tl.time_s.size} ({r.waypoint_source}); prediction from {r.prediction_source}",
        "",
        f"{'t [s]':>7} {'seq':>4} {'E_R meas [Wh]':>14} {'E_R pred [Wh]':>14} {'err [s]':>8} "
        f"{'e~p [W]':>8} {'SoC ekf':>8} {'SoC cc':>7} {'SoC_min':>8} {'t_m [s]':>8}",
    ]
    for k in range(tl.time_s.size):
        lines.append(
            f"{tl.time_s[k]:7.1f} {int(tl.mission_seq[k]):4d} "
            f"{tl.energy_measured_j[k] / 3600:14.3f} "
            f"{tl.energy_predicted_j[k] / 3600:14.3f} {tl.error_s[k]:8.2f} "
            f"{tl.e_p_smoothed_w[k]:8.1f} {tl.soc_ekf[k]:8.3f} {tl.soc_cc[k]:7.3f} "
            f"{tl.soc_min[k]:8.3f} {tl.margin_s[k]:8.0f}"
        )
    lines += [
        "",
        f"max |E_R - E^_R| / P_m:  {r.max_abs_error_s:.2f} s "
        f"({100 * r.max_abs_error_share:.2f} % of the flight time)",
        f"mean |E_R - E^_R| / P_m: {r.mean_abs_error_s:.2f} s "
        f"({100 * r.mean_abs_error_share:.2f} % of the flight time)",
        "error histogram (Fig. 15), s: "
        + ", ".join(
            f"[{a:g}, {b:g}): {c}"
            for a, b, c in zip(
                r.histogram_edges_s[:-1], r.histogram_edges_s[1:], r.histogram_counts, strict=True
            )
            if c
        ),
        f"SoC: start {r.soc0:.3f}; EKF vs coulomb counting: max |diff| "
        f"{r.soc_ekf_vs_cc_max_abs:.3f}, at landing {r.soc_ekf_vs_cc_final:.3f}",
    ]
    if tl.time_ratio.size and r.prediction_source == "mission profile":
        lines.append(
            "mission time corrected in flight: flown / predicted moving time "
            f"{tl.time_ratio[-1]:.3f} at the last waypoint (1: as planned)"
        )
    lines += [f"warning: {w}" for w in r.warnings]
    return "\n".join(lines)


def plot_replay(r: ReplayResult, path: str, *, title: str = "") -> None:
    """Figs. 14 (E_R predicted vs measured), 17 (SoC, SoC_min, t_m) and 15 (error histogram)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tl, tr = r.timeline, r.traces
    fig = plt.figure(figsize=(9, 13))
    grid = fig.add_gridspec(4, 1, height_ratios=[1, 1, 1, 0.8])
    first = fig.add_subplot(grid[0])
    axes = [first, fig.add_subplot(grid[1], sharex=first), fig.add_subplot(grid[2], sharex=first)]
    ax = axes[0]
    ax.plot(tl.time_s, tl.energy_measured_j / 3600, "o-", label="E_R measured")
    ax.plot(tl.time_s, tl.energy_predicted_j / 3600, "s--", label="E_R predicted (Eq. 17)")
    ax.set_ylabel("energy still needed [Wh]")
    ax.set_title(f"Fig. 14 counterpart: {title}", fontsize=9)
    ax.legend()
    ax = axes[1]
    ax.plot(tr.time_s, tr.soc_ekf, label="SoC (EKF)")
    ax.plot(tr.time_s, tr.soc_cc, ":", label="SoC (coulomb counting)")
    ax.step(tl.time_s, tl.soc_min, where="post", label="SoC_min (Eq. 36)")
    ax.set_ylabel("SoC")
    ax.set_title("Fig. 17 counterpart", fontsize=9)
    ax.legend()
    ax = axes[2]
    ax.plot(tl.time_s, tl.margin_s, "o-", label="t_m (Eq. 39)")
    ax.set_ylabel("flight-time margin [s]")
    ax.set_xlabel("time from take-off [s]")
    ax.legend()
    ax = fig.add_subplot(grid[3])
    ax.stairs(r.histogram_counts, r.histogram_edges_s, fill=True, alpha=0.7)
    ax.set(
        xlabel="(E_R - E^_R) / P_m from each waypoint [s of flight]",
        ylabel="waypoints",
        title=f"Fig. 15 counterpart: max |error| {r.max_abs_error_s:.1f} s, "
        f"mean {r.mean_abs_error_s:.1f} s (paper: max 7 s)",
    )
    ax.title.set_fontsize(9)
    save_figure(fig, path)
