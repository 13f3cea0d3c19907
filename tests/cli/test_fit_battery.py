"""``flightmargin fit-battery`` on the real ORNL files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import main
from app.core.battery.model import BatteryModel

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data" / "battery"
HPPC = str(DATA / "ornl-cell-hppc-25c.csv")
DISCHARGE = str(DATA / "ornl-cell-discharge-1c.csv")


def test_json_profile_with_validation(capsys) -> None:
    assert main(["fit-battery", HPPC, "--json", "--validate", DISCHARGE, "--name", "leaf"]) == 0
    out = capsys.readouterr().out
    profile = json.loads(out)
    battery = BatteryModel.from_dict(profile)
    assert battery.name == "leaf"
    assert 1e-3 < profile["ecm"]["r_i_ohm"] < 3e-3
    assert 30 < profile["capacity_ah"] < 34
    stats = profile["fit_stats"]
    assert stats["rmse_v"] < 0.012 and stats["max_abs_error_v"] < 0.060
    assert stats["validation"]["rmse_v"] < 0.030
    assert stats["validation"]["max_abs_error_v"] < 0.080
    assert len(profile["ocv_of_soc"]["rules"]) == 8
    assert len(profile["soc_of_ocv"]["rules"]) == 8
    # the resistance table is in the file and read back with it
    scale = profile["resistance_scale"]
    assert len(scale["soc"]) == len(scale["factor"]) >= 10 and max(scale["factor"]) < 1.15
    assert battery.resistance_scale is not None and battery.resistance_scale.soc[0] == 0.05


def test_summary_rules_and_pack(capsys) -> None:
    assert main(["fit-battery", HPPC, "--rules", "6", "--series", "3", "--parallel", "2"]) == 0
    out = capsys.readouterr().out
    assert "R_i                   1.7" in out or "R_i                   1.8" in out
    assert "rest (OCV) points     10" in out
    assert "R_i, R_d x factor     1.05 at 5 %" in out  # the real cell's rise toward empty
    assert "6 rules each" in out
    assert "RMSE" in out and "mV" in out
    assert "pack 3S2P" in out


def test_pack_json_scales_the_cell(capsys) -> None:
    main(["fit-battery", HPPC, "--json"])
    cell = json.loads(capsys.readouterr().out)
    main(["fit-battery", HPPC, "--json", "--series", "96", "--parallel", "2"])
    pack = json.loads(capsys.readouterr().out)
    assert pack["ecm"]["r_i_ohm"] == pytest.approx(cell["ecm"]["r_i_ohm"] * 48)
    assert pack["capacity_ah"] == pytest.approx(cell["capacity_ah"] * 2)
    assert pack["fit_stats"]["rmse_v"] == pytest.approx(cell["fit_stats"]["rmse_v"] * 96)
    assert (pack["cells_series"], pack["cells_parallel"]) == (96, 2)


def test_plot_is_written(tmp_path, capsys) -> None:
    png = tmp_path / "fit.png"
    assert main(["fit-battery", HPPC, "--validate", DISCHARGE, "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def test_bad_inputs_are_user_errors(tmp_path, capsys) -> None:
    assert main(["fit-battery", str(tmp_path / "missing.csv")]) == 2
    err = capsys.readouterr().err
    assert "missing.csv" in err and "cannot read" in err and "Traceback" not in err
    notcsv = tmp_path / "x.csv"
    notcsv.write_text("a,b\n1,2\n")
    assert main(["fit-battery", str(notcsv)]) == 2
    assert "line 1: missing column" in capsys.readouterr().err
    # The 1C file is a valid CSV but no pulse test: each rest at full charge is followed
    # by one discharge, one rest and a recharge.
    assert main(["fit-battery", DISCHARGE]) == 2
    assert "cannot identify a battery model: found 6 rest(s)" in capsys.readouterr().err
    assert main(["fit-battery", HPPC, "--rules", "1"]) == 2
    assert "--rules" in capsys.readouterr().err
    assert main(["fit-battery", HPPC, "--validate", str(notcsv)]) == 2
    assert "x.csv" in capsys.readouterr().err


def test_subprocess_run() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "app", "fit-battery", HPPC, "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    profile = json.loads(proc.stdout)
    assert profile["fit_stats"]["n_rest_points"] == 10
    assert "rmse_v" in profile["fit_stats"] and "max_abs_error_v" in profile["fit_stats"]
