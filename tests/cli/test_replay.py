import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.logs import load_flight_log
from app.logs.selection import load_log_argument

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
    assert 0 < out["mean_abs_error_s"] <= out["max_abs_error_s"] < 20.0
    assert abs(out["flight_time_s"] - 40.1) < 0.05
    _assert_summary_is_the_timeline(out, load_log_argument(f"{MECH}@70:"))
    # Measured max 17.03 s, mean 9.26 s (9.06 s with e_p ahead averaged over Eq. (15)'s 5 s;
    # 30 s reacts later to the failure): 42 % of the 40.1 s, far from the paper's 2 %; the
    # stretch after 70 s is the failure and the landing, outside what 0-70 s trained on.
    # With the end-of-flight split and w2 = 0.5 (before held-out validation) the same
    # command gave 11.59 s / 5.93 s; one flight cut in 4 blocks now selects M1 = M2 = 2
    # (the linear model is refused: -213 W at hover). One 40 s window says little either
    # way; bench/bench_power_heldout.py judges on simulated flights of two vehicles.
    # Seeded PSO and FCM: the figures are reproducible, so they are pinned.
    assert out["max_abs_error_s"] == pytest.approx(17.03, abs=0.1)
    assert out["mean_abs_error_s"] == pytest.approx(9.26, abs=0.1)
    # Waypoints every 5 s from take-off over the 40.1 s airborne span: 0, 5, ..., 40 s.
    assert len(out["timeline"]) == int(out["flight_time_s"] // 5) + 1 == 9
    assert sum(out["histogram"]["counts"]) == 9
    assert any("OCV range" in w for w in out["warnings"])  # 4S log, 3S profile battery
    assert plot.stat().st_size > 10_000


def _assert_summary_is_the_timeline(out: dict, record) -> None:
    """The summary figures of ``replay --json`` recomputed from its own timeline."""
    tl = out["timeline"]
    err = np.array([row["error_s"] for row in tl])
    # error_s = (E_R - E^_R) / P_m with the flight's mean power, E_used / flight time
    e_r = np.array([row["energy_measured_j"] for row in tl])
    e_hat = np.array([row["energy_predicted_j"] for row in tl])
    np.testing.assert_allclose(err, (e_r - e_hat) / out["mean_power_w"], rtol=1e-12, atol=1e-9)
    assert out["mean_power_w"] == pytest.approx(out["energy_used_j"] / out["flight_time_s"])
    assert e_r[0] == pytest.approx(out["energy_used_j"], rel=1e-12)  # first point at take-off
    assert out["max_abs_error_s"] == pytest.approx(np.max(np.abs(err)), rel=1e-12)
    assert out["mean_abs_error_s"] == pytest.approx(np.mean(np.abs(err)), rel=1e-12)
    assert out["max_abs_error_share"] == pytest.approx(
        out["max_abs_error_s"] / out["flight_time_s"], rel=1e-12
    )
    # the flight time is the record's airborne span, first to last sample in the air
    air = np.flatnonzero(record["in_air"] == 1)
    span = record["time_s"][air[-1]] - record["time_s"][air[0]]
    assert out["flight_time_s"] == pytest.approx(span, abs=1e-9)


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
    record = load_flight_log(DATA / "ardupilot-octo-power-module.log")
    _assert_summary_is_the_timeline(out, record)
    assert out["flight_time_s"] == pytest.approx(161.0, abs=1e-6)  # in the air 3.4-164.4 s
    # every 10 s from take-off: 0, 10, ..., 160 s (the last sample itself is no waypoint)
    assert len(out["timeline"]) == int(out["flight_time_s"] // 10) + 1 == 17


def test_replay_energy_grid_matches_the_direct_sum(monkeypatch) -> None:
    """The O(N) "rest of the flight" (EnergyToEnd) against the O(W N) direct sums."""
    from app.core import replay as estimator
    from app.logs.selection import load_log_argument
    from app.profiles import load_vehicle

    record = load_log_argument(str(DATA / "ardupilot-copter-mechanical_fail.log"))
    vehicle = load_vehicle("paper-hexarotor")
    settings = estimator.ReplaySettings(waypoint_interval_s=2.0)
    direct = estimator.replay_flight(record, vehicle, settings=settings)
    monkeypatch.setattr(estimator, "DIRECT_ENERGY_LIMIT", 0)
    grid = estimator.replay_flight(record, vehicle, settings=settings)
    np.testing.assert_allclose(
        grid.timeline.energy_predicted_j, direct.timeline.energy_predicted_j, rtol=2e-4
    )  # the grid's interpolation error (tests/core/test_power.py)
    assert grid.max_abs_error_s == pytest.approx(direct.max_abs_error_s, abs=0.05)


def test_mission_numbering_for_a_record_that_does_not_say(tmp_path: Path, capsys) -> None:
    """A PX4 record without the autopilot in its metadata (a hand-made export of live
    samples) was read with ArduPilot's numbering, one item off at every waypoint;
    ``--mission-numbering px4`` replays it as the record that says so."""
    import dataclasses

    from app.core.vehicle import NavigationLimits
    from app.logs.csv_record import write_record_csv
    from app.sim.simulator import Simulator
    from app.sim.vehicle import TruthVehicle
    from app.sim.wind import WindSettings

    plan = ROOT / "tests" / "data" / "missions" / "MAVSDK__qgroundcontrol_sample.plan"
    from app.core.mission.parse import read_mission_file

    sim = Simulator(read_mission_file(plan), vehicle=TruthVehicle(), nav=NavigationLimits(),
                    wind=WindSettings(), rng=np.random.default_rng(1))  # fmt: skip
    record = sim.run().record
    said, unsaid = tmp_path / "said.csv", tmp_path / "unsaid.csv"
    write_record_csv(record, said, with_metadata=True)
    write_record_csv(dataclasses.replace(record, metadata={}), unsaid, with_metadata=True)

    def run(path: Path, *extra: str) -> dict:
        argv = ["replay", str(path), "--vehicle", "paper-hexarotor", "--mission", str(plan)]
        assert main([*argv, *extra, "--json"]) == 0
        return json.loads(capsys.readouterr().out)

    right = run(said)
    wrong = run(unsaid)
    fixed = run(unsaid, "--mission-numbering", "px4")
    assert any("which autopilot" in w for w in wrong["warnings"])
    assert not any("which autopilot" in w for w in fixed["warnings"])
    assert fixed["timeline"] == right["timeline"]
    assert wrong["timeline"] != right["timeline"]
    assert wrong["max_abs_error_s"] > right["max_abs_error_s"]
