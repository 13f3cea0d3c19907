"""``flightmargin train-power LOG [LOG ...] --out MODEL.json``: the power model from flights.

Trains both fuzzy subsystems (Section 3.2.2) on the in-flight samples of the logs, with
ground and idle samples excluded by the rule of :mod:`app.logs.training`. Any LOG may be
``LOG@START:END`` to use only that window (seconds on the record clock).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Any, TextIO

from app.cli import add_json_flags, emit, emit_json

if TYPE_CHECKING:
    from app.core.power import PowerModel

FLAGS = {
    "n_particles": "--particles",
    "n_iterations": "--iterations",
    "seed": "--seed",
    "maf_window": "--maf-window",
    "e_p_lead_s": "--e-p-lead-s",
    "workers": "--workers",
    "mass_kg": "--mass-kg",
}


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train-power",
        help="train the fuzzy power model (Section 3.2.2) from flight logs",
        description=(
            "Train subsystems 1 and 2 of the power model on the in-flight samples of the "
            "given logs (PX4 .ulg, ArduPilot .bin/.log or record CSV; LOG@START:END for a "
            "window). Model selection holds out whole flights (leave one flight out; one "
            "log alone is cut into contiguous blocks), or the --validation logs."
        ),
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="training flight logs")
    p.add_argument("--validation", nargs="+", metavar="LOG", default=None,
                   help="held-out validation flight logs")  # fmt: skip
    p.add_argument("--particles", type=int, default=30, help="PSO particles (default 30)")
    p.add_argument("--iterations", type=int, default=100, help="PSO iterations (default 100)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--maf-window",
        type=int,
        default=None,
        help="moving-average window j of Eq. (15), in samples (default: the library's)",
    )
    p.add_argument(
        "--e-p-lead-s",
        type=float,
        default=None,
        help="train subsystem 2 to predict the power this many seconds after the error it "
        "sees (default 60; 0 is the paper's pairing)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="parallel worker processes (default: one per CPU; the model does not depend on it)",
    )
    p.add_argument(
        "--model",
        choices=("auto", "fuzzy", "linear"),
        default="auto",
        help="which model to write: the fuzzy cascade, the linear cascade (regression on "
        "v_v, v_h, v_h^2, plus e~_p for subsystem 2), or auto: the one with the lower "
        "held-out error (default)",
    )
    p.add_argument(
        "--payload-kg",
        type=float,
        default=None,
        help="payload carried in every training flight, kg (default: what each log or, for "
        "DJI M100 CSVs, the parameters.csv beside them says)",
    )
    p.add_argument(
        "--mass-kg",
        type=float,
        default=None,
        help="the vehicle's take-off mass without payload, kg: the model then takes the "
        "payload as an input (power ~ ((m + payload) / m)^1.5, trained on the empty "
        "vehicle's power); every log must say its payload",
    )
    p.add_argument("--out", required=True, help="model JSON to write")
    p.add_argument("--no-progress", action="store_true", help="do not show progress")
    add_json_flags(p, "print the training report as JSON (after training)")
    p.set_defaults(func=run, flags=FLAGS)


class Progress:
    """PSO progress on stderr: a tqdm bar on a terminal, plain lines otherwise.

    tqdm detects a terminal; in a file or a pipe there are no ``\\r`` frames, only a line
    every tenth of the iterations and at the end of each subsystem.
    """

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.bar: Any = None
        self.current: int | None = None
        self.last_line = -1

    def __call__(
        self, subsystem: int, iteration: int, n_iterations: int, best_cost: float,
        best_m_clusters: int, best_m: float,
    ) -> None:  # fmt: skip
        label = f"cost {best_cost:8.2f}  M={best_m_clusters:<2d} m={best_m:.2f}"
        if self.tty:
            from tqdm import tqdm

            if subsystem != self.current:
                self.close()
                self.bar = tqdm(
                    total=n_iterations, desc=f"subsystem {subsystem}", file=self.stream,
                    unit="it", leave=True, dynamic_ncols=True,
                )  # fmt: skip
            self.current = subsystem
            self.bar.n = iteration
            self.bar.set_postfix_str(label, refresh=False)
            self.bar.refresh()
            return
        if subsystem != self.current:
            self.current, self.last_line = subsystem, -1
        step = max(n_iterations // 10, 1)
        tenth = iteration // step
        if tenth != self.last_line or iteration >= n_iterations:
            if iteration >= n_iterations and self.last_line == n_iterations:
                return
            self.last_line = n_iterations if iteration >= n_iterations else tenth
            self.stream.write(
                f"subsystem {subsystem}: iteration {iteration}/{n_iterations}, best {label}\n"
            )
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _log_inputs(args_logs: list[str], payload_kg: float | None = None) -> list[Any]:
    from pathlib import Path

    from app.cli import UserError
    from app.logs import LogError
    from app.logs.selection import parse_log_argument
    from app.services.power_models import LogInput

    out = []
    for arg in args_logs:
        try:
            path, start, end = parse_log_argument(arg)
        except LogError as exc:
            raise UserError(str(exc)) from None
        if not Path(path).is_file():
            raise UserError(f"{path}: no such file" if not Path(path).exists() else
                            f"{path}: not a file")  # fmt: skip
        out.append(LogInput(arg, Path(path), start, end, payload_kg))
    return out


def _wind_lines(model: PowerModel) -> list[str]:
    """The wind each training flight was flown in (the logs' own estimate), or that the
    logs do not say: the model takes ground speed, so its power holds for winds like these."""
    from app.services.documents import training_wind

    trained = training_wind(model)
    if trained.low_mps is None:
        return [
            "wind: none of the training logs has a wind estimate; the model takes ground "
            "speed, so a mission flown in another wind than theirs draws differently"
        ]
    out = [
        f"wind in the training flights ({trained.with_estimate} of {trained.logs} logs with an "
        f"estimate): {trained.low_mps:.1f} to {trained.high_mps:.1f} m/s; the model takes "
        "ground speed, so its power holds for winds like these"
    ]
    logs = model.training["provenance"]["logs"]
    known = [d for d in logs if d["role"] == "training" and d.get("wind") is not None]
    out += [
        f"  {d['name']}: {d['wind']['mean_speed_mps']:.1f} m/s from "
        f"{d['wind']['from_deg']:.0f} deg, up to {d['wind']['max_speed_mps']:.1f} m/s"
        for d in known
    ]
    return out


def _baseline_lines(b: dict[str, Any]) -> list[str]:
    """The held-out errors beside the baselines, and which model was written."""
    t1, t2 = b["subsystem1_targets"], b["subsystem2_targets"]
    out = [
        f"held out: {b['holdout']}",
        "held-out mean |e_p|, W     fuzzy  constant  linear(v_v,v_h,v_h^2)  linear+e_p",
        f"  subsystem 1 targets   {t1['fuzzy_w']:7.2f}  {t1['constant_w']:8.2f}  "
        f"{t1['linear_w']:21.2f}  {'':>10}  ({t1['n_samples']} samples)",
        f"  subsystem 2 targets   {t2['fuzzy_w']:7.2f}  {t2['constant_w']:8.2f}  "
        f"{t2['linear_w']:21.2f}  {t2['linear_cascade_w']:10.2f}  ({t2['n_samples']} samples)",
    ]
    best_linear = min(t2["linear_w"], t2["linear_cascade_w"])
    if not b["fuzzy_beats_linear"]:
        out.append(
            "warning: the fuzzy model does NOT beat the linear regression on held-out "
            f"data ({t2['fuzzy_w']:.2f} W against {best_linear:.2f} W)"
        )
    for kind, why in b.get("refused", {}).items():
        out.append(f"warning: the {kind} model was refused: {why}")
    how = "chosen by --model auto" if b["model_setting"] == "auto" else "as asked by --model"
    kind = b["linear_model"] if b["model"] == "linear" else "fuzzy"
    out.append(f"model written: {kind} ({how})")
    sel = b.get("selection")  # models trained before the selection margin lack it
    if sel:
        out.append(
            "  held-out error per candidate (subsystem 2): "
            + ", ".join(f"{k} {sel['held_out_w'][k]:.2f} W" for k in sel["ranking"])
        )
        if "margin_w" in sel:
            verb = "won by" if sel["margin_w"] >= 0 else "LOST by"
            out.append(
                f"  {sel['chosen']} {verb} {abs(sel['margin_w']):.2f} W "
                f"({100 * abs(sel['margin_rel']):.1f} % of the runner-up, {sel['runner_up']} "
                f"{sel['runner_up_w']:.2f} W)"
            )
    return out


def run(args: argparse.Namespace) -> int:
    import time

    from app.cli import UserError
    from app.core.power_training import TrainingSettings
    from app.services.documents import dumps
    from app.services.files import check_writable, write_atomic
    from app.services.power_models import check_settings, train_power

    if args.e_p_lead_s is not None and not (
        args.e_p_lead_s == args.e_p_lead_s and 0 <= args.e_p_lead_s < float("inf")
    ):
        raise UserError(
            f"--e-p-lead-s must be a finite number of seconds >= 0, got {args.e_p_lead_s}"
        )
    if args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    kw: dict[str, Any] = {
        "n_particles": args.particles, "n_iterations": args.iterations,
        "workers": args.workers, "model": args.model,
    }  # fmt: skip
    if args.maf_window is not None:
        kw["maf_window"] = args.maf_window
    if args.e_p_lead_s is not None:
        kw["e_p_lead_s"] = args.e_p_lead_s
    settings = TrainingSettings(**kw)
    check_settings(settings)
    label = f"--out {args.out}"
    check_writable(args.out, label=label)  # before minutes of training
    if args.payload_kg is not None and not (0.0 <= args.payload_kg <= 1000.0):
        raise UserError(f"--payload-kg must be 0-1000 kg, got {args.payload_kg}")
    logs = _log_inputs(args.logs, args.payload_kg)
    validation = _log_inputs(args.validation or [], args.payload_kg)
    progress = None if args.no_progress else Progress(sys.stderr)
    started = time.perf_counter()
    try:
        report = train_power(
            logs, settings=settings, progress=progress, validation_logs=validation,
            seed=args.seed, vehicle_mass_kg=args.mass_kg,
        )  # fmt: skip
    finally:
        if progress is not None:
            progress.close()
    write_atomic(args.out, dumps(report.model_document()) + "\n", label=label)
    if args.json:
        emit_json(report.to_json(), indent=args.indent)
        return 0
    model = report.model
    lines = [
        f"{s.source}: {s.kept} of {s.total} samples in flight "
        f"(in air {s.in_air}, settled {s.settled}, powered {s.powered})"
        for s in report.selections
    ]
    t1, t2 = model.training["subsystem1"], model.training["subsystem2"]
    v = model.validation
    lines += [
        f"samples: {report.n_samples} in flight ({report.sample_period_s:g} s period)",
        f"subsystem 1: M1 = {t1['clusters']} clusters, m1 = {t1['fcm_exponent_m']:.3f} (fuzzy)",
        f"subsystem 2: M2 = {t2['clusters']} clusters, m2 = {t2['fcm_exponent_m']:.3f} (fuzzy)",
        f"validation |e_p|: mean {v['mean_abs_error_w']:.2f} W, "
        f"max {v['max_abs_error_w']:.2f} W ({v['n_samples']} samples)",
    ]
    s1 = v.get("subsystem1", {})
    if s1:
        lines.append(
            f"subsystem 1 validation |e_p|: mean {s1['mean_abs_error_w']:.2f} W, "
            f"max {s1['max_abs_error_w']:.2f} W"
        )
    lines += _baseline_lines(model.training["baselines"])
    if model.mass is not None:
        trained = ", ".join(f"{p:g}" for p in model.mass.trained_payloads_kg)
        lines.append(
            f"mass: trained on the empty vehicle's power ({model.mass.vehicle_mass_kg:g} kg, "
            f"payloads {trained} kg); predicts x ((m + payload) / m)^{model.mass.exponent:g}"
        )
    lines += _wind_lines(model)
    lines.append(f"trained in {time.perf_counter() - started:.1f} s; wrote {args.out}")
    emit("\n".join(lines))
    return 0
