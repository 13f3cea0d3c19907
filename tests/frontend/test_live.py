"""Fleet and vehicle views in real Chromium, fed by simulated vehicles over real MAVLink.

Three ``flightmargin sim`` processes fly the 42-waypoint validation mission on 127.0.0.1
(one full pack, one at 45 % SoC, one aged pack in wind); the server connects to each
through MAVSDK and streams estimates on ``/ws/fleet`` and ``/ws/vehicles/{id}``. The test
records the WebSocket frames the browser itself received and checks that what the page
shows is exactly the estimate it says it shows (``data-seq``), that SoC and margin change
as the flight goes on, and that killing a simulator takes the vehicle off GO within 3 s of
the server marking it stale.
"""

from __future__ import annotations

import json
import time

import pytest

from tests.frontend.conftest import screenshot
from tests.frontend.fmt import DASH, mmss, pct
from tests.live.procs import SimProcess
from tests.sim_link import free_port as free_udp_port

SPEEDUP = 10.0
SIMS = [  # (name, extra sim arguments)
    ("paper-hexarotor", ()),
    ("hex-low-pack", ("--soc0", "0.45")),
    ("hex-aged-pack", ("--aged-pack", "--wind-kmh", "25")),
]


def _shown(page, selector: str) -> dict:
    """What one card or banner shows, read in one go so it belongs to one estimate.

    Empty until the element is on the page (a card appears with its vehicle's first
    estimate), so that waiting for it is not a failure.
    """
    if page.query_selector(selector) is None:
        return {"seq": None, "level": None, "soc": "", "margin": ""}
    return page.eval_on_selector(
        selector,
        """(el) => ({
            seq: el.dataset.seq, level: el.dataset.level,
            soc: el.querySelector('[data-role=soc]')?.innerText.split('\\n').pop().trim()
                 ?? el.closest('main').querySelector('[data-role=soc] .v')?.innerText,
            margin: (el.querySelector('[data-role=margin]') ??
                     el.closest('main').querySelector('[data-role=margin] .v'))?.innerText,
        })""",
    )


def _frame(frames: list[dict], vid: int, seq: str) -> dict:
    hits = [f for f in frames if f.get("vehicle_id") == str(vid) and str(f.get("seq")) == seq]
    assert hits, f"the page shows estimate {seq} of vehicle {vid}, which it never received"
    return hits[-1]


def _wait(pred, timeout_s: float, what: str):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


@pytest.mark.slow
@pytest.mark.flaky(reruns=2)  # real processes and UDP timing on a shared machine
def test_fleet_and_vehicle_views_show_live_soc_and_margin(page, server):
    api = server.api
    builtin = api.get(f"/api/vehicles/{server.vehicle_id()}").json()
    ids = [builtin["id"]]
    for name, _ in SIMS[1:]:
        keep = ("battery_id", "power_model_id", "margin", "navigation", "mass_kg", "rotors")
        r = api.post("/api/vehicles", json={"name": name, **{k: builtin[k] for k in keep}})
        if r.status_code == 409:  # a rerun: the first attempt made it
            ids.append(server.vehicle_id(name))
            continue
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    frames: list[dict] = []

    def on_socket(ws) -> None:
        ws.on("framereceived", lambda payload: frames.append(json.loads(payload)))

    page.on("websocket", on_socket)
    sims: list[SimProcess] = []
    try:
        for k, (vid, (_, extra)) in enumerate(zip(ids, SIMS, strict=True)):
            port = free_udp_port()
            r = api.post(f"/api/vehicles/{vid}/connect", json={"url": f"udpin://127.0.0.1:{port}"})
            assert r.status_code == 200, r.text
            sims.append(SimProcess(port, speedup=SPEEDUP, seed=k + 1, sysid=k + 1, extra=extra))

        # ---- fleet: every vehicle's SoC and margin arrive over /ws/fleet ------------------
        page.goto("/#/fleet")
        cards = {vid: f".vcard[data-vehicle-id='{vid}']" for vid in ids}
        for vid, sel in cards.items():
            _wait(
                lambda sel=sel: _shown(page, sel)["margin"].split(" ")[0] not in ("", DASH),
                90, f"a margin on the card of vehicle {vid}",
            )  # fmt: skip
        first = _shown(page, cards[ids[0]])
        later = _wait(
            lambda: (s := _shown(page, cards[ids[0]]))["soc"] != first["soc"]
            and s["margin"] != first["margin"]
            and s,
            60, "SoC and margin to change on the fleet card",
        )  # fmt: skip
        for shown in (first, later):
            f = _frame(frames, ids[0], shown["seq"])
            assert shown["soc"] == pct(f["soc_ekf"])
            assert shown["margin"].split(" ")[0] == mmss(f["flight_time_margin_s"])
        assert float(later["seq"]) > float(first["seq"])
        for vid in ids:  # each card shows its own vehicle's estimate
            s = _shown(page, cards[vid])
            assert s["soc"] == pct(_frame(frames, vid, s["seq"])["soc_ekf"])
        screenshot(page, "fleet", doc=True)
        page.set_viewport_size({"width": 1024, "height": 768})  # a tablet, landscape
        screenshot(page, "fleet-tablet")
        page.set_viewport_size({"width": 1280, "height": 800})

        # ---- vehicle view: banner, figures, map and charts over /ws/vehicles/{id} ----------
        page.click(cards[ids[0]])
        page.wait_for_selector("#vh-banner")
        _wait(
            lambda: all(
                int(page.get_attribute(c, "data-points") or 0) >= 10
                for c in ("#vh-soc", "#vh-tm", "#vh-power", "#vh-alt")
            ),
            60, "10 points on each live chart (altitude included)",
        )  # fmt: skip
        shown = _shown(page, "#vh-banner")
        f = _frame(frames, ids[0], shown["seq"])
        assert shown["soc"] == pct(f["soc_ekf"])
        assert shown["margin"] == mmss(f["flight_time_margin_s"])
        assert shown["level"] in ("go", "amber", "red")
        page.wait_for_selector("#vh-map .pos-icon")
        # the mission as the server downloaded it from the vehicle, with its point of no return
        page.wait_for_selector("#vh-map-note[data-source='vehicle']", state="attached")
        page.wait_for_selector("#vh-map .pnr-icon", state="attached")
        page.wait_for_timeout(7000)  # a flown track, and the page's second look at the history
        screenshot(page, "vehicle", doc=True, full_page=True)
        page.set_viewport_size({"width": 768, "height": 1024})  # a tablet, upright
        page.wait_for_timeout(300)
        screenshot(page, "vehicle-tablet", full_page=True)

        # ---- link loss: no GO on a dead link -------------------------------------------
        sims[0].kill()
        killed = time.monotonic()
        _wait(lambda: "stale" in page.inner_text("#vh-banner"), 10, "the banner to say stale")
        stale_after_s = time.monotonic() - killed
        print(f"banner stale {stale_after_s:.2f} s after the simulator was killed")
        assert stale_after_s <= 3.0 + 2.0, stale_after_s  # the server's 3 s, plus one frame
        assert page.get_attribute("#vh-banner", "data-level") != "go"
        assert page.inner_text("#vh-banner .word") != "GO"
        screenshot(page, "vehicle-stale")
    finally:
        for s in sims:
            s.kill()
        for vid in ids:
            api.post(f"/api/vehicles/{vid}/disconnect")
