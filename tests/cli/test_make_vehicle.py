"""``flightmargin make-vehicle``: composing, rescaling, validating and using a profile."""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.power import FuzzySubsystem, PowerModel
from app.core.replay import replay_flight
from app.logs.selection import load_log_argument
from app.profiles import load_vehicle
from app.services.documents import dump_battery

REPO = Path(__file__).resolve().parents[2]
HPPC = REPO / "tests" / "data" / "battery" / "ornl-cell-hppc-25c.csv"
MISSION = REPO / "tests" / "data" / "missions" / "ardupilot__copter_mission.txt"
LOG_4S = REPO / "tests" / "data" / "logs" / "ardupilot-copter-mechanical_fail.log"
OCV_WARNING = "outside the profile battery's OCV range"
MISMATCH_WARNING = "far from what the profile's battery model predicts"


@pytest.fixture(scope="module")
def fitted_4s(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``fit-battery --series 4 --json`` of the ORNL cell, as a user would save it."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(["fit-battery", str(HPPC), "--json", "--series", "4", "--name", "leaf4s"])
    assert status == 0
    path = tmp_path_factory.mktemp("battery") / "leaf4s.json"
    path.write_text(out.getvalue(), encoding="utf-8")
    return path


def _power_model() -> PowerModel:
    """A power model unlike the paper's (3 and 2 clusters), as train-power would write."""
    s1 = FuzzySubsystem(
        centers=np.array([[-2.0, 0.0], [0.0, 4.0], [1.5, 9.0]]),
        m=1.8,
        consequents=np.array([[-30.0, 2.0, 420.0], [-25.0, 3.0, 400.0], [-20.0, 6.0, 380.0]]),
        inputs=("v_v_mps", "v_h_mps"),
    )
    s2 = FuzzySubsystem(
        centers=np.array([[0.0, 2.0, 0.0], [0.5, 8.0, 10.0]]),
        m=2.2,
        consequents=np.array([[-28.0, 2.5, 0.9, 410.0], [-22.0, 5.0, 1.0, 390.0]]),
        inputs=("v_v_mps", "v_h_mps", "e_p_w"),
    )
    return PowerModel(
        subsystem1=s1,
        subsystem2=s2,
        maf_window=20,
        sample_period_s=0.1,
        validation={"mean_abs_error_w": 7.5, "max_abs_error_w": 40.0, "n_samples": 100},
        training={"source": "test"},
    )


@pytest.fixture()
def power_json(tmp_path: Path) -> Path:
    path = tmp_path / "power.json"
    path.write_text(json.dumps(_power_model().to_dict()), encoding="utf-8")
    return path


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = main(["make-vehicle", *argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_compose_fitted_battery_and_power_model_round_trips(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, fitted_4s: Path, power_json: Path
) -> None:
    out = tmp_path / "quad.json"
    status, text, _ = _run(
        capsys, "--out", str(out), "--battery", str(fitted_4s), "--power-model", str(power_json),
        "--name", "leaf quad", "--mass-kg", "2.4", "--cruise-speed-mps", "7",
        "--soc-s", "0.15", "--delta-t-max", "0.8",
    )  # fmt: skip
    assert status == 0
    vehicle = load_vehicle(out)
    battery_in = json.loads(fitted_4s.read_text(encoding="utf-8"))
    assert vehicle.name == "leaf quad"
    # the fitted battery, exactly (the document adds kind and version)
    assert dump_battery(vehicle.battery) == battery_in
    assert (battery_in["kind"], battery_in["version"]) == ("flightmargin.battery/1", 1)
    assert (vehicle.battery.cells_series, vehicle.battery.cells_parallel) == (4, 1)
    model = _power_model()
    vv, vh = np.array([-2.0, 0.0, 1.0, 0.5]), np.array([0.0, 5.0, 10.0, 3.0])
    np.testing.assert_array_equal(
        vehicle.power_model.power_now_w(vv, vh), model.power_now_w(vv, vh)
    )
    np.testing.assert_array_equal(
        vehicle.power_model.power_ahead_w(vv, vh, 5.0), model.power_ahead_w(vv, vh, 5.0)
    )
    assert vehicle.power_model.maf_window == 20
    assert vehicle.power_model.validation["mean_abs_error_w"] == 7.5
    # the fitted pack is 4S, the base paper pack 3S: V_b,s = 9.6 V x 4/3
    assert vehicle.margin.v_b_s_v == pytest.approx(12.8)
    assert vehicle.margin.soc_s == 0.15 and vehicle.margin.delta_t_max == 0.8
    assert vehicle.navigation.cruise_speed_mps == 7.0
    assert vehicle.navigation.climb_speed_mps == 3.0  # kept from the base
    assert vehicle.mass_kg == 2.4 and vehicle.rotors == 6
    assert "battery from" in vehicle.description
    # the summary, with units
    b = vehicle.battery
    hover = float(model.power_now_w(0.0, 0.0)[0])
    assert f"capacity Q_B          {b.capacity_ah:.3f} Ah" in text
    assert f"nominal voltage       {b.nominal_voltage_v:.3f} V" in text
    assert f"energy E_T (Eq. 38)   {b.energy_total_j / 1e3:.2f} kJ" in text
    assert f"R_i                 {b.ecm.r_i_ohm * 1e3:.3f} mOhm" in text
    assert "M1 = 3 clusters, m1 = 1.8000" in text
    assert "M2 = 2 clusters, m2 = 2.2000" in text
    assert f"hover power           {hover:.1f} W" in text
    assert "V_b,s                 12.80 V" in text and "3S -> 4S" in text
    assert "SoC_s                 0.150" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["power.json", "quad.json"]


def test_rescale_paper_pack_to_4s(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "paper4s.json"
    status, text, _ = _run(capsys, "--out", str(out), "--cells-series", "4")
    assert status == 0
    paper = load_vehicle("paper-hexarotor")
    v = load_vehicle(out)
    b = v.battery
    assert v.name == "paper4s"
    assert (b.cells_series, b.cells_parallel) == (4, 1)
    assert b.nominal_voltage_v == pytest.approx(14.8)
    assert b.capacity_ah == pytest.approx(4.0)
    assert b.energy_total_j == pytest.approx(4 * 14.8 * 3600)
    assert b.ecm.r_i_ohm == pytest.approx(paper.battery.ecm.r_i_ohm * 4 / 3)
    assert b.ecm.r_d_ohm == pytest.approx(paper.battery.ecm.r_d_ohm * 4 / 3)
    assert b.ecm.tau_s == pytest.approx(paper.battery.ecm.tau_s)
    assert float(b.ocv_of_soc(1.0)) == pytest.approx(float(paper.battery.ocv_of_soc(1.0)) * 4 / 3)
    assert v.margin.v_b_s_v == pytest.approx(12.8)
    assert "213.12 kJ" in text and "14.800 V" in text and "55.467 mOhm" in text
    assert "scaled from 9.60 V with the cells in series, 3S -> 4S" in text


def test_given_v_b_s_and_capacity_win(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "v.json"
    status, text, _ = _run(
        capsys, "--out", str(out), "--cells-series", "4", "--cells-parallel", "2",
        "--v-b-s", "13.2", "--capacity-ah", "10",
    )  # fmt: skip
    assert status == 0
    v = load_vehicle(out)
    assert v.margin.v_b_s_v == 13.2
    assert "13.20 V (3.300 V per cell) (given)" in text
    assert v.battery.capacity_ah == 10.0
    assert v.battery.ecm.c_t_f == pytest.approx(36000.0)  # eta kept
    assert v.battery.ecm.r_i_ohm == pytest.approx(0.0416 * 4 / 3 / 2)  # 4S2P, not the capacity


def test_from_a_written_profile_keeps_it(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    first = tmp_path / "a.json"
    assert _run(capsys, "--out", str(first), "--cells-series", "4")[0] == 0
    second = tmp_path / "b.json"
    status, text, _ = _run(capsys, "--out", str(second), "--from", str(first), "--mass-kg", "2")
    assert status == 0
    a, b = load_vehicle(first), load_vehicle(second)
    assert b.battery.to_dict() == a.battery.to_dict()
    assert b.margin.v_b_s_v == pytest.approx(12.8)  # same 4S: not scaled again
    assert b.mass_kg == 2.0 and b.name == "b"
    assert "scaled from" not in text


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("make_args", "message"),
    [
        (lambda d: ["--battery", str(d / "nope.json")], "--battery {d}/nope.json: no such file"),
        (
            lambda d: ["--battery", str(_write(d / "bad.json", "{not json"))],
            "--battery {d}/bad.json: not valid JSON",
        ),
        (
            lambda d: [
                "--battery",
                str(_write(d / "pm.json", json.dumps(_power_model().to_dict()))),
            ],
            "--battery {d}/pm.json, field kind: is a power model, not a battery (expected kind "
            "'flightmargin.battery') (use --power-model)",
        ),
        (
            lambda d: ["--power-model", str(_write(d / "b.json", json.dumps({"ecm": {}})))],
            "--power-model {d}/b.json: is a battery, not a power model (use --battery)",
        ),
        (
            lambda d: ["--power-model", str(_write(d / "list.json", "[1, 2]"))],
            "--power-model {d}/list.json: a power model must be a JSON object, got a JSON array",
        ),
        (
            lambda d: ["--battery", str(_write(d / "half.json", json.dumps({"name": "x"})))],
            "--battery {d}/half.json, field capacity_ah: is missing (and",
        ),
        (lambda d: ["--capacity-ah", "-2"], "--capacity-ah must be positive, got -2.0"),
        (lambda d: ["--capacity-ah", "nan"], "--capacity-ah must be a finite number"),
        (lambda d: ["--from", str(d / "missing.json")], "--from {d}/missing.json: no such"),
        (lambda d: ["--soc-s", "1.5"], "--soc-s must be in [0, 1), got 1.5"),
        (lambda d: ["--v-b-s", "13"], "V_b,s 13.00 V is not below the battery's full-charge OCV"),
        (
            lambda d: ["--cells-series", "0"],
            "--cells-series must be an integer from 1 to 400, got 0",
        ),
        (lambda d: ["--cruise-speed-mps", "-1"], "--cruise-speed-mps must be positive, got -1.0"),
        (lambda d: ["--mass-kg", "0"], "--mass-kg must be positive"),
        (lambda d: ["--name", "  "], "--name must not be empty"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, make_args, message: str
) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "v.json"
    status, text, err = _run(capsys, "--out", str(out), *make_args(inputs))
    assert status == 2
    assert err.startswith("flightmargin make-vehicle: error: ")
    assert message.format(d=inputs) in err
    assert "Traceback" not in err and text == ""
    assert list(out_dir.iterdir()) == []  # no output and no temporary file


def test_failed_run_keeps_an_existing_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "v.json"
    out.write_text("old", encoding="utf-8")
    assert _run(capsys, "--out", str(out), "--capacity-ah", "-1")[0] == 2
    assert out.read_text(encoding="utf-8") == "old"
    status, _, err = _run(capsys, "--out", str(tmp_path / "no-dir" / "v.json"))
    assert status == 2
    assert f"--out {tmp_path}/no-dir/v.json: cannot write in {tmp_path}/no-dir" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.json"]


def test_subprocess_then_evaluate_and_replay(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "quad4s.json"
    proc = subprocess.run(
        [sys.executable, "-m", "app", "make-vehicle", "--out", str(out), "--cells-series", "4",
         "--name", "quad 4S"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "wrote vehicle profile 'quad 4S'" in proc.stdout
    assert "E_T (Eq. 38)   213.12 kJ" in proc.stdout

    # exit 0: feasible (1 would be infeasible)
    assert main(["evaluate", str(MISSION), "--vehicle", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["energy_total_j"] == pytest.approx(4 * 14.8 * 3600)
    assert result["energy_required_j"] > 0
    # Rescaling the pack leaves the paper's power model and navigation: the same E_R
    # (measured 69982.5 J) and mean power as the paper-hexarotor profile on this mission.
    assert main(["evaluate", str(MISSION), "--vehicle", "paper-hexarotor", "--json"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert result["energy_required_j"] == pytest.approx(paper["energy_required_j"], rel=1e-12)
    assert result["mean_power_w"] == pytest.approx(paper["mean_power_w"], rel=1e-12)
    assert result["energy_required_j"] == pytest.approx(69982.5, abs=0.1)
    # The verdict, Eqs. (37)-(39) with E_T = 213.12 kJ: SoC_f = 1 - E_R / E_T = 0.672,
    # SoC_min = SoC_s = 0.1, t_m = (SoC_f - 0.1) E_T / P_m = 485 s (paper 3S pack: 294 s).
    soc_f = 1.0 - paper["energy_required_j"] / (4 * 14.8 * 3600)
    t_m = (soc_f - 0.1) * 4 * 14.8 * 3600 / paper["mean_power_w"]
    assert result["feasible"] is True and result["soc_min"] == pytest.approx(0.1)
    assert result["soc_final"] == pytest.approx(soc_f, rel=1e-12)
    assert result["flight_time_margin_eq39_s"] == pytest.approx(t_m, rel=1e-9)
    assert result["reason"].endswith(
        f"Eqs. (37)-(39): SoC at the end {soc_f:.3f} >= SoC_min 0.100, t_m {t_m:.0f} s"
    )
    assert result["reason"].endswith("SoC at the end 0.672 >= SoC_min 0.100, t_m 485 s")
    # t_m itself is flown on the pack's circuit, below Eq. (39)'s linear energy
    assert 0 < result["flight_time_margin_band_s"][0] < result["flight_time_margin_s"] < t_m

    assert main(["replay", str(LOG_4S), "--vehicle", str(out), "--json"]) == 0
    replay = json.loads(capsys.readouterr().out)
    assert replay["vehicle"] == "quad 4S"
    assert not any(OCV_WARNING in w for w in replay["warnings"])
    assert main(["replay", str(LOG_4S), "--vehicle", "paper-hexarotor", "--json"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert any(OCV_WARNING in w for w in paper["warnings"])


def test_4s_log_replayed_with_4s_profiles(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                          fitted_4s: Path) -> None:  # fmt: skip
    record = load_log_argument(str(LOG_4S))
    paper = replay_flight(record, load_vehicle("paper-hexarotor"))
    assert any(OCV_WARNING in w for w in paper.warnings)
    # 3S OCV curve on a 4S pack: meaningless, and the EKF says so (innovations of ~3 V).
    assert any(MISMATCH_WARNING in w for w in paper.warnings)

    rescaled = tmp_path / "paper4s.json"
    assert _run(capsys, "--out", str(rescaled), "--cells-series", "4")[0] == 0
    r4 = replay_flight(record, load_vehicle(rescaled))
    assert not any(OCV_WARNING in w for w in r4.warnings)
    soc = r4.traces.soc_ekf
    # The voltage range is right now, but the paper pack's R_i + R_d (68 mOhm at 4S) is about
    # twice what this log shows (0.83 V sag at 23.5 A just after take-off, ~35 mOhm), and
    # the pack rests at 16.93 V, above the paper cells' full 4.20 V. The EKF no longer reads
    # the extra voltage as charge (it peaked at SoC ~1.28 before the filter took model error
    # into account): it starts at SoC(OCV) clipped to 1, flags the misfit and counts charge.
    assert soc.min() >= 0.0 and soc.max() <= 1.0
    # Since the filter's voltage noise carries the doubt on an unfitted table's resistance
    # (30 %, issue 18), this pack's lower resistance no longer reads as a misfit: the
    # profile's higher resistance makes the margin the pessimistic one. (Before, the
    # innovations flagged it; the 3S profile on this 4S pack above still is.)
    assert not any(MISMATCH_WARNING in w for w in r4.warnings)
    assert r4.soc_ekf_vs_cc_max_abs < 0.02

    fitted = tmp_path / "leaf4s.json"
    assert _run(capsys, "--out", str(fitted), "--battery", str(fitted_4s))[0] == 0
    rf = replay_flight(record, load_vehicle(fitted))
    assert not any(OCV_WARNING in w for w in rf.warnings)
    assert 0.0 <= rf.traces.soc_ekf.min() and rf.traces.soc_ekf.max() <= 1.05
