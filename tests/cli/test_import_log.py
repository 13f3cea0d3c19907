import subprocess
import sys
from pathlib import Path

import numpy as np

from app.cli import main
from app.logs import read_record_csv

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
ROOT = Path(__file__).resolve().parents[2]


def test_import_log_writes_record_and_summary(tmp_path: Path, capsys) -> None:
    out = tmp_path / "rec.csv"
    status = main(["import-log", str(DATA / "ardupilot-octo-power-module.log"), "--out", str(out)])
    text = capsys.readouterr().out
    assert status == 0
    assert "duration:      164.4 s" in text
    assert "airborne:" in text and " s\n" in text
    assert "voltage_v:     13.35 .. 15.11 V" in text
    assert "current_a:" in text and " A (68 measured samples)" in text
    assert "current_a    0.4 Hz" in text
    assert "warnings:      1" in text
    rec = read_record_csv(out)
    assert len(rec) == 1645
    assert np.nanmax(rec["current_a"]) > 25.0
    assert int(rec.valid["current_a"].sum()) == 68


def test_import_log_refuses_a_log_without_current(capsys) -> None:
    status = main(["import-log", str(DATA / "px4-sitl-sample_px4_events.ulg")])
    err = capsys.readouterr().err
    assert status == 2
    assert "no battery current" in err and "Traceback" not in err
    assert main(["import-log", str(DATA / "px4-sitl-sample_px4_events.ulg"),
                 "--allow-no-current"]) == 0  # fmt: skip
    assert "current_a:     no data" in capsys.readouterr().out


def test_import_log_bad_file(tmp_path: Path, capsys) -> None:
    p = tmp_path / "x.ulg"
    p.write_bytes(b"not a log at all")
    assert main(["import-log", str(p)]) == 2
    assert "unrecognised flight log" in capsys.readouterr().err


def test_import_log_subprocess(tmp_path: Path) -> None:
    out = tmp_path / "r.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "app", "import-log", str(DATA / "px4-real-esc_status_log.ulg"),
         "--out", str(out), "--with-metadata"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "duration:      39.5 s" in proc.stdout
    rec = read_record_csv(out)
    assert rec.metadata["battery_instance"] == 0
