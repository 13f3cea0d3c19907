import json
from pathlib import Path

from app.cli import main
from app.core.power import PowerModel

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
MECH = str(DATA / "ardupilot-copter-mechanical_fail.log")


def test_train_power_prints_choice_and_validation(tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.json"
    args = ["train-power", f"{MECH}@0:70", "--validation", f"{MECH}@70:93"]
    args += ["--particles", "6", "--iterations", "4", "--seed", "1", "--out", str(out)]
    status = main(args)
    cap = capsys.readouterr()
    assert status == 0, cap.err
    assert "subsystem 1: M1 = " in cap.out and "m1 = " in cap.out
    assert "subsystem 2: M2 = " in cap.out
    assert "validation |e_p|: mean " in cap.out and " W, max " in cap.out
    assert "[" in cap.err and "4/4" in cap.err  # the progress bar reached the end
    model = PowerModel.from_dict(json.loads(out.read_text()))
    assert 2 <= model.subsystem1.n_clusters <= 20
    assert 0 < model.validation["mean_abs_error_w"] <= model.validation["max_abs_error_w"]
    data = json.loads(out.read_text())
    assert data["training"]["seed"] == 1
    assert data["training"]["validation_logs"] == [f"{MECH}@70:93"]


def test_train_power_errors(tmp_path: Path, capsys) -> None:
    sitl = str(DATA / "px4-sitl-sample_px4_events.ulg")
    assert main(["train-power", sitl, "--out", str(tmp_path / "m.json")]) == 2
    assert "no battery current" in capsys.readouterr().err
    assert main(["train-power", f"{MECH}@500:600", "--out", str(tmp_path / "m.json")]) == 2
    assert "no samples between" in capsys.readouterr().err
