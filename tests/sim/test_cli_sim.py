import subprocess
import sys
from pathlib import Path

from app.cli import main
from app.logs.csv_record import read_record_csv


def test_offline_writes_record_with_truth_columns(tmp_path, capsys):
    out = tmp_path / "v.csv"
    status = main(
        [
            "sim",
            "validation",
            "--offline",
            "--log",
            str(out),
            "--seed",
            "2",
            "--fault",
            "rotor-efficiency=0.9@100",
        ]
    )
    assert status == 0
    text = capsys.readouterr().out
    assert "end: mission_complete" in text and "true margin" in text
    rec = read_record_csv(out)
    assert {"true_soc", "true_ocv_v", "true_power_w"} <= set(rec.data)
    assert rec.metadata["end_reason"] == "mission_complete"
    assert 3000 < len(rec) < 4500


def test_bad_fault_and_offline_without_log_are_user_errors(capsys):
    assert main(["sim", "validation", "--offline", "--log", "x.csv", "--fault", "bad=1"]) == 2
    assert "unknown fault" in capsys.readouterr().err
    assert main(["sim", "validation", "--offline"]) == 2
    assert "--log" in capsys.readouterr().err
    assert (
        main(["sim", "validation", "--url", "udpout:192.168.1.5:14540", "--max-wall-s", "1"]) == 2
    )
    assert "loopback" in capsys.readouterr().err


def test_training_generator_cli(tmp_path, capsys):
    assert main(["sim", "--training", "2", "--out-dir", str(tmp_path)]) == 0
    assert len(list(tmp_path.glob("training-*.csv"))) == 2


def test_subprocess_live_run_for_one_second(tmp_path):
    log = tmp_path / "live.csv"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "sim",
            "validation",
            "--url",
            "udpout:127.0.0.1:14977",
            "--speedup",
            "20",
            "--max-wall-s",
            "1.5",
            "--log",
            str(log),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert r.returncode == 0, r.stderr
    assert "flying" in r.stdout and "end: time_limit" in r.stdout
    rec = read_record_csv(log)
    assert rec["time_s"][-1] > 15  # ~20x real time
