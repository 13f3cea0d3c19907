"""The flight report page and the vehicle page's calibration, in real Chromium against the
real server (issue 20). A flight is the project's simulator flown through the live
estimator into the server's own database (tests/flight_record.py) after a pre-flight
evaluation of the same mission; history flights are the shared M100 logs uploaded
through the page's form. The page's numbers are checked against figures computed here
from the recorded samples, not only against what the report sent.
"""

from __future__ import annotations

import itertools

import pytest

from app.core.mission.parse import read_mission_file
from app.db.engine import make_engine, make_session_factory
from app.profiles import load_vehicle
from tests.flight_record import fly_and_record
from tests.frontend.conftest import REPO, screenshot
from tests.frontend.fmt import kj, mmss
from tests.m100 import m100_file

PLAN = REPO / "tests" / "data" / "missions" / "MAVSDK__qgroundcontrol_sample.plan"


@pytest.fixture(scope="module")
def flown(server) -> dict:
    api = server.api
    vid = server.vehicle_id()
    m = api.post("/api/missions", files={"file": (PLAN.name, PLAN.read_bytes())})
    assert m.status_code == 201, m.text
    ev = api.post(
        f"/api/missions/{m.json()['id']}/evaluations", json={"vehicle_id": vid, "soc0": 1.0}
    )
    assert ev.status_code == 201, ev.text
    engine = make_engine(f"sqlite:///{server.log_path.parent / 'flightmargin.db'}")
    try:
        fid, _ = fly_and_record(
            make_session_factory(engine), load_vehicle("paper-hexarotor"),
            read_mission_file(PLAN), vehicle_id=vid,
        )  # fmt: skip
    finally:
        engine.dispose()
    return {"flight_id": fid, "evaluation": ev.json(), "mission": m.json(), "vehicle_id": vid}


def _energy_by_hand(samples: list[dict]) -> float:
    air = [s for s in samples if s["in_air"]]
    t0, t1 = air[0]["time_s"], air[-1]["time_s"]
    ok = [s for s in samples if s["battery_valid"]]
    return sum(
        0.5 * (a["voltage_v"] * a["current_a"] + b["voltage_v"] * b["current_a"])
        * (b["time_s"] - a["time_s"])
        for a, b in itertools.pairwise(ok)
        if t0 <= a["time_s"] and b["time_s"] <= t1
    )  # fmt: skip


def test_the_flight_report_shows_predicted_against_flown(page, server, flown) -> None:
    fid, ev = flown["flight_id"], flown["evaluation"]
    page.goto(f"/#/flight/{fid}")
    page.wait_for_selector("#fr-compare")
    title = page.inner_text("#fr-title")
    assert "paper-hexarotor" in title  # the vehicle's name
    assert flown["mission"]["name"] in page.inner_text("#fr-predicted .title")
    assert page.inner_text("[data-role=pred-margin] .v") == mmss(ev["flight_time_margin_s"])
    lo, hi = ev["flight_time_margin_band_s"]
    assert page.inner_text("[data-role=pred-margin] .b") == f"band [{mmss(lo)}, {mmss(hi)}]"
    assert page.inner_text("[data-role=pred-energy] .v") == kj(ev["energy_required_j"])
    samples = server.api.get(f"/api/flights/{fid}").json()["samples"]
    energy = _energy_by_hand(samples)
    assert page.inner_text("[data-role=flown-energy] .v") == kj(energy)
    assert page.inner_text("#fr-compare tr[data-figure=energy] [data-role=flown]") == kj(energy)
    err = 100 * (ev["energy_required_j"] - energy) / energy
    cell = page.inner_text("#fr-compare tr[data-figure=energy] [data-role=error]")
    assert cell.endswith(f"({'+' if err > 0 else ''}{err:.1f} %)"), cell
    side = page.inner_text("#fr-compare tr[data-figure=energy] [data-role=side]")
    assert side == ("optimistic" if err < 0 else "pessimistic")
    for row in ("energy", "time", "margin"):  # every number carries its unit
        text = page.inner_text(f"#fr-compare tr[data-figure={row}]")
        assert ("kJ" in text) if row == "energy" else (":" in text), text
    # the charts carry the live estimates and the pre-flight lines
    assert int(page.get_attribute("#fr-tm", "data-points")) > 10
    assert int(page.get_attribute("#fr-energy", "data-points")) > 10
    screenshot(page, "flight-report", doc=True, full_page=True)


def test_the_calibration_section_takes_logs_and_shows_the_error_per_flight(page, server) -> None:
    api = server.api
    r = api.post("/api/vehicles/compose", json={
        "base_vehicle_id": server.vehicle_id(), "name": "m100-page", "cells_series": 6,
        "capacity_ah": 4.5, "mass_kg": 3.4,
    })  # fmt: skip
    assert r.status_code == 201, r.text
    vid = r.json()["vehicle"]["id"]
    page.goto(f"/#/vehicle/{vid}")
    page.wait_for_selector("#cal-summary")
    page.wait_for_function("document.querySelector('#cal').parentElement.dataset.flights === '0'")
    for n, payload in ((10, "0"), (93, "0.5")):
        page.set_input_files("#cal-file", str(m100_file(n)))
        page.fill("#cal-payload", payload)
        with page.expect_response(lambda x: x.url.endswith("/history")) as answer:
            page.click("#cal-submit")
        assert answer.value.status == 201, answer.value.text()
        page.wait_for_function(
            f"document.querySelectorAll('#cal-table tbody tr').length === {1 if n == 10 else 2}"
        )
    cal = api.get(f"/api/vehicles/{vid}/calibration").json()
    assert cal["n_flights"] == 2
    for f in cal["flights"]:
        row = f"#cal-table tr[data-flight-id='{f['flight_id']}']"
        for role, key in (("energy-error", "energy_error_pct"), ("time-error", "time_error_pct")):
            v = f[key]
            want = f"{'+' if v > 0 else ''}{v:.1f} %"
            assert page.inner_text(f"{row} [data-role={role}]") == want
    s = cal["summary"]["energy"]
    assert page.inner_text("#cal-summary [data-figure=energy] [data-role=inside]") == (
        f"{s['inside_band']} of {s['flights']}"
    )
    assert page.inner_text("#cal-summary [data-figure=energy] [data-role=optimistic]") == str(
        s["optimistic"]
    )
    screenshot(page, "vehicle-calibration", doc=True, full_page=True)
    # a row leads to its flight report
    first = cal["flights"][0]["flight_id"]
    page.click(f"#cal-table tr[data-flight-id='{first}'] a")
    page.wait_for_selector("#fr-compare")
    assert page.inner_text("#fr-title").endswith("m100-page")
