"""``flightmargin evaluate --json`` and ``POST /api/missions/{id}/evaluations`` give the
same keys and the same values for the same mission and vehicle."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.api.helpers import BOX_PLAN, MISSIONS, WAYPOINTS_100

API_ONLY = {"id", "mission_id", "vehicle_id", "created_at"}
ROOT = Path(__file__).resolve().parents[2]

CASES = [
    (BOX_PLAN, ["--soc0", "1.0"], {"soc0": 1.0}),
    (WAYPOINTS_100, ["--soc0", "0.8"], {"soc0": 0.8}),
    (MISSIONS / "qgroundcontrol__PX4SITL-PX4-MultiRotor.plan", ["--soc0", "1"], {"soc0": 1.0}),
    (BOX_PLAN, ["--rested-voltage", "11.6", "--extra-hover-s", "45"],
     {"rested_voltage_v": 11.6, "extra_hover_s": 45.0}),
    (BOX_PLAN, ["--soc0", "1", "--payload-kg", "0.5"], {"soc0": 1.0, "payload_kg": 0.5}),
]  # fmt: skip


@pytest.mark.parametrize(
    ("mission", "flags", "body"), CASES, ids=lambda c: getattr(c, "name", None)
)
def test_evaluate_json_and_the_api_agree(
    client: TestClient,
    builtin_vehicle_id: int,
    tmp_path: Path,
    mission: Path,
    flags: list[str],
    body: dict[str, float],
) -> None:
    # the CLI reads the file under the name the API gets it, so `mission` (the source) agrees
    shutil.copy(mission, tmp_path / mission.name)
    cli = subprocess.run(
        [sys.executable, "-m", "app", "evaluate", mission.name, "--vehicle", "paper-hexarotor",
         "--json", *flags],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert cli.returncode in (0, 1), cli.stderr
    expected = json.loads(cli.stdout)

    uploaded = client.post("/api/missions", files={"file": (mission.name, mission.read_bytes())})
    assert uploaded.status_code == 201, uploaded.text
    response = client.post(
        f"/api/missions/{uploaded.json()['id']}/evaluations",
        json={"vehicle_id": builtin_vehicle_id, **body},
    )
    assert response.status_code == 201, response.text
    got = response.json()
    assert set(got) - set(expected) == API_ONLY
    assert set(expected) <= set(got)
    for key, value in expected.items():
        assert got[key] == value, key
    assert (cli.returncode == 0) == got["feasible"]
