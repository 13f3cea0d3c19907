"""``flightmargin evaluate --pack``: a pack from the database (issue 20)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.db import migrate
from app.db import packs as packs_db
from app.db import repositories as repo
from app.db.engine import make_engine, make_session_factory, session_scope
from app.db.models import FlightRow, PackFlightRow
from app.services.packs import PackFields

BOX = str(
    Path(__file__).resolve().parents[1] / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
)


@pytest.fixture
def database(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    migrate.upgrade(url)
    engine = make_engine(url, pool=False)
    with session_scope(make_session_factory(engine)) as s:
        repo.seed_builtin(s)
        vehicle = repo.builtin_vehicle(s)
        assert vehicle is not None
        fields = PackFields(name="old pack", serial="", chemistry="LiPo", cells_series=3,
                            capacity_ah=4.0)  # fmt: skip
        pack = packs_db.create_pack(s, battery_id=vehicle.battery_id, fields=fields)
        r_i = repo.battery_from_row(vehicle.battery).ecm.r_i_ohm
        for k in range(5):
            flight = FlightRow(vehicle_name="paper-hexarotor", source="t", pack_id=pack.id)
            s.add(flight)
            s.flush()
            s.add(
                PackFlightRow(
                    pack_id=pack.id, flight_id=flight.id, cycle=k + 1, capacity_ah=3.0,
                    capacity_std_ah=0.2, resistance_ohm=1.7 * r_i,
                    resistance_std_ohm=0.1 * r_i, resistance_determined=True,
                )
            )  # fmt: skip
    engine.dispose()
    monkeypatch.setenv("DATABASE_URL", url)
    return url


def test_evaluate_on_a_stored_pack(database: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", BOX, "--json"]) == 0
    nominal = json.loads(capsys.readouterr().out)
    code = main(["evaluate", BOX, "--json", "--pack", "old pack"])
    rep = json.loads(capsys.readouterr().out)
    assert code == (0 if rep["feasible"] else 1)
    assert rep["pack"]["name"] == "old pack" and rep["pack_health"]["flag"] is True
    assert rep["flight_time_margin_s"] < nominal["flight_time_margin_s"]
    assert rep["flight_time_margin_band_s"][0] < nominal["flight_time_margin_band_s"][0]
    main(["evaluate", BOX, "--pack", "old pack"])
    out = capsys.readouterr().out
    assert "Pack 'old pack' (5 flights): capacity 3.00 +/- " in out
    assert "pack health BELOW THRESHOLD" in out and "mOhm" in out


def test_an_unknown_pack_is_bad_input(database: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", BOX, "--pack", "no such pack"]) == 2
    err = capsys.readouterr().err
    assert "--pack" in err and "no such pack" in err
