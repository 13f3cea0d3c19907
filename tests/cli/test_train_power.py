import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.power import PowerModel
from app.logs.csv_record import write_record_csv
from app.sim.training import training_flights

DATA = Path(__file__).resolve().parents[1] / "data" / "logs"
MECH = str(DATA / "ardupilot-copter-mechanical_fail.log")


def test_train_power_prints_choice_and_validation(tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.json"
    args = ["train-power", f"{MECH}@0:70", "--validation", f"{MECH}@70:93"]
    args += ["--particles", "6", "--iterations", "4", "--seed", "1", "--out", str(out)]
    status = main([*args, "--model", "fuzzy"])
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
    assert (w1, w2) == (1.0, 0.05)  # the defaults (ERRATA 6)
    maes = {"subsystem1": v["subsystem1"]["mean_abs_error_w"], "subsystem2": v["mean_abs_error_w"]}
    for name, mae in maes.items():
        assert t[name]["cost"] == pytest.approx(w1 * mae + w2 * t[name]["clusters"], rel=1e-12)
        assert t[name]["clusters"] == data[name]["clusters"]
    assert data["subsystem2"]["clusters"] == model.subsystem2.n_clusters
    # the printed summary is the file's
    assert f"validation |e_p|: mean {v['mean_abs_error_w']:.2f} W" in cap.out
    assert data["training"]["seed"] == 1
    assert data["training"]["validation_logs"] == [f"{MECH}@70:93"]
    # the baselines on the same held-out samples, printed and stored
    b = data["training"]["baselines"]
    assert b["holdout"] == "separate validation flights (1)" and b["model"] == "fuzzy"
    t2 = b["subsystem2_targets"]
    assert t2["fuzzy_w"] == pytest.approx(v["mean_abs_error_w"], rel=1e-12)
    assert f"subsystem 2 targets   {t2['fuzzy_w']:7.2f}  {t2['constant_w']:8.2f}" in cap.out
    assert "model written: fuzzy (as asked by --model)" in cap.out
    sel = b["selection"]
    assert sel["chosen"] == "fuzzy" and sel["runner_up"] == "linear"
    verb = "won by" if sel["margin_w"] >= 0 else "LOST by"
    assert f"fuzzy {verb} {abs(sel['margin_w']):.2f} W" in cap.out
    assert f"fuzzy {sel['held_out_w']['fuzzy']:.2f} W" in cap.out
    assert ("does NOT beat" in cap.out) == (not b["fuzzy_beats_linear"])
    # this old DataFlash log has no wind estimate (no XKF2/NKF2): stored and said as such
    assert [d["wind"] for d in data["training"]["provenance"]["logs"]] == [None, None]
    assert "wind: none of the training logs has a wind estimate" in cap.out


def test_train_power_states_the_wind_of_its_training_flights(tmp_path: Path, capsys) -> None:
    # two simulated flights in known winds (the record CSV's wind columns); the printed
    # and stored figures are the logs' own: mean vector over the airborne samples
    logs = []
    flights = training_flights(2, np.random.default_rng(3), duration_s=120.0)
    for k, (w_n, w_e) in enumerate(((-2.0, 0.0), (0.0, 3.0))):
        rec = flights[k].record
        n = len(rec)
        rec.data["wind_n_mps"], rec.data["wind_e_mps"] = np.full(n, w_n), np.full(n, w_e)
        logs.append(tmp_path / f"f{k}.csv")
        write_record_csv(rec, logs[-1])
    out = tmp_path / "m.json"
    argv = ["train-power", *map(str, logs), "--particles", "4", "--iterations", "2"]
    status = main([*argv, "--no-progress", "--out", str(out)])
    cap = capsys.readouterr()
    assert status == 0, cap.err
    winds = [d["wind"] for d in json.loads(out.read_text())["training"]["provenance"]["logs"]]
    assert [w["mean_speed_mps"] for w in winds] == pytest.approx([2.0, 3.0])
    # air moving south comes from the north (0 deg), air moving east from the west (270 deg)
    assert [w["from_deg"] for w in winds] == pytest.approx([0.0, 270.0])
    assert "wind in the training flights (2 of 2 logs with an estimate): 2.0 to 3.0 m/s" in cap.out
    assert "f1.csv: 3.0 m/s from 270 deg, up to 3.0 m/s" in cap.out


def test_train_power_refuses_a_linear_model_with_negative_hover_power(
    tmp_path: Path, capsys
) -> None:
    """0-70 s of the failure log never hovers: the v_h^2 regression goes negative at v_h = 0."""
    out = tmp_path / "lin.json"
    args = ["train-power", f"{MECH}@0:70", "--particles", "4", "--iterations", "2"]
    assert main([*args, "--model", "linear", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "the linear model is refused: subsystem 2 predicts -" in err and "v_h = 0.0" in err
    assert not out.exists()  # nothing written half-way
    assert main([*args, "--out", str(out), "--no-progress"]) == 0  # auto: falls back to fuzzy
    cap = capsys.readouterr().out
    assert "one flight only: 4 contiguous blocks" in cap
    assert "warning: the linear model was refused" in cap
    assert "model written: fuzzy (chosen by --model auto)" in cap
    assert json.loads(out.read_text())["training"]["model"] == "fuzzy"


def test_train_power_errors(tmp_path: Path, capsys) -> None:
    sitl = str(DATA / "px4-sitl-sample_px4_events.ulg")
    assert main(["train-power", sitl, "--out", str(tmp_path / "m.json")]) == 2
    assert "no battery current" in capsys.readouterr().err
    assert main(["train-power", f"{MECH}@500:600", "--out", str(tmp_path / "m.json")]) == 2
    assert "no samples between" in capsys.readouterr().err
