import json
from pathlib import Path

import pytest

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
    # stderr is not a terminal here: plain progress lines, no "\r" frames, to the end
    assert "\r" not in cap.err
    assert "subsystem 1: iteration 4/4" in cap.err and "subsystem 2: iteration 4/4" in cap.err
    model = PowerModel.from_dict(json.loads(out.read_text()))
    assert 2 <= model.subsystem1.n_clusters <= 20
    assert 0 < model.validation["mean_abs_error_w"] <= model.validation["max_abs_error_w"]
    data = json.loads(out.read_text())
    # Eq. (19) from the file: J = w1 mean|e_p| + w2 M for both chosen candidates, with the
    # validation statistics written beside them (measured J1 = 184.449 + 0.5 * 2,
    # J2 = 18.788 + 0.5 * 17).
    t, v = data["training"], data["validation"]
    w1, w2 = t["settings"]["w1"], t["settings"]["w2"]
    assert (w1, w2) == (1.0, 0.5)  # the defaults (ERRATA 6)
    maes = {"subsystem1": v["subsystem1"]["mean_abs_error_w"], "subsystem2": v["mean_abs_error_w"]}
    for name, mae in maes.items():
        assert t[name]["cost"] == pytest.approx(w1 * mae + w2 * t[name]["clusters"], rel=1e-12)
        assert t[name]["clusters"] == data[name]["clusters"]
    assert data["subsystem2"]["clusters"] == model.subsystem2.n_clusters
    # the printed summary is the file's
    assert f"validation |e_p|: mean {v['mean_abs_error_w']:.2f} W" in cap.out
    assert data["training"]["seed"] == 1
    assert data["training"]["validation_logs"] == [f"{MECH}@70:93"]


def test_train_power_errors(tmp_path: Path, capsys) -> None:
    sitl = str(DATA / "px4-sitl-sample_px4_events.ulg")
    assert main(["train-power", sitl, "--out", str(tmp_path / "m.json")]) == 2
    assert "no battery current" in capsys.readouterr().err
    assert main(["train-power", f"{MECH}@500:600", "--out", str(tmp_path / "m.json")]) == 2
    assert "no samples between" in capsys.readouterr().err
