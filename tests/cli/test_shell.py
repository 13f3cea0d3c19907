"""The CLI as a thin shell: same JSON as the services, exit codes, output writes,
start-up imports."""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from app.cli import main

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "tests" / "data" / "missions"
BOX = str(MISSIONS / "PX4-Autopilot__MC_mission_box.plan")
COPTER = MISSIONS / "ardupilot__copter_mission.txt"
HPPC = REPO / "tests" / "data" / "battery" / "ornl-cell-hppc-25c.csv"
DISCHARGE = REPO / "tests" / "data" / "battery" / "ornl-cell-discharge-1c.csv"
MECH = REPO / "tests" / "data" / "logs" / "ardupilot-copter-mechanical_fail.log"
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


def _without_wall_time(obj: Any) -> Any:
    """The fit's wall-clock time is the one field two identical runs do not share."""
    if isinstance(obj, dict):
        return {k: _without_wall_time(v) for k, v in obj.items() if k != "fit_time_s"}
    if isinstance(obj, list):
        return [_without_wall_time(v) for v in obj]
    return obj


def _json_out(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, Any]:
    status = main(argv)
    return status, json.loads(capsys.readouterr().out)


# --------------------------------------------------------------------- CLI == services


def test_evaluate_json_is_the_service_report(capsys: pytest.CaptureFixture[str]) -> None:
    from app.services.evaluation import evaluate
    from app.services.missions import parse_mission
    from app.services.vehicles import builtin_vehicle

    status, cli = _json_out(
        capsys,
        [
            "evaluate",
            str(COPTER),
            "--rested-voltage",
            "11.9",
            "--extra-hover-s",
            "30",
            "--json",
        ],
    )
    mission = parse_mission(COPTER.read_bytes(), filename=COPTER.name)
    report = evaluate(
        mission, builtin_vehicle("paper-hexarotor"), rested_voltage_v=11.9, extra_hover_s=30
    )
    assert cli == json.loads(json.dumps(report.to_json()))
    assert status == (0 if report.feasible else 1)
    # today's keys are all there, with the map's additions
    for key in ("feasible", "energy_required_j", "energy_required_band_j", "flight_time_margin_s",
                "flight_time_margin_band_s", "mission_time_s", "point_of_no_return_index",
                "schema_version", "mission_native", "legs", "point_of_no_return_leg"):  # fmt: skip
        assert key in cli


def test_fit_battery_json_is_the_service_fit(capsys: pytest.CaptureFixture[str]) -> None:
    from app.services.batteries import fit_battery

    _, cli = _json_out(
        capsys, ["fit-battery", str(HPPC), "--validate", str(DISCHARGE), "--series", "3", "--json"]
    )
    fit = fit_battery(HPPC, source=str(HPPC), validation=DISCHARGE,
                      validation_source=str(DISCHARGE), cells_series=3)  # fmt: skip
    assert _without_wall_time(cli) == _without_wall_time(json.loads(json.dumps(fit.to_json())))
    assert "fit_time_s" in cli["fit_stats"]["cell_fit_stats"]
    assert cli["kind"] == "flightmargin.battery/1" and cli["version"] == 1
    val = cli["fit_stats"]["validation"]
    assert val["source"] == str(DISCHARGE) and 0 < val["rmse_v"] < 0.3
    assert cli["fit_stats"]["warnings"] == []


def test_make_vehicle_json_and_file_are_the_service_composition(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from app.services.documents import dump_vehicle
    from app.services.vehicles import builtin_vehicle, compose_vehicle

    out = tmp_path / "q.json"
    _, cli = _json_out(
        capsys,
        [
            "make-vehicle",
            "--out",
            str(out),
            "--cells-series",
            "4",
            "--mass-kg",
            "2.1",
            "--json",
        ],
    )
    composed = compose_vehicle(
        base=builtin_vehicle("paper-hexarotor"), cells_series=4, mass_kg=2.1, name="q"
    )
    assert cli == json.loads(json.dumps(composed.to_json()))
    assert json.loads(out.read_text()) == dump_vehicle(composed.vehicle) == cli["vehicle"]


# --------------------------------------------------------------------- exit codes


def test_exit_codes_go_no_go_bad_internal(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert main(["evaluate", BOX]) == 0
    assert main(["evaluate", BOX, "--soc0", "0.12"]) == 1
    assert main(["evaluate", BOX, "--soc0", "nan"]) == 2
    capsys.readouterr()

    import app.services.evaluation as evaluation

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(evaluation, "evaluate", broken)
    assert main(["evaluate", BOX]) == 3
    err = capsys.readouterr().err
    assert "internal error: ZeroDivisionError" in err and "Traceback" not in err


class _ClosedPipe(io.TextIOBase):
    """A stdout whose reader went away."""

    encoding = "utf-8"

    def write(self, s: str) -> int:
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")

    def fileno(self) -> int:
        raise OSError("no descriptor")


def test_closed_stdout_keeps_the_verdict(monkeypatch: pytest.MonkeyPatch) -> None:
    import app.cli as cli

    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    monkeypatch.setattr(cli, "_stdout_closed", False)
    assert main(["evaluate", BOX, "--json"]) == 0  # GO, not "bad input"
    monkeypatch.setattr(cli, "_stdout_closed", False)
    assert main(["evaluate", BOX, "--soc0", "0.12"]) == 1  # NO-GO stays NO-GO


def test_closed_pipe_in_a_real_shell() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "evaluate", BOX, "--json"],
        cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # like `| head -c 0`
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "error" not in err


@pytest.mark.parametrize("json_flag", [["--json"], []])
def test_a_full_stdout_is_exit_2_never_go(json_flag: list[str]) -> None:
    """``evaluate --json > file`` on a full disk exited 0 (GO) with the JSON cut; the
    text report on /dev/full was exit 3, "a bug". Both are now exit 2 with one line."""
    with open("/dev/full", "wb") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "app", "evaluate", BOX, *json_flag],
            cwd=REPO, env=ENV, stdout=full, stderr=subprocess.PIPE, timeout=120,
        )  # fmt: skip
    err = proc.stderr.decode()
    assert proc.returncode == 2, err
    assert "cannot write the output to stdout (No space left on device)" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_json_is_written_in_one_call(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    writes: list[int] = []

    class Counting(io.BytesIO):
        def write(self, b: Any) -> int:
            writes.append(len(b))
            return super().write(b)

    buf = Counting()
    wrapper = io.TextIOWrapper(buf, encoding="utf-8", write_through=True)
    monkeypatch.setattr(sys, "stdout", wrapper)
    assert main(["evaluate", BOX, "--json"]) == 0
    wrapper.flush()
    assert len(writes) == 1 and writes[0] > 10_000
    assert json.loads(buf.getvalue())["feasible"] is True


# --------------------------------------------------------------------- outputs


def test_failed_write_leaves_nothing_half_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import app.logs as logs

    def full_disk(record: Any, path: Any, **kw: Any) -> None:
        with open(path, "w") as fh:
            fh.write("time_s,v_v_mps\n0.0,")  # half a record, then the disk is full
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(logs, "write_record_csv", full_disk)
    out = tmp_path / "r.csv"
    assert main(["import-log", str(MECH), "--out", str(out)]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    out.write_text("old record")
    assert main(["import-log", str(MECH), "--out", str(out)]) == 2
    assert out.read_text() == "old record" and list(tmp_path.iterdir()) == [out]


def test_out_keeps_symlinks_and_device_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert main(["make-vehicle", "--out", str(link), "--name", "x"]) == 0
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert json.loads(target.read_text())["name"] == "x"
    assert main(["make-vehicle", "--out", "/dev/null", "--name", "x"]) == 0
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    capsys.readouterr()


def test_sim_log_is_atomic(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                           monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    import app.logs.csv_record as csv_record

    def full_disk(record: Any, path: Any, **kw: Any) -> None:
        Path(path).write_text("time_s,")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(csv_record, "write_record_csv", full_disk)
    log = tmp_path / "flight.csv"
    assert main(["sim", BOX, "--offline", "--log", str(log)]) == 2
    assert list(tmp_path.iterdir()) == []
    capsys.readouterr()


def test_train_power_model_file_is_atomic(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import app.services.files as files

    out = tmp_path / "m.json"
    real_replace = os.replace

    def failing_replace(src: Any, dst: Any) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "replace", failing_replace)
    argv = ["train-power", f"{MECH}@0:70", "--particles", "4", "--iterations", "2",
            "--workers", "1", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 2
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(files.os, "replace", real_replace)
    capsys.readouterr()


# --------------------------------------------------------------------- issue 11


def test_subcommands_are_imported_lazily() -> None:
    code = (
        "import sys\n"
        "from app.cli import build_parser\n"
        "build_parser(['evaluate', 'x.plan'])\n"
        "heavy = [m for m in ('scipy', 'matplotlib', 'pydantic', 'app.cli.fit_battery',"
        " 'app.core.battery.identify', 'mavsdk', 'pymavlink') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_evaluate_runs_without_scipy() -> None:
    """A whole ``evaluate`` imports no scipy (``scipy.signal`` in the circuit's recursion
    was 530 of its 988 modules and most of its 2.3 s; bench_cli_startup.py times it)."""
    code = (
        "import sys, io, contextlib\n"
        "from app.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    assert main(['evaluate', {BOX!r}, '--json']) == 0\n"
        "print(sorted({m.split('.')[0] for m in sys.modules if m.startswith('scipy')}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_help_still_lists_every_command() -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        main(["--help"])
    for name in ("evaluate", "fit-battery", "import-log", "make-vehicle", "monitor", "replay",
                 "sim", "train-power"):  # fmt: skip
        assert name in out.getvalue()


def test_10000_waypoint_indented_plan_loads(tmp_path: Path) -> None:
    from app.services.errors import PayloadTooLarge
    from app.services.missions import parse_mission

    lat0, lon0 = 47.3977, 8.5456
    items = [{"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True,
              "doJumpId": 1, "params": [0, 0, 0, None, lat0, lon0, 30], "AMSLAltAboveTerrain": None,
              "Altitude": 30, "AltitudeMode": 1}]  # fmt: skip
    for k in range(10_000):
        items.append({
            "AMSLAltAboveTerrain": None, "Altitude": 30, "AltitudeMode": 1, "autoContinue": True,
            "command": 16, "doJumpId": k + 2, "frame": 3, "type": "SimpleItem",
            "params": [0, 0, 0, None, lat0 + 1e-4 * (k % 100), lon0 + 1e-4 * (k // 100), 30],
        })  # fmt: skip
    items.append({"type": "SimpleItem", "command": 20, "frame": 2, "autoContinue": True,
                  "doJumpId": 10_002, "params": [0, 0, 0, 0, 0, 0, 0]})  # fmt: skip
    plan = {"fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"cruiseSpeed": 15, "firmwareType": 12, "hoverSpeed": 5,
                        "plannedHomePosition": [lat0, lon0, 488], "vehicleType": 2,
                        "version": 2, "items": items}}  # fmt: skip
    raw = json.dumps(plan, indent=4).encode()
    assert len(raw) > 5_000_000  # QGroundControl's layout: about 5.5 MB
    mission = parse_mission(raw, filename="big.plan")
    assert mission.n_file_items == 10_002
    with pytest.raises(PayloadTooLarge, match="more than the limit of 5000"):
        parse_mission(raw, filename="big.plan", max_items=5000)
    f = tmp_path / "big.plan"
    f.write_bytes(raw)
    assert main(["evaluate", str(f), "--json"]) in (0, 1)
