"""``plan-from-log`` on real DJI Matrice 100 flights (shared data; tests/m100.py): the route
read back by the project's parser has the triangle flown, at the programmed speed and
altitude, climbing as the vehicle did."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.mission.legs import plan_legs
from app.core.mission.parse import read_mission_file
from app.core.vehicle import NavigationLimits
from app.logs import load_flight_log
from tests.m100 import m100_file


def test_route_of_a_real_flight(tmp_path: Path, capsys) -> None:
    src = m100_file(150)  # R1, 12 m/s, 100 m
    out = tmp_path / "route.plan"
    assert main(["plan-from-log", str(src), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3 turning points" in text and "wrote" in text
    mission = read_mission_file(out)
    legs = plan_legs(mission, NavigationLimits())
    # the horizontal route against the flight's own horizontal distance (ground speed
    # integrated over the airborne time): the corners are cut by at most the tolerance
    rec = load_flight_log(src)
    flown_m = float(np.nansum(rec["v_h_mps"][rec["in_air"] == 1]) / rec.metadata["rate_hz"])
    assert sum(lg.horizontal_m for lg in legs) == pytest.approx(flown_m, rel=0.05)
    cruise = [lg for lg in legs if lg.horizontal_m > 50]
    assert len(cruise) == 3
    assert [lg.alt_rel_m for lg in cruise] == pytest.approx([100.0] * 3, abs=3.0)
    assert all(10.0 < lg.horizontal_speed_mps <= 12.5 for lg in cruise)
    assert legs[0].kind == "takeoff" and legs[0].climb_speed_mps == pytest.approx(3.0, abs=0.3)
    assert legs[-1].kind == "land"


def test_programmed_speed_and_refusals(tmp_path: Path, capsys) -> None:
    out = tmp_path / "r.plan"
    assert main(["plan-from-log", str(m100_file(93)), "--out", str(out), "--speed-mps", "6"]) == 0
    capsys.readouterr()
    plan = json.loads(out.read_text())
    speeds = {it["params"][1] for it in plan["mission"]["items"]
              if it["command"] == 178 and it["params"][0] == 1}  # fmt: skip
    assert speeds == {6.0}
    assert main(["plan-from-log", str(m100_file(216)), "--out", str(out)]) == 2  # ground run
    assert "no airborne samples" in capsys.readouterr().err
    assert main(["plan-from-log", str(m100_file(93)), "--out", str(out),
                 "--tolerance-m", "0"]) == 2  # fmt: skip
    assert "--tolerance-m must be a number in (0, 1000]" in capsys.readouterr().err
