"""Pre-flight page in real Chromium against the real server: upload, verdict, map, table.

The page's numbers are checked against an evaluation computed here in-process by the core
(``evaluate_mission``) on the same file and vehicle, not only against what the server sent,
so a page that showed a stale or a wrong report would fail.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import quote

import pytest

from app.core.mission.evaluate import evaluate_mission
from app.core.mission.parse import read_mission_file
from app.profiles import load_vehicle
from tests.frontend.conftest import REPO, screenshot
from tests.frontend.fmt import kj, mmss, pct

MISSIONS = REPO / "tests" / "data" / "missions"
PYRAMIDS = MISSIONS / "ardupilot__mission_pyramids.plan"


def _evaluate_in_page(
    page,
    mission: Path,
    *,
    soc_pct: float | None = None,
    wind_mps: float | None = None,
    payload_kg: float | None = None,
) -> dict:
    page.goto("/#/preflight")
    page.wait_for_selector("#pf-vehicle option", state="attached")
    page.select_option("#pf-vehicle", label="paper-hexarotor")
    page.set_input_files("#pf-file", str(mission))
    if soc_pct is not None:
        page.fill("#pf-soc0", str(soc_pct))
    if wind_mps is not None:
        page.fill("#pf-wind", str(wind_mps))
    if payload_kg is not None:
        page.fill("#pf-payload", str(payload_kg))
    with page.expect_response(
        lambda r: r.request.method == "POST" and r.url.endswith("/evaluations")
    ) as answer:
        page.click("#pf-submit")
    assert answer.value.status == 201, answer.value.text()
    page.wait_for_selector("#pf-banner")
    # the submit handler has finished (its button is back), so the next action is the user's
    page.wait_for_function("document.querySelector('#pf-submit').textContent === 'Evaluate'")
    return answer.value.json()


@pytest.mark.slow
def test_a_forecast_wind_is_sent_shown_and_checked(page, server):
    report = _evaluate_in_page(page, PYRAMIDS, wind_mps=9.5)
    assert report["wind_mps"] == 9.5
    assert page.inner_text("#pf-wind-fig .v") == "9.5 m/s"
    assert page.inner_text("#pf-wind-fig .b") == "training winds unknown"
    assert "forecast wind 9.5 m/s" in page.inner_text("#pf-result")
    # with the field emptied the request carries none and the figure is not drawn
    page.fill("#pf-wind", "")
    with page.expect_response(
        lambda r: r.request.method == "POST" and r.url.endswith("/evaluations")
    ) as answer:
        page.click("#pf-submit")
    assert answer.value.status == 201, answer.value.text()
    assert "wind_mps" not in (answer.value.request.post_data_json or {})
    assert answer.value.json()["wind_mps"] is None
    page.wait_for_function("!document.querySelector('#pf-wind-fig')")
    # a wind beyond 60 m/s is stopped by the form itself (the server's limit, as the
    # field's max): no request goes out and the field says why
    posts: list[str] = []
    page.on("request", lambda r: posts.append(r.url) if r.method == "POST" else None)
    page.fill("#pf-wind", "100")
    page.click("#pf-submit")
    page.wait_for_timeout(500)
    assert posts == []
    assert page.eval_on_selector("#pf-wind", "e => e.validity.rangeOverflow") is True
    assert page.eval_on_selector("#pf-wind", "e => e.validationMessage") != ""


@pytest.mark.slow
def test_a_payload_is_sent_shown_and_enters_a_model_without_mass(page, server):
    report = _evaluate_in_page(page, PYRAMIDS, payload_kg=0.5)
    assert answer_payload(report) == 0.5
    assert page.inner_text("#pf-payload-fig .v") == "0.50 kg"
    assert page.inner_text("#pf-payload-fig .b") == "trained on 0.00 kg"
    assert "trained without a mass" in page.inner_text("#pf-result")


def answer_payload(report: dict) -> float:
    return float(report["payload_kg"])


@pytest.mark.slow
def test_upload_gives_the_verdict_margin_and_point_of_no_return(page, server):
    report = _evaluate_in_page(page, PYRAMIDS)
    truth = evaluate_mission(read_mission_file(str(PYRAMIDS)), load_vehicle("paper-hexarotor"), 1.0)

    assert report["feasible"] is truth.feasible is True
    assert page.inner_text("#pf-verdict").startswith("GO")
    assert page.get_attribute("#pf-banner", "data-level") in ("go", "amber")
    assert page.inner_text("#pf-margin .v") == mmss(truth.flight_time_margin_s)
    lo, hi = truth.flight_time_margin_band_s
    assert page.inner_text("#pf-margin .b") == f"band [{mmss(lo)}, {mmss(hi)}]"

    # one table row per waypoint, with the core's energy and SoC, and the point of no return
    rows = page.locator("#pf-table tbody tr")
    wp = truth.waypoints
    assert rows.count() == wp.leg_index.size
    for k in (0, wp.leg_index.size - 1):
        cells = rows.nth(k).locator("td")
        assert cells.nth(5).inner_text() == kj(float(wp.energy_j[k]))
        assert cells.nth(6).inner_text() == pct(float(wp.soc[k]))
    pnr_leg = truth.point_of_no_return_leg
    assert pnr_leg is not None
    assert page.locator("#pf-table tr.pnr").count() == 1
    assert "point of no return" in rows.nth(pnr_leg).inner_text()

    # the map draws the mission with the point of no return, with no tiles (no internet)
    page.wait_for_selector("#pf-map.blank")
    page.wait_for_selector("#pf-map .pnr-icon")
    assert page.locator("#pf-map .pnr-icon").count() == 1
    assert page.locator("#pf-map path.leaflet-interactive").count() >= 1
    assert page.locator("#pf-soc-chart canvas").count() == 1
    assert page.locator("#pf-energy-chart canvas").count() == 1
    # the altitude profile under the map: home, then each leg's end at its planned altitude
    assert page.get_attribute("#pf-alt-chart", "data-points") == str(1 + len(report["legs"]))
    assert max(lg["to"]["alt_m"] for lg in report["legs"]) > 0
    page.wait_for_timeout(300)  # let the map fit and the charts draw
    screenshot(page, "preflight", doc=True, full_page=True)
    page.set_viewport_size({"width": 768, "height": 1024})
    page.wait_for_timeout(300)
    screenshot(page, "preflight-tablet")


@pytest.mark.slow
def test_a_low_pack_gives_no_go_in_red(page, server):
    report = _evaluate_in_page(page, PYRAMIDS, soc_pct=20)
    truth = evaluate_mission(read_mission_file(str(PYRAMIDS)), load_vehicle("paper-hexarotor"), 0.2)
    assert report["feasible"] is truth.feasible is False
    assert page.inner_text("#pf-verdict") == "NO-GO"
    assert page.get_attribute("#pf-banner", "data-level") == "red"
    assert page.inner_text("#pf-margin .v") == mmss(truth.flight_time_margin_s)
    assert page.inner_text("#pf-margin .v").startswith("-")
    # a pack that runs out: "empty" where the model goes below 0, never a negative charge
    empty = [w for w in report["waypoints"] if w["soc"] < 0]
    assert empty, "the 20 % pack runs out on this mission"
    first = empty[0]
    assert f"empty before item {first['item_index']}" in page.inner_text("#pf-soc-end")
    assert "-" not in "".join(page.locator("#pf-table tbody td:nth-child(7)").all_inner_texts())


@pytest.mark.slow
def test_a_bad_file_shows_the_servers_error_with_its_location(page, server, tmp_path):
    bad = tmp_path / "broken.plan"
    bad.write_text('{"fileType": "Plan", "mission": {"items": [')
    page.goto("/#/preflight")
    page.wait_for_selector("#pf-vehicle option", state="attached")
    page.set_input_files("#pf-file", str(bad))
    page.click("#pf-submit")
    err = page.wait_for_selector(".error[data-status='422']")
    text = err.inner_text()
    assert "POST /api/missions failed with 422" in text
    assert "broken.plan" in text  # where: the server names the file
    assert page.inner_text("#pf-result") == ""  # no verdict shown for a refused file


@pytest.mark.slow
def test_the_map_takes_a_tile_url_from_the_query_string(page, server):
    # a "tile server" on loopback: the server's own static files stand in for tiles
    template = "/vendor/leaflet/images/layers.png?z={z}&x={x}&y={y}"
    page.goto(f"/?tiles={quote(template, safe='')}#/vehicle/{server.vehicle_id()}")
    # (Leaflet blanks tiles it prunes, so look for one that holds the template's URL)
    page.wait_for_selector(
        "#vh-map img.leaflet-tile[src^='/vendor/leaflet/images/layers.png?z=']", state="attached"
    )
    assert page.locator("#vh-map.blank").count() == 0
    # and without one, a blank grid: no request leaves for a tile server
    page.goto(f"/#/vehicle/{server.vehicle_id()}")
    page.wait_for_selector("#vh-map.blank")
    assert page.locator("#vh-map img.leaflet-tile").count() == 0


@pytest.mark.slow
def test_stored_evaluations_are_listed_and_shown_again(page, server):
    report = _evaluate_in_page(page, PYRAMIDS, soc_pct=80)
    page.wait_for_selector(f"#pf-history [data-show='{report['id']}']")
    page.goto("/#/fleet")  # leave, come back: the stored report is what the server kept
    page.goto("/#/preflight")
    page.click(f"#pf-history [data-show='{report['id']}']")
    page.wait_for_selector("#pf-banner")
    assert page.locator("#pf-banner").count() == 1
    assert page.inner_text("#pf-margin .v") == mmss(report["flight_time_margin_s"])
