"""Lists for people (issue 19): newest first, a total, a cursor to the next page, and
evaluation summaries instead of whole reports (1000 were 11.6 MB, and the history never
showed anything newer than the 1000th)."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from app.db.models import JobRow

MISSIONS = Path(__file__).resolve().parents[1] / "data" / "missions"
BOX = MISSIONS / "PX4-Autopilot__MC_mission_box.plan"


def _next(response) -> str | None:  # type: ignore[no-untyped-def]
    link = response.headers.get("link")
    if link is None:
        return None
    url, rel = link.split(";")
    assert rel.strip() == 'rel="next"'
    return url.strip()[1:-1]


def test_missions_newest_first_with_total_and_cursor(client: TestClient) -> None:
    ids = []
    for k in range(5):
        r = client.post("/api/missions", files={"file": (f"m{k}.plan", BOX.read_bytes())})
        assert r.status_code == 201
        ids.append(r.json()["id"])
    first = client.get("/api/missions?limit=2")
    total = int(first.headers["x-total-count"])
    assert total >= 5
    assert [m["id"] for m in first.json()] == ids[::-1][:2]
    seen = [m["id"] for m in first.json()]
    url = _next(first)
    while url is not None:
        assert "before=" in url and "offset" not in parse_qs(urlsplit(url).query)
        page = client.get(url)
        assert int(page.headers["x-total-count"]) == total
        seen += [m["id"] for m in page.json()]
        url = _next(page)
    assert seen == sorted(seen, reverse=True) and len(seen) == total == len(set(seen))
    # a cursor stays put while items are added: the page below ids[2] is the same after
    below = client.get(f"/api/missions?limit=2&before={ids[2]}").json()
    client.post("/api/missions", files={"file": ("later.plan", BOX.read_bytes())})
    assert client.get(f"/api/missions?limit=2&before={ids[2]}").json() == below


def test_evaluation_lists_are_summaries_unless_full(
    client: TestClient, builtin_vehicle_id: int
) -> None:
    mission = client.post("/api/missions", files={"file": ("box.plan", BOX.read_bytes())}).json()
    made = []
    for soc0 in (1.0, 0.5, 0.3):
        r = client.post(f"/api/missions/{mission['id']}/evaluations",
                        json={"vehicle_id": builtin_vehicle_id, "soc0": soc0})  # fmt: skip
        assert r.status_code == 201, r.text
        made.append(r.json())
    summary = client.get(f"/api/missions/{mission['id']}/evaluations")
    assert summary.headers["x-total-count"] == "3"
    items = summary.json()
    assert [e["id"] for e in items] == [e["id"] for e in made[::-1]]
    newest = items[0]
    for key in ("feasible", "flight_time_margin_s", "flight_time_margin_band_s", "soc0",
                "mission", "vehicle", "created_at"):  # fmt: skip
        assert key in newest, key
    assert newest["soc0"] == 0.3
    for heavy in ("segments", "legs", "waypoints", "mission_native"):
        assert heavy not in newest
    full = client.get(f"/api/missions/{mission['id']}/evaluations?view=full").json()
    assert "segments" in full[0] and full[0]["id"] == newest["id"]
    assert len(summary.content) * 5 < len(client.get(
        f"/api/missions/{mission['id']}/evaluations?view=full").content)  # fmt: skip
    for path in ("/api/evaluations", f"/api/vehicles/{builtin_vehicle_id}/evaluations"):
        r = client.get(path + "?limit=1")
        assert r.json()[0]["id"] == newest["id"] and "segments" not in r.json()[0]
        assert int(r.headers["x-total-count"]) >= 3 and _next(r) is not None
    assert client.get("/api/evaluations?view=everything").status_code == 422


def test_jobs_page_with_an_offset(client: TestClient, db_session: Session) -> None:
    for k in range(3):
        db_session.add(JobRow(id=f"{k:032d}", kind="fit-battery", state="succeeded",
                              params={}, progress={}, cancel_requested=False))  # fmt: skip
    db_session.flush()
    r = client.get("/api/jobs?limit=2")
    assert r.status_code == 200 and int(r.headers["x-total-count"]) >= 3
    link = _next(r)
    assert link is not None and "offset=2" in link and "before" not in link
    assert len(client.get(link).json()) >= 1
