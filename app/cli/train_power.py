"""``flightmargin train-power LOG [LOG ...] --out MODEL.json``: the power model from flights.

Trains both fuzzy subsystems (Section 3.2.2) on the in-flight samples of the logs, with
ground and idle samples excluded by the rule of :mod:`app.logs.training`. Any LOG may be
``LOG@START:END`` to use only that window (seconds on the record clock).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from typing import Any, TextIO

import numpy as np

from app.cli import UserError
from app.core.power_training import TrainingSettings, train_power_model
from app.logs import LogError
from app.logs.selection import load_log_argument
from app.logs.training import power_samples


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
    p.add_argument("--out", required=True, help="model JSON to write")
    p.add_argument("--no-progress", action="store_true", help="do not draw the progress bar")
    p.set_defaults(func=run)


class ProgressBar:
    """A one-line progress bar on a terminal stream, fed by the training callback."""

    def __init__(self, stream: TextIO, width: int = 30) -> None:
        self.stream = stream
        self.width = width
        self.current: int | None = None
        self.calls = 0

    def __call__(
        self, subsystem: int, iteration: int, n_iterations: int, best_cost: float,
        best_m_clusters: int, best_m: float,
    ) -> None:  # fmt: skip
        self.calls += 1
        if self.current is not None and subsystem != self.current:
            self.stream.write("\n")
        self.current = subsystem
        frac = min(max(iteration / max(n_iterations, 1), 0.0), 1.0)
        filled = round(frac * self.width)
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(
            f"\rsubsystem {subsystem} [{bar}] {iteration:>4}/{n_iterations} "
            f"cost {best_cost:8.2f}  M={best_m_clusters:<2d} m={best_m:.2f}"
        )
        self.stream.flush()

    def close(self) -> None:
        if self.current is not None:
            self.stream.write("\n")
            self.stream.flush()


def _load(args_logs: list[str]) -> list[Any]:
    try:
        return [load_log_argument(a) for a in args_logs]
    except LogError as exc:
        raise UserError(str(exc)) from None


def _check_out(path: str) -> None:
    """Refuse an --out that cannot be written, before minutes of training are spent."""
    if os.path.isdir(path):
        raise UserError(f"--out {path}: is a directory; give the model JSON file to write")
    parent = os.path.dirname(path) or "."
    if not os.path.isdir(parent):
        raise UserError(f"--out {path}: the directory {parent} does not exist")
    try:
        # os.access says yes to root everywhere (even /proc): try creating a file instead
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".flightmargin-", suffix=".tmp")
    except OSError as exc:
        raise UserError(
            f"--out {path}: cannot create files in {parent} ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    os.unlink(probe)
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise UserError(f"--out {path}: the file exists and is not writable")


def _print_baselines(b: dict[str, Any]) -> None:
    """The held-out errors beside the baselines, and which model was written."""
    print(f"held out: {b['holdout']}")
    print("held-out mean |e_p|, W     fuzzy  constant  linear(v_v,v_h,v_h^2)  linear+e_p")
    t1, t2 = b["subsystem1_targets"], b["subsystem2_targets"]
    print(
        f"  subsystem 1 targets   {t1['fuzzy_w']:7.2f}  {t1['constant_w']:8.2f}  "
        f"{t1['linear_w']:21.2f}  {'':>10}  ({t1['n_samples']} samples)"
    )
    print(
        f"  subsystem 2 targets   {t2['fuzzy_w']:7.2f}  {t2['constant_w']:8.2f}  "
        f"{t2['linear_w']:21.2f}  {t2['linear_cascade_w']:10.2f}  ({t2['n_samples']} samples)"
    )
    best_linear = min(t2["linear_w"], t2["linear_cascade_w"])
    if not b["fuzzy_beats_linear"]:
        print(
            "warning: the fuzzy model does NOT beat the linear regression on held-out "
            f"data ({t2['fuzzy_w']:.2f} W against {best_linear:.2f} W)"
        )
    for kind, why in b.get("refused", {}).items():
        print(f"warning: the {kind} model was refused: {why}")
    how = "chosen by --model auto" if b["model_setting"] == "auto" else "as asked by --model"
    kind = b["linear_model"] if b["model"] == "linear" else "fuzzy"
    print(f"model written: {kind} ({how})")


def run(args: argparse.Namespace) -> int:
    if args.particles < 2 or args.iterations < 1:
        raise UserError("--particles must be >= 2 and --iterations >= 1")
    if args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if args.e_p_lead_s is not None and not (
        math.isfinite(args.e_p_lead_s) and args.e_p_lead_s >= 0
    ):
        raise UserError(
            f"--e-p-lead-s must be a finite number of seconds >= 0, got {args.e_p_lead_s}"
        )
    _check_out(args.out)
    records = _load(args.logs)
    try:
        samples, selections = power_samples(records)
        validation = None
        if args.validation:
            validation, vsel = power_samples(_load(args.validation), first_flight_id=10_000)
            selections += vsel
    except ValueError as exc:
        raise UserError(str(exc)) from None
    for s in selections:
        print(
            f"{s.source}: {s.kept} of {s.total} samples in flight "
            f"(in air {s.in_air}, settled {s.settled}, powered {s.powered})"
        )
    kw: dict[str, Any] = {
        "n_particles": args.particles, "n_iterations": args.iterations,
        "workers": args.workers, "model": args.model,
    }  # fmt: skip
    if args.maf_window is not None:
        kw["maf_window"] = args.maf_window
    if args.e_p_lead_s is not None:
        kw["e_p_lead_s"] = args.e_p_lead_s
    settings = TrainingSettings(**kw)
    bar = None if args.no_progress else ProgressBar(sys.stderr)
    started = time.perf_counter()
    try:
        model = train_power_model(
            samples, np.random.default_rng(args.seed), validation=validation,
            settings=settings, progress=bar,
        )  # fmt: skip
    except ValueError as exc:
        raise UserError(f"training failed: {exc}") from None
    finally:
        if bar is not None:
            bar.close()
    training = dict(model.training)
    training["logs"] = list(args.logs)
    training["validation_logs"] = list(args.validation or [])
    training["seed"] = args.seed
    training["selection_rule"] = "app.logs.training (in air, armed, settled 3 s, powered)"
    out = model.to_dict()
    out["training"] = training
    try:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    except OSError as exc:
        raise UserError(f"{args.out}: cannot write: {exc.strerror or exc}") from None
    t1, t2 = model.training["subsystem1"], model.training["subsystem2"]
    v = model.validation
    print(f"samples: {len(samples)} in flight ({samples.sample_period_s:g} s period)")
    print(f"subsystem 1: M1 = {t1['clusters']} clusters, m1 = {t1['fcm_exponent_m']:.3f} (fuzzy)")
    print(f"subsystem 2: M2 = {t2['clusters']} clusters, m2 = {t2['fcm_exponent_m']:.3f} (fuzzy)")
    print(
        f"validation |e_p|: mean {v['mean_abs_error_w']:.2f} W, max {v['max_abs_error_w']:.2f} W "
        f"({v['n_samples']} samples)"
    )
    s1 = v.get("subsystem1", {})
    if s1:
        print(
            f"subsystem 1 validation |e_p|: mean {s1['mean_abs_error_w']:.2f} W, "
            f"max {s1['max_abs_error_w']:.2f} W"
        )
    _print_baselines(model.training["baselines"])
    print(f"trained in {time.perf_counter() - started:.1f} s; wrote {args.out}")
    return 0
