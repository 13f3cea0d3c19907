"""Bad command-line input is refused with one clear line and exit status 2, early."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.record import FlightRecord
from app.logs.csv_record import write_record_csv
from app.logs.loader import load_flight_log

ROOT = Path(__file__).resolve().parents[2]
LOGS = ROOT / "tests" / "data" / "logs"
MECH = str(LOGS / "ardupilot-copter-mechanical_fail.log")
BOX = str(ROOT / "tests" / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan")
HPPC = ROOT / "tests" / "data" / "battery" / "ornl-cell-hppc-25c.csv"
FAST = ["--particles", "4", "--iterations", "2", "--no-progress"]


def _fails(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """Run ``argv``, expect exit 2 before any log is read, return the error line."""
    assert main(argv) == 2
    cap = capsys.readouterr()
    assert " samples in flight" not in cap.out  # refused before loading the logs
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    return lines[0]


# --- train-power ---------------------------------------------------------------------------


@pytest.mark.parametrize("lead", ["nan", "inf", "-1"])
def test_train_power_rejects_bad_lead(tmp_path: Path, capsys, lead: str) -> None:
    out = tmp_path / "m.json"
    err = _fails(capsys, ["train-power", MECH, "--e-p-lead-s", lead, "--out", str(out), *FAST])
    assert "--e-p-lead-s must be a finite number of seconds >= 0" in err
    assert "cannot convert" not in err and not out.exists()


@pytest.mark.parametrize("window", ["-5:10", "abc"])
def test_train_power_bad_window_is_not_a_missing_file(tmp_path: Path, capsys, window: str) -> None:
    err = _fails(capsys, ["train-power", f"{MECH}@{window}", "--out", str(tmp_path / "m.json")])
    assert f"bad time window '{window}': use LOG@START:END in seconds, START >= 0" in err
    assert "no such file" not in err


def test_train_power_rejects_unwritable_out_before_training(tmp_path: Path, capsys) -> None:
    err = _fails(capsys, ["train-power", MECH, "--out", "/proc/m.json", *FAST])
    assert "--out /proc/m.json: cannot create files in /proc" in err
    err = _fails(capsys, ["train-power", MECH, "--out", str(tmp_path), *FAST])
    assert f"--out {tmp_path}: is a directory" in err
    missing = tmp_path / "no" / "m.json"
    err = _fails(capsys, ["train-power", MECH, "--out", str(missing), *FAST])
    assert f"the directory {tmp_path / 'no'} does not exist" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # the write probe left nothing


@pytest.mark.parametrize("workers", ["0", "-2"])
def test_train_power_rejects_workers_below_one(tmp_path: Path, capsys, workers: str) -> None:
    out = tmp_path / "m.json"
    err = _fails(capsys, ["train-power", MECH, "--workers", workers, "--out", str(out), *FAST])
    assert f"--workers must be >= 1, got {workers}" in err


def test_train_power_help_shows_a_plain_percent() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "app", "train-power", "--help"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "leave one flight out" in proc.stdout and "%%" not in proc.stdout


# --- fit-battery -----------------------------------------------------------------------------


@pytest.mark.parametrize("volts", ["-4", "0"])
def test_fit_battery_rejects_non_positive_voltage(tmp_path: Path, capsys, volts: str) -> None:
    lines = HPPC.read_text(encoding="utf-8").splitlines(keepends=True)[:200]
    cells = lines[5].split(",")
    cells[9] = volts  # Voltage(V) of line 6
    lines[5] = ",".join(cells)
    path = tmp_path / "bad.csv"
    path.write_text("".join(lines), encoding="utf-8")
    assert main(["fit-battery", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: line 6: Voltage(V) '{volts}' is not positive" in err


# --- replay ----------------------------------------------------------------------------------


def _record_with(tmp_path: Path, column: str, value: float) -> Path:
    rec = load_flight_log(MECH)
    data = {k: np.array(v, dtype=float) for k, v in rec.data.items()}
    air = np.flatnonzero(data["in_air"] == 1)
    k = int(air[air.size // 2])
    data[column][k] = value
    valid = {c: np.asarray(rec.valid.get(c, np.isfinite(rec.data[c])), dtype=bool) for c in data}
    valid[column][k] = True
    path = tmp_path / "bad-record.csv"
    write_record_csv(FlightRecord(data=data, valid=valid, source=rec.source), path)
    return path


def test_replay_rejects_negative_voltage(tmp_path: Path, capsys) -> None:
    path = _record_with(tmp_path, "voltage_v", -12.0)
    assert main(["replay", str(path), "--vehicle", "paper-hexarotor"]) == 2
    cap = capsys.readouterr()
    assert "SoC" not in cap.out
    assert f"{path}: voltage_v is -12 V at t = " in cap.err
    assert "a battery voltage must be > 0" in cap.err


def test_replay_rejects_nan_current_marked_measured(tmp_path: Path, capsys) -> None:
    path = _record_with(tmp_path, "current_a", float("nan"))
    assert main(["replay", str(path), "--vehicle", "paper-hexarotor"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: current_a is nan at t = " in err and "marked measured" in err


# --- evaluate --------------------------------------------------------------------------------


def test_evaluate_rejects_directory_or_non_png_plot(tmp_path: Path, capsys) -> None:
    plot_dir = tmp_path / "plots"
    plot_dir.mkdir()
    assert main(["evaluate", BOX, "--plot", str(plot_dir)]) == 2
    cap = capsys.readouterr()
    assert f"--plot {plot_dir}: is a directory" in cap.err and "GO" not in cap.out
    assert main(["evaluate", BOX, "--plot", str(tmp_path / "mission.pdf")]) == 2
    assert "the name must end in .png" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plots"]  # nothing written
    assert main(["evaluate", BOX, "--plot", str(tmp_path / "mission.PNG")]) == 0
    assert (tmp_path / "mission.PNG").stat().st_size > 10_000
