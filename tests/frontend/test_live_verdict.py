"""A 25 % pack in real Chromium: the dashboard never shows GO, from connect to landing.

``flightmargin sim`` flies the PX4 box mission from 25 % SoC over real MAVLink (UDP on
127.0.0.1) after 10 s armed on the ground; the server connects through MAVSDK. The page's
fleet card is watched by a MutationObserver installed before the page loads, so every
verdict the page renders is seen (the card is re-rendered for every estimate), and every
WebSocket frame the browser received is kept. Issue 18: on the ground the live verdict is
the pre-flight check (NO-GO or CAUTION for this pack, never GO); the first estimates in
the air are no more optimistic; once landed and disarmed the card says LANDED and the
recorded flight is closed (``ended``).
"""

from __future__ import annotations

import json
import time

import pytest

from tests.frontend.conftest import REPO, screenshot
from tests.live.procs import SimProcess
from tests.sim_link import free_port as free_udp_port

MISSION = REPO / "tests" / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
SPEEDUP = 2.0
GROUND_S = 10.0

WATCH = """
window.__shown = [];
new MutationObserver(() => {
  for (const card of document.querySelectorAll(".vcard")) {
    const word = card.querySelector("[data-role=verdict]")?.innerText ?? "";
    const phase = card.querySelector("[data-role=phase]")?.innerText ?? "";
    const seq = card.dataset.seq ?? "";
    const last = window.__shown[window.__shown.length - 1];
    if (!last || last.word !== word || last.seq !== seq || last.phase !== phase) {
      window.__shown.push({ id: card.dataset.vehicleId, word, phase, seq });
    }
  }
}).observe(document, { subtree: true, childList: true, attributes: true });
"""


def _wait(page, pred, timeout_s: float, what: str):
    """Poll ``pred`` while Playwright runs its event handlers (frames arrive only then)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        page.wait_for_timeout(200)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


@pytest.mark.slow
@pytest.mark.flaky(reruns=2)  # real processes and UDP timing on a shared machine
def test_a_25_percent_pack_is_never_go_from_connect_to_landing(page, server):
    api = server.api
    vid = server.vehicle_id()
    frames: list[dict] = []

    def on_frame(payload: str) -> None:
        msg = json.loads(payload)  # one estimate, a list, or {"estimates": [...]}
        frames.extend(msg if isinstance(msg, list) else msg.get("estimates", [msg]))

    page.on("websocket", lambda ws: ws.on("framereceived", on_frame))
    page.add_init_script(WATCH)
    page.goto("/#/fleet")
    page.wait_for_selector(f".vcard[data-vehicle-id='{vid}']")
    port = free_udp_port()
    r = api.post(f"/api/vehicles/{vid}/connect", json={"url": f"udpin://127.0.0.1:{port}"})
    assert r.status_code == 200, r.text
    sim = SimProcess(
        port, speedup=SPEEDUP, mission=str(MISSION),
        extra=("--soc0", "0.25", "--ground-s", str(GROUND_S)),
    )  # fmt: skip
    card = f".vcard[data-vehicle-id='{vid}']"
    try:
        _wait(
            page,
            lambda: any(f.get("phase") == "pre-flight" and f.get("verdict") in ("NO-GO", "CAUTION")
                        for f in frames),
            60, "the pre-flight check on the ground",
        )  # fmt: skip
        screenshot(page, "fleet-preflight-25pct")
        _wait(
            page,
            lambda: page.inner_text(f"{card} [data-role=verdict]") == "LANDED",
            120, "the card to say LANDED",
        )  # fmt: skip
        screenshot(page, "fleet-landed-25pct")
        shown = page.evaluate("window.__shown")
        mine = [s for s in shown if s["id"] == str(vid)]
        words = [s["word"] for s in mine]
        assert "GO" not in words, mine
        assert any(s["phase"].startswith("on the ground") for s in mine), mine
        assert any(s["phase"] == "in flight" or s["phase"].startswith("taking off") for s in mine)
        assert "landed" in page.inner_text(f"{card} [data-role=phase]")
        ests = [
            f for f in frames if f.get("type") == "estimate" and f.get("vehicle_id") == str(vid)
        ]
        assert ests and all(f["verdict"] != "GO" for f in ests)
        assert {"pre-flight", "landed"} <= {f.get("phase") for f in ests}
        # the ground figure is the pre-flight check: a NO-GO or a band below 0, never thousands
        ground = [f for f in ests if f.get("phase") == "pre-flight" and f["flight_time_margin_s"]]
        assert ground and all(f["flight_time_margin_band_s"][0] < 0 for f in ground)
        airborne = [f for f in ests if f.get("phase") in ("hand-over", "in flight")]
        assert airborne and max(f["flight_time_margin_s"] for f in airborne) < 300.0
        ended = [f for f in ests if f.get("flight_ended")]
        assert ended, "no estimate said the flight ended (landed and disarmed)"
        flight_id = ended[0]["flight_id"]
        _wait(
            page,
            lambda: api.get(f"/api/flights/{flight_id}").json().get("state") == "ended",
            15, "the recorded flight to be closed",
        )  # fmt: skip
    finally:
        sim.kill()
        api.post(f"/api/vehicles/{vid}/disconnect")
