// The vehicle page's calibration section: across the vehicle's flights, the error of the
// pre-flight prediction (energy and time, %; the margin, s), the share of flights whose
// truth was inside the band and which side the predictions err on
// (GET /api/vehicles/{id}/calibration); and a form to add a flight log as history
// (POST /api/vehicles/{id}/history: the route it flew is evaluated as before take-off).

import * as api from "../api.js";
import { showError } from "../errors.js";
import { DASH, esc, isNum, mmss } from "../format.js";

const pctText = (v) => (isNum(v) ? `${v > 0 ? "+" : ""}${v.toFixed(1)} %` : DASH);
const secText = (v) => (isNum(v) ? `${v > 0 ? "+" : "-"}${mmss(Math.abs(v))}` : DASH);
const share = (s) => (isNum(s.inside_band_share) ? `${(100 * s.inside_band_share).toFixed(0)} %` : DASH);

function summaryHtml(name, s) {
  if (!s || !s.flights) return `<li data-figure="${name}">${name}: no flight with a prediction</li>`;
  return `<li data-figure="${name}"><b>${name}</b>: ${s.flights} flights; truth inside the band in
    <span data-role="inside">${s.inside_band} of ${s.flights}</span> (${share(s)});
    optimistic <span data-role="optimistic">${s.optimistic}</span>, pessimistic
    <span data-role="pessimistic">${s.pessimistic}</span>${isNum(s.mean_abs_error_pct) ? `; mean |error| ${s.mean_abs_error_pct.toFixed(1)} %` : ""}</li>`;
}

function sideCell(c) {
  if (!c) return `<td>${DASH}</td>`;
  const inside = c.inside_band === null ? "" : c.inside_band ? " · in band" : " · outside band";
  return `<td class="side-${esc(c.side)}">${esc(c.side)}${inside}</td>`;
}

export function mountCalibration(el, vehicleId) {
  el.innerHTML = `
    <div class="card" id="cal">
      <div class="title">Calibration: the pre-flight prediction against what was flown</div>
      <ul class="small" id="cal-summary"><li class="muted">loading…</li></ul>
      <div class="table-wrap" style="max-height:320px"><table id="cal-table">
        <thead><tr><th>flight</th><th>flown</th><th>mission</th><th class="r">energy error</th><th>energy</th>
        <th class="r">time error</th><th>time</th><th class="r">margin error</th><th>margin</th></tr></thead><tbody></tbody></table></div>
      <p class="muted small">Error = predicted − flown, in % of what was flown (the margin in mm:ss against the margin left at landing).
        Optimistic: the prediction said there was more than there was (less energy or time needed, more margin).</p>
      <form class="form-row" id="cal-upload">
        <div class="field"><label for="cal-file">Flight log as history</label><input type="file" id="cal-file" required></div>
        <div class="field"><label for="cal-payload">Payload (kg)</label><input id="cal-payload" type="number" min="0" step="0.01" size="6" placeholder="from the log"></div>
        <div class="field"><label for="cal-when">Flown at</label><input id="cal-when" type="datetime-local"></div>
        <button type="submit" id="cal-submit">Add to the history</button>
      </form>
    </div>`;
  const $ = (s) => el.querySelector(s);

  async function load() {
    let cal;
    try {
      cal = await api.get(`/api/vehicles/${encodeURIComponent(vehicleId)}/calibration`);
    } catch (err) {
      showError(err, "calibration");
      return;
    }
    const s = cal.summary ?? {};
    $("#cal-summary").innerHTML = cal.n_with_prediction
      ? [summaryHtml("energy", s.energy), summaryHtml("time", s.time), summaryHtml("margin", s.margin)].join("")
      : `<li class="muted">${cal.n_flights ? `${cal.n_flights} flights, none tied to a pre-flight evaluation` : "No flights recorded yet."}</li>`;
    $("#cal-table tbody").innerHTML = (cal.flights ?? [])
      .map((f) => `<tr data-flight-id="${esc(f.flight_id)}">
        <td><a href="#/flight/${esc(f.flight_id)}" title="flight ${esc(f.flight_id)}">report</a></td>
        <td>${f.started_at ? esc(new Date(f.started_at).toLocaleString()) : DASH}</td>
        <td>${esc(f.mission ?? DASH)}</td>
        <td class="r" data-role="energy-error">${pctText(f.energy_error_pct)}</td>${sideCell(f.energy)}
        <td class="r" data-role="time-error">${pctText(f.time_error_pct)}</td>${sideCell(f.time)}
        <td class="r" data-role="margin-error">${secText(f.margin_error_s)}</td>${sideCell(f.margin)}</tr>`)
      .join("");
    el.dataset.flights = String(cal.n_flights);
  }

  $("#cal-upload").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const file = $("#cal-file").files[0];
    if (!file) return;
    const form = new FormData();
    form.append("file", file, file.name);
    if ($("#cal-payload").value !== "") form.append("payload_kg", $("#cal-payload").value);
    if ($("#cal-when").value) form.append("flown_at", $("#cal-when").value);
    const button = $("#cal-submit");
    button.disabled = true;
    button.textContent = "Adding…";
    try {
      await api.post(`/api/vehicles/${encodeURIComponent(vehicleId)}/history`, { form });
      $("#cal-upload").reset();
      await load();
    } catch (err) {
      showError(err, `adding ${file.name}`);
    } finally {
      button.disabled = false;
      button.textContent = "Add to the history";
    }
  });
  return load();
}
