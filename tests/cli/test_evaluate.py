"""``flightmargin evaluate``: exit status, readable table, JSON, bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import main
from app.profiles import load_vehicle

DATA = Path(__file__).resolve().parents[1] / "data" / "missions"
ROOT = Path(__file__).resolve().parents[2]
BOX = str(DATA / "PX4-Autopilot__MC_mission_box.plan")


def test_box_feasible_table_has_units(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", BOX]) == 0
    out = capsys.readouterr().out
    assert "GO: feasible" in out
    # t_m on the battery circuit, and the paper's Eq. (39) beside it (more optimistic)
    assert re.search(r"Flight-time margin t_m\s+4\d\d\.\d s .*\(battery circuit\)", out)
    assert re.search(r"t_m of Eq\. \(39\)\s+5\d\d\.\d s", out)
    summary = out.split("\n\n")[1]
    assert len(summary.splitlines()) >= 9
    for line in summary.splitlines():
        if line.strip().startswith("Band"):
            continue
        numbers = re.findall(r"-?\d+\.\d+(?!\d)(\s*\S+)?", line)
        assert all(u.strip() and u.strip()[0] in "skmWJ%[]" for u in numbers), line
    rows = [ln for ln in out.splitlines() if re.match(r"\s+\d+\s+\d+ (takeoff|waypoint|land)", ln)]
    assert len(rows) == 7 and all(
        " s " in r and " m " in r and " kJ " in r and " % " in r for r in rows
    )


def test_json_fields(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", BOX, "--json", "--soc0", "0.9"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in (
        "feasible",
        "energy_required_j",
        "energy_required_band_j",
        "soc_final",
        "soc_min",
        "flight_time_margin_s",
        "mission_time_s",
        "point_of_no_return_index",
        "warnings",
        "segments",
    ):
        assert key in d
    assert d["feasible"] is True and d["soc0"] == 0.9
    lo, hi = d["energy_required_band_j"]
    assert lo < d["energy_required_j"] < hi
    assert d["soc_final"] == pytest.approx(0.9 - d["energy_required_j"] / d["energy_total_j"])
    assert sum(s["energy_j"] for s in d["segments"]) == pytest.approx(d["energy_required_j"])


@pytest.mark.parametrize(
    "name",
    ["qgroundcontrol__PX4SITL-PX4-MultiRotor.plan", "qgroundcontrol__100Waypoints.waypoints.txt"],
)
def test_long_missions_exit_1(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", str(DATA / name), "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["feasible"] is False and d["flight_time_margin_s"] < 0


def test_bad_input_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scan = json.loads(
        (DATA / "MAVSDK__qgroundcontrol_sample_with_structured_scan.plan").read_text()
    )
    scan["mission"]["items"][1]["Layers"] = 0
    bad_scan = tmp_path / "scan.plan"
    bad_scan.write_text(json.dumps(scan))
    assert main(["evaluate", str(bad_scan)]) == 2
    err = capsys.readouterr().err
    assert "scan.plan, mission.items[1], field Layers" in err and "StructureScan" in err
    assert "Traceback" not in err
    bad = tmp_path / "bad.plan"
    bad.write_text("not json")
    assert main(["evaluate", str(bad)]) == 2
    assert "bad.plan: not JSON" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "missing.plan")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["evaluate", BOX, "--vehicle", "no-such-vehicle"]) == 2
    assert "no-such-vehicle" in capsys.readouterr().err
    assert main(["evaluate", BOX, "--soc0", "1.7"]) == 2
    assert "--soc0" in capsys.readouterr().err
    assert main(["evaluate", BOX, "--wind-mps", "-3"]) == 2
    assert "--wind-mps" in capsys.readouterr().err


def test_a_forecast_wind_is_checked_against_the_training_flights(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # the published paper model says nothing of its training flights' wind
    assert main(["evaluate", BOX, "--wind-mps", "8"]) == 0
    out = capsys.readouterr().out
    assert "warning: forecast wind 8.0 m/s: the power model's training flights carry no" in out
    assert main(["evaluate", BOX, "--wind-mps", "8", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["wind_mps"] == 8.0 and report["training_wind_mps"] is None


def test_a_payload_is_taken_and_checked(capsys: pytest.CaptureFixture[str]) -> None:
    # the published paper model has no mass model: the payload enters by the mass law from
    # the vehicle's mass, its flights taken as flown without payload, and says so
    assert main(["evaluate", BOX, "--payload-kg", "0.5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["payload_kg"] == 0.5 and report["training_payloads_kg"] == [0.0]
    assert any("trained without a mass" in w for w in report["warnings"])
    assert main(["evaluate", BOX, "--payload-kg", "-1"]) == 2
    assert "--payload-kg payload must be 0-1000 kg" in capsys.readouterr().err


def test_vehicle_profile_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    profile = tmp_path / "v.json"
    profile.write_text(json.dumps(load_vehicle("paper-hexarotor").to_dict()))
    assert main(["evaluate", BOX, "--vehicle", str(profile), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["feasible"] is True


def test_subprocess_run() -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "app", "evaluate", BOX],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ok.returncode == 0 and "GO: feasible" in ok.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "app", "evaluate", str(DATA / "README.md")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "not JSON" in bad.stderr and "Traceback" not in bad.stderr


def test_plot_is_a_png_and_the_verdict_is_unchanged(tmp_path: Path) -> None:
    out = tmp_path / "mission.png"
    code = main(["evaluate", str(DATA / "qgroundcontrol__PX4SITL-PX4-MultiRotor.plan"),
                 "--plot", str(out)])  # fmt: skip
    assert code == 1  # still NO-GO
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000  # three panels were drawn
    bad = tmp_path / "missing-dir" / "x.png"
    assert main(["evaluate", str(DATA / "PX4-Autopilot__MC_mission_box.plan"),
                 "--plot", str(bad)]) == 2  # fmt: skip
