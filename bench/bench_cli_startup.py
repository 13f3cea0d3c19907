"""CLI start-up time: this tree against a baseline tree (issue 11, lazy subcommand imports).

Runs each command N times in a fresh interpreter and prints min and median wall time, and
the modules the command imported (from ``python -X importtime``), for this tree and, with
``--baseline DIR``, for another checkout (``git archive <commit> | tar -x -C DIR``).

    python bench/bench_cli_startup.py --baseline /tmp/fm-before -n 7
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BOX = REPO / "tests" / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
COMMANDS = {
    "--help": ["--help"],
    "evaluate --help": ["evaluate", "--help"],
    "evaluate --json": ["evaluate", str(BOX), "--json"],
    "make-vehicle --help": ["make-vehicle", "--help"],
}


def run(tree: Path, argv: list[str], n: int) -> tuple[float, float, int]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        cmd = [sys.executable, "-m", "app", *argv]
        subprocess.run(cmd, cwd=tree, env=env, check=False, **quiet)
        times.append(time.perf_counter() - t0)
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "app", *argv],
        cwd=tree, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    n_modules = sum(1 for line in proc.stderr.splitlines() if line.startswith("import time:"))
    return min(times), statistics.median(times), n_modules


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="another checkout to compare with")
    ap.add_argument("-n", type=int, default=5, help="runs per command (default 5)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    print(f"bare interpreter: {time.perf_counter() - t0:.3f} s")
    print(f"{'command':<22} {'tree':<9} {'min s':>7} {'median s':>9} {'modules':>8}")
    for name, argv in COMMANDS.items():
        rows = [("this", REPO)] + ([("baseline", args.baseline)] if args.baseline else [])
        res = {}
        for label, tree in rows:
            res[label] = run(tree, argv, args.n)
            lo, med, mods = res[label]
            print(f"{name:<22} {label:<9} {lo:7.3f} {med:9.3f} {mods:8d}")
        if "baseline" in res:
            print(f"{'':<22} {'ratio':<9} {res['this'][0] / res['baseline'][0]:7.2f} "
                  f"{res['this'][1] / res['baseline'][1]:9.2f}  (this / baseline)")  # fmt: skip


if __name__ == "__main__":
    main()
