"""``flightmargin export-flight ID --out f.csv``: the recorded flight as a record CSV that
``replay`` and ``monitor --replay`` read (the simulator's flight through the live
estimator and the recorder's rows, tests/flight_record.py)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import main
from app.core.mission.parse import mission_from_native, read_mission_file
from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade
from app.logs.csv_record import read_record_csv
from app.profiles import load_vehicle
from app.vehicles.session import record_samples
from tests.flight_record import REPEATS, fly_and_record
from tests.live_replay import KEYS, assert_matches_replay, estimate_keys, replay_samples

ROOT = Path(__file__).resolve().parents[2]
PLAN = ROOT / "tests" / "data" / "missions" / "MAVSDK__qgroundcontrol_sample.plan"


@pytest.fixture
def recorded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[int, list[dict], str]:
    url = f"sqlite:///{tmp_path / 'fm.db'}"
    upgrade(url)
    engine = make_engine(url)
    try:
        fid, estimates = fly_and_record(
            make_session_factory(engine), load_vehicle("paper-hexarotor"),
            read_mission_file(PLAN), vehicle_id=None,
        )  # fmt: skip
    finally:
        engine.dispose()
    monkeypatch.setenv("DATABASE_URL", url)
    return fid, estimates, url


def test_export_then_monitor_replay_gives_the_live_figures(recorded, tmp_path, capsys) -> None:
    fid, estimates, url = recorded
    out, mission = tmp_path / "f.csv", tmp_path / "m.json"
    assert main(["export-flight", str(fid), "--out", str(out), "--mission-out", str(mission)]) == 0
    said = capsys.readouterr().out
    assert f"flight {fid}" in said and f"{REPEATS} repeating" in said
    assert json.loads(mission.read_text())["items"]
    # monitor --replay: the session path, the mission from the record's metadata
    run = subprocess.run(
        [sys.executable, "-m", "app", "monitor", "--replay", str(out), "--vehicle",
         "paper-hexarotor", "--speed", "400", "--estimate-rate-hz", "50", "--json-lines"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "DATABASE_URL": url},
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    replayed = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    assert replayed and all(m["mission_items"] > 0 for m in replayed)
    n = len(estimates) and max(m["sample_index"] for m in estimates) + 1
    live = {m["sample_index"]: m for m in estimates if m["mission_items"] > 0}
    same = 0
    for m in replayed:
        k = m["sample_index"]
        if k in live and k < n - REPEATS - 1:  # sample for sample before the stopped clock
            for key in KEYS:
                a, b = live[k][key], m[key]
                assert (a is None) == (b is None), (k, key, a, b)
                if a is not None:
                    assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), (k, key, a, b)
            same += 1
    # Which samples monitor --replay estimates at depends on the machine's pace: besides
    # those that fell on a recorded estimate's sample, every replayed estimate before the
    # stopped clock must equal the core estimator fed the export up to its sample.
    record = read_record_csv(out)
    meta = record.metadata
    before = [m for m in replayed if 0 <= m["sample_index"] < n - REPEATS - 1]
    assert before, "monitor --replay gave no estimate before the simulator's clock stopped"
    expected = replay_samples(
        [x.to_dict() for x in record_samples(record)], load_vehicle("paper-hexarotor"),
        soc0=float(meta["soc0"]), sample_period_s=float(meta["sample_period_s"]),
        mission=mission_from_native(meta["mission"]), at=estimate_keys(before),
    )  # fmt: skip
    assert assert_matches_replay(before, expected) >= 1, (same, len(before))
    # replay: PX4 numbering and the mission from the metadata, no numbering warning
    assert main(["replay", str(out), "--vehicle", "paper-hexarotor", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["prediction_source"] == "mission profile"
    assert not any("which autopilot" in w for w in rep["warnings"])
    # train-power accepts the export (the repeated instants are folded)
    model = tmp_path / "model.json"
    assert main(["train-power", str(out), "--out", str(model), "--particles", "6",
                 "--iterations", "4", "--no-progress"]) == 0  # fmt: skip


def test_export_errors_name_the_flight(recorded, tmp_path, capsys) -> None:
    assert main(["export-flight", "99999", "--out", str(tmp_path / "x.csv")]) == 2
    assert "flight 99999" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
    assert main(["export-flight", "0", "--out", str(tmp_path / "x.csv")]) == 2
    assert "flight_id" in capsys.readouterr().err
