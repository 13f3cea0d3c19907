"""Profiles page in real Chromium against the real server: edit a vehicle, train a model."""

from __future__ import annotations

import time

import pytest

from tests.frontend.conftest import REPO, screenshot

LOG = REPO / "tests" / "data" / "logs" / "ardupilot-octo-power-module.log"
HPPC = REPO / "tests" / "data" / "battery" / "ornl-cell-hppc-25c.csv"


@pytest.mark.slow
def test_editing_a_vehicle_in_the_form_stores_it(page, server):
    builtin = server.vehicle_id()
    page.goto("/#/profiles")
    page.click("[data-tab='vehicles']")
    # the built-in vehicle is read-only: the form says so and cannot save
    page.click(f"[data-edit='{builtin}']")
    page.wait_for_selector("#pr-edit-form button[type=submit][disabled]")
    # "New..." starts from the first stored vehicle (its battery, model, margins)
    page.click("#pr-new")
    page.wait_for_selector("#pr-new-form #new-name")
    page.fill("#new-name", "browser-copter")
    with page.expect_response(lambda r: r.request.method == "POST") as created:
        page.click("#pr-new-form button[type=submit]")
    assert created.value.status == 201, created.value.text()
    vid = created.value.json()["id"]
    base = server.api.get(f"/api/vehicles/{builtin}").json()
    new = server.api.get(f"/api/vehicles/{vid}").json()
    assert new["margin"] == base["margin"] and new["battery_id"] == base["battery_id"]
    page.wait_for_selector("#pr-edit-form #f-mavlink_url")
    page.fill("#f-mavlink_url", "udpin://127.0.0.1:14999")
    page.fill("#f-mass_kg", "1.9")
    with page.expect_response(lambda r: r.request.method == "PATCH") as answer:
        page.click("#pr-edit-form button[type=submit]")
    assert answer.value.status == 200, answer.value.text()
    assert answer.value.request.post_data_json == {
        "mavlink_url": "udpin://127.0.0.1:14999",
        "mass_kg": 1.9,
    }
    stored = server.api.get(f"/api/vehicles/{vid}").json()
    assert stored["mavlink_url"] == "udpin://127.0.0.1:14999"
    assert stored["mass_kg"] == 1.9
    page.wait_for_selector(f"#pr-list tr[data-id='{vid}'] >> text=1.9 kg")
    # a value the server refuses comes back as an error on the page, and nothing is stored
    page.wait_for_selector("#pr-editor .badge.go >> text=saved")  # the form is rebuilt by now
    page.fill("#f-mass_kg", "-3")
    with page.expect_response(lambda r: r.request.method == "PATCH") as refused:
        page.click("#pr-edit-form button[type=submit]")
    assert refused.value.status == 422, (refused.value.request.post_data, refused.value.text())
    err = page.wait_for_selector(".error[data-status='422']")
    assert "mass_kg" in err.inner_text()
    assert server.api.get(f"/api/vehicles/{vid}").json()["mass_kg"] == 1.9
    server.api.delete(f"/api/vehicles/{vid}").raise_for_status()


@pytest.mark.slow
def test_a_training_jobs_progress_bar_moves_to_done(page, server):
    n_models = len(server.api.get("/api/power-models").json())
    page.goto("/#/profiles")
    page.click("[data-tab='power-models']")
    page.wait_for_selector("#pr-job-form #job-file", state="attached")
    page.set_input_files("#job-file", str(LOG))
    page.fill("#job-name", "browser-trained")
    page.fill("#job-particles", "8")
    # long enough that the page polls it mid-run even on an idle machine (~0.1 s an iteration)
    page.fill("#job-iterations", "120")
    page.click("#pr-job-form button[type=submit]")
    page.wait_for_selector("#job-progress")
    fractions: list[float] = []
    state = ""
    shot_taken = False
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        fractions.append(float(page.get_attribute("#job-progress", "data-fraction") or "nan"))
        state = page.get_attribute("#job-text", "data-state") or ""
        if 0 < fractions[-1] < 1 and not shot_taken:
            screenshot(page, "profiles-training")
            shot_taken = True
        if state in ("succeeded", "failed", "cancelled"):
            break
        page.wait_for_timeout(100)
    assert state == "succeeded", page.inner_text("#job-text")
    moving = [f for f in fractions if 0 < f < 1]
    assert moving, f"the bar never showed a fraction between 0 and 1: {fractions}"
    assert fractions == sorted(fractions), "the bar went backwards"
    # The bar and the state are set in one render but read in two round trips: the last
    # poll may read the bar just before that render. Read it again now.
    assert float(page.get_attribute("#job-progress", "data-fraction") or "nan") == 1.0
    width = page.eval_on_selector("#job-progress .bar", "e => e.style.width")
    assert width == "100%"
    # the text names the stored model, and the list shows it
    models = server.api.get("/api/power-models").json()
    assert len(models) == n_models + 1
    new = max(models, key=lambda m: m["id"])
    assert new["name"] == "browser-trained"
    assert f"stored as #{new['id']}" in page.inner_text("#job-text")
    page.wait_for_selector(f"#pr-list tr[data-id='{new['id']}']")


@pytest.mark.slow
def test_a_battery_fit_from_the_form_stores_a_battery(page, server):
    n = len(server.api.get("/api/batteries").json())
    page.goto("/#/profiles")
    page.wait_for_selector("#pr-job-form #job-file", state="attached")  # batteries tab first
    page.set_input_files("#job-file", str(HPPC))
    page.fill("#job-name", "browser-fitted cell")
    page.fill("#job-rules", "3")  # fewer fuzzy rules: a quicker fit, the same code path
    page.click("#pr-job-form button[type=submit]")
    page.wait_for_selector("#job-text[data-state='succeeded']", timeout=180_000)
    assert page.get_attribute("#job-progress", "data-fraction") == "1"
    batteries = server.api.get("/api/batteries").json()
    assert len(batteries) == n + 1
    new = max(batteries, key=lambda b: b["id"])
    assert new["name"] == "browser-fitted cell"
    assert f"stored as #{new['id']}" in page.inner_text("#job-text")
    page.wait_for_selector(f"#pr-list tr[data-id='{new['id']}']")
    # it opens as a form with units (no JSON), its OCV curve drawn; an edit is stored
    page.click(f"[data-edit='{new['id']}']")
    page.wait_for_selector("#pr-edit-form #f-capacity_ah")
    assert page.inner_text("#pr-editor h2") == "Battery: browser-fitted cell"
    assert page.locator("#pr-editor textarea").count() == 0
    page.wait_for_selector("#pr-ocv canvas")
    assert " Ah" in page.inner_text(f"#pr-list tr[data-id='{new['id']}']")
    fitted = float(page.input_value("#f-capacity_ah"))
    page.fill("#f-capacity_ah", f"{fitted * 0.9:.4f}")
    with page.expect_response(lambda r: r.request.method == "PUT") as answer:
        page.click("#pr-edit-form button[type=submit]")
    assert answer.value.status == 200, answer.value.text()
    stored = server.api.get(f"/api/batteries/{new['id']}").json()
    assert stored["capacity_ah"] == pytest.approx(fitted * 0.9, rel=1e-3)
    assert stored["document"]["ocv_of_soc"] == answer.value.request.post_data_json["ocv_of_soc"]


@pytest.mark.slow
def test_profiles_read_as_names_and_forms(page, server):
    """Names, not ids; forms, not JSON; the way to edit in sight at 1400 px."""
    page.set_viewport_size({"width": 1400, "height": 900})
    builtin = server.api.get(f"/api/vehicles/{server.vehicle_id()}").json()
    battery = server.api.get(f"/api/batteries/{builtin['battery_id']}").json()
    model = server.api.get(f"/api/power-models/{builtin['power_model_id']}").json()
    page.goto("/#/profiles")
    page.click("[data-tab='vehicles']")
    row = page.wait_for_selector(f"#pr-list tr[data-id='{builtin['id']}']")
    text = row.inner_text()
    assert battery["name"] in text and model["name"] in text
    button = page.locator(f"[data-edit='{builtin['id']}']")
    box = button.bounding_box()
    assert box is not None and box["x"] + box["width"] <= 1400, box
    button.click()
    page.wait_for_selector("#pr-edit-form #f-battery_id")
    assert page.inner_text("#pr-editor h2") == f"Vehicle: {builtin['name']}"
    chosen = page.eval_on_selector("#f-battery_id", "s => s.options[s.selectedIndex].text")
    assert chosen.startswith(battery["name"])
    # SoC_s and delta_T,max as percentages, each with its unit
    assert float(page.input_value("#f-soc_s")) == pytest.approx(builtin["margin"]["soc_s"] * 100)
    assert page.locator("#pr-editor textarea:not(#f-description)").count() == 0
    submit = page.inner_text("#pr-edit-form button[type=submit]")
    assert submit == "Save changes", submit
    screenshot(page, "profiles-vehicle-form", doc=True, full_page=True)
    page.click("[data-tab='power-models']")
    page.click(f"[data-edit='{model['id']}']")
    page.wait_for_selector("#pr-editor table.kv")
    assert "clusters" in page.inner_text("#pr-editor table.kv")
    assert page.locator("#pr-editor textarea").count() == 0
