"""CLI start-up time: this tree against a baseline tree (issue 11, lazy subcommand imports).

Runs each command N times in a fresh interpreter and prints min and median CPU time (the
children's user + sys: the machine is shared), and the modules the command imported (from
``python -X importtime``), for this tree and, with ``--baseline DIR``, for another checkout
(``git archive <commit> | tar -x -C DIR``). The floor, measured in the same run, is
``python -c "import numpy, scipy"``; the budget (issue 22) is ``evaluate --json`` within
1.5x of it, printed as met or missed.

    python bench/bench_cli_startup.py --baseline /tmp/fm-before -n 7
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BOX = REPO / "tests" / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
COMMANDS = {
    "--help": ["--help"],
    "evaluate --help": ["evaluate", "--help"],
    "evaluate --json": ["evaluate", str(BOX), "--json"],
    "make-vehicle --help": ["make-vehicle", "--help"],
}


BUDGET_VS_FLOOR = 1.5


def cpu_s(cmd: list[str], *, cwd: Path, env: dict[str, str]) -> float:
    """User + sys CPU seconds of one run of ``cmd`` (its children's rusage delta)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    subprocess.run(cmd, cwd=cwd, env=env, check=False, **quiet)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run(tree: Path, argv: list[str], n: int) -> tuple[float, float, int]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    times = [cpu_s([sys.executable, "-m", "app", *argv], cwd=tree, env=env) for _ in range(n)]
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
    env = dict(os.environ)
    bare = min(cpu_s([sys.executable, "-c", "pass"], cwd=REPO, env=env) for _ in range(args.n))
    floor_cmd = [sys.executable, "-c", "import numpy, scipy"]
    floor = statistics.median(cpu_s(floor_cmd, cwd=REPO, env=env) for _ in range(args.n))
    print(f"bare interpreter: {bare:.3f} s CPU; floor `import numpy, scipy`: {floor:.3f} s CPU")
    print(f"{'command':<22} {'tree':<9} {'min s':>7} {'median s':>9} {'modules':>8}")
    for name, argv in COMMANDS.items():
        rows = [("this", REPO)] + ([("baseline", args.baseline)] if args.baseline else [])
        res = {}
        for label, tree in rows:
            res[label] = run(tree, argv, args.n)
            lo, med, mods = res[label]
            print(f"{name:<22} {label:<9} {lo:7.3f} {med:9.3f} {mods:8d}")
        if name == "evaluate --json":
            ratio = res["this"][1] / floor
            verdict = "met" if ratio <= BUDGET_VS_FLOOR else "MISSED"
            print(f"{'':<22} {'vs floor':<9} {ratio:17.2f}  budget {BUDGET_VS_FLOOR}x: {verdict}")
        if "baseline" in res:
            print(f"{'':<22} {'ratio':<9} {res['this'][0] / res['baseline'][0]:7.2f} "
                  f"{res['this'][1] / res['baseline'][1]:9.2f}  (this / baseline)")  # fmt: skip


if __name__ == "__main__":
    main()
