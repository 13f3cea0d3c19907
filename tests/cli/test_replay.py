import json
import math
import subprocess
import sys
from pathlib import Path

from app.cli import main

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
ROOT = Path(__file__).resolve().parents[2]
MECH = str(DATA / "ardupilot-copter-mechanical_fail.log")


def test_trained_on_first_part_replayed_on_rest(tmp_path: Path, capsys) -> None:
    """Done-when: train on 0-70 s of the mechanical-failure flight, replay 70 s-end."""
    model = tmp_path / "m.json"
    assert main(["train-power", f"{MECH}@0:70", "--particles", "8", "--iterations", "10",
                 "--seed", "0", "--out", str(model), "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    plot = tmp_path / "replay.png"
    status = main(["replay", f"{MECH}@70:", "--vehicle", "paper-hexarotor",
                   "--power-model", str(model), "--interval", "5", "--json",
                   "--plot", str(plot)])  # fmt: skip
    assert status == 0
    out = json.loads(capsys.readouterr().out)
    assert math.isfinite(out["max_abs_error_s"]) and math.isfinite(out["mean_abs_error_s"])
    assert 0 < out["mean_abs_error_s"] <= out["max_abs_error_s"] < 15.0
    assert abs(out["flight_time_s"] - 40.1) < 0.05
    assert len(out["timeline"]) == 9
    assert sum(out["histogram"]["counts"]) == 9
    assert any("OCV range" in w for w in out["warnings"])  # 4S log, 3S profile battery
    assert plot.stat().st_size > 10_000


def test_replay_text_output_and_errors(capsys) -> None:
    px4 = str(DATA / "px4-real-esc_status_log.ulg")
    assert main(["replay", px4, "--vehicle", "paper-hexarotor"]) == 0
    text = capsys.readouterr().out
    assert "max |E_R - E^_R| / P_m:" in text and "% of the flight time" in text
    assert "EKF vs coulomb counting" in text
    assert main(["replay", px4, "--vehicle", "no-such-vehicle"]) == 2
    assert "no-such-vehicle" in capsys.readouterr().err


def test_replay_subprocess_json() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "app", "replay", str(DATA / "ardupilot-octo-power-module.log"),
         "--vehicle", "paper-hexarotor", "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in ("max_abs_error_s", "mean_abs_error_s", "flight_time_s", "timeline"):
        assert key in out
    assert out["flight_time_s"] > 150
