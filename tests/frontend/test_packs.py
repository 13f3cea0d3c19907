"""Pack page in real Chromium against the real server (issue 20): the form adds a pack, the
list shows its estimate and health, the pack's page plots its flights with their bands."""

from __future__ import annotations

from typing import Any

from app.db.engine import make_engine, make_session_factory, session_scope
from app.db.models import FlightRow, PackFlightRow
from tests.frontend.conftest import screenshot


def _record_flights(server: Any, pack_id: int, r_i_ohm: float, n: int) -> None:
    """Per-flight estimates as the recorder stores them at each flight's end, written to the
    server's own database (an ageing pack: -1 % capacity, +3 % resistance per flight)."""
    engine = make_engine(f"sqlite:///{server.log_path.parent / 'flightmargin.db'}", pool=False)
    try:
        with session_scope(make_session_factory(engine)) as s:
            for k in range(n):
                flight = FlightRow(vehicle_name="paper-hexarotor", source="test", state="ended",
                                   pack_id=pack_id)  # fmt: skip
                s.add(flight)
                s.flush()
                c, r = 4.0 * 0.99**k, r_i_ohm * 1.03**k * 1.3
                s.add(
                    PackFlightRow(
                        pack_id=pack_id, flight_id=flight.id, cycle=k + 1, capacity_ah=c,
                        capacity_std_ah=0.08 * c, capacity_determined=False, resistance_ohm=r,
                        resistance_std_ohm=0.07 * r, resistance_determined=True, n_samples=900,
                    )
                )  # fmt: skip
    finally:
        engine.dispose()


def test_the_pack_page_adds_lists_and_plots_a_pack(page: Any, server: Any) -> None:
    page.goto("/#/packs")
    page.wait_for_selector("#pk-battery option", state="attached")
    # the built-in vehicle's battery (other tests on this server may have added others)
    builtin = server.api.get(f"/api/vehicles/{server.vehicle_id()}").json()
    page.select_option("#pk-battery", value=str(builtin["battery_id"]))
    page.fill("#pk-name", "browser pack 1")
    page.fill("#pk-serial", "SN-B1")
    page.select_option("#pk-chem", "LiPo")
    with page.expect_response(lambda r: r.request.method == "POST") as created:
        page.click("#pk-submit")
    assert created.value.status == 201, created.value.text()
    body = created.value.request.post_data_json
    assert body["name"] == "browser pack 1" and body["cells_series"] == 3
    assert isinstance(body["capacity_ah"], float | int) and isinstance(body["battery_id"], int)
    pack = created.value.json()
    row = page.wait_for_selector(f"#pk-list tr[data-pack='{pack['id']}']")
    assert "browser pack 1" in row.inner_text() and "Ah" in row.inner_text()
    assert row.query_selector("[data-pack-health='ok']") is not None
    # a bad pack: the server's error (field named) on the page, nothing stored
    page.fill("#pk-name", "browser pack 2")
    page.fill("#pk-cells", "4")
    with page.expect_response(lambda r: r.request.method == "POST") as refused:
        page.click("#pk-submit")
    assert refused.value.status == 422
    err = page.wait_for_selector(".error[data-status='422']")
    assert "cells_series" in err.inner_text()
    names = [p["name"] for p in server.api.get("/api/packs").json()]
    assert "browser pack 2" not in names

    _record_flights(server, pack["id"], pack["estimate"]["nominal_resistance_ohm"], 12)
    page.goto(f"/#/pack/{pack['id']}")
    page.reload()  # a fresh page: the earlier error is not in the screenshot
    page.wait_for_selector("#pk-title [data-pack-health='flagged']")  # x1.3 x1.03^11 > 1.5
    assert "resistance" in page.inner_text("#pk-reasons")
    for chart in ("#pk-cap-chart", "#pk-res-chart"):
        page.wait_for_selector(f"{chart}[data-points='12']")
        assert page.locator(f"{chart} canvas").count() == 1
    assert "Ah" in page.inner_text("#pk-cap-now") and "mΩ" in page.inner_text("#pk-res-now")
    screenshot(page, "pack-page", doc=True, full_page=True)
    # the list flags it too
    page.goto("/#/packs")
    page.wait_for_selector(f"#pk-list tr[data-pack='{pack['id']}'] [data-pack-health='flagged']")
