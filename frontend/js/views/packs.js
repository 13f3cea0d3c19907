// Packs: the physical packs, each of a battery model (issue 20). A form to add one, the list
// with each pack's current estimate and its health flag, and per pack (#/pack/ID) its capacity
// and resistance across its flights: each flight's estimate (points) and the pack's estimate
// as it stood after that flight (line) with its 1.96-sigma band, beside the nominal value and
// the health threshold.
//
// API: GET /api/packs, POST /api/packs {"name", "serial", "chemistry", "cells_series",
// "capacity_ah", "battery_id", "notes"}, GET /api/packs/{id} (with "history"), GET /api/batteries.

import * as api from "../api.js";
import { showError } from "../errors.js";
import { DASH, esc, isNum } from "../format.js";
import { TimeChart } from "../charts.js";

const K = 1.96; // the band the margin uses (app.core.battery.pack_history.BAND_K)

const ah = (x, d = 2) => (isNum(x) ? `${x.toFixed(d)} Ah` : DASH);
const mohm = (x, d = 1) => (isNum(x) ? `${(x * 1000).toFixed(d)} mΩ` : DASH);
const pm = (v, s, f) => (isNum(v) ? `${f(v)}${isNum(s) ? ` ± ${f(s)}` : ""}` : DASH);

/** The health badge: "pack health" flagged (with the reasons as its title), or OK. */
export function healthBadge(health) {
  if (!health) return "";
  if (health.flag) {
    const why = (health.reasons ?? []).join("; ");
    return `<span class="badge red" data-pack-health="flagged" title="${esc(why)}">pack health: below threshold</span>`;
  }
  return `<span class="badge go" data-pack-health="ok">pack health OK</span>`;
}

export async function mount(el, params = []) {
  const packId = params[0];
  if (packId) return mountOne(el, packId);
  el.innerHTML = `
    <h1>Packs</h1>
    <p class="muted small">A pack is a physical battery of a battery model. Name it when a vehicle connects or in the
      pre-flight check: each recorded flight re-estimates its capacity and resistance, and the checks use that estimate.</p>
    <form class="card" id="pk-form">
      <h2>Add a pack</h2>
      <div class="form-row">
        <div class="field"><label for="pk-name">Name or label</label><input id="pk-name" required maxlength="200"></div>
        <div class="field"><label for="pk-serial">Serial number (optional)</label><input id="pk-serial" maxlength="200"></div>
        <div class="field"><label for="pk-chem">Chemistry</label>
          <select id="pk-chem"><option>LiPo</option><option>LiHV</option><option>Li-ion</option><option>LiFePO4</option></select></div>
        <div class="field"><label for="pk-cells">Cells in series</label>
          <input type="number" id="pk-cells" min="1" max="400" step="1" value="3" style="width:5em"><span class="unit">S</span></div>
        <div class="field"><label for="pk-cap">Nominal capacity</label>
          <input type="number" id="pk-cap" min="0.01" max="1000" step="0.01" value="4" style="width:6em"><span class="unit">Ah</span></div>
        <div class="field"><label for="pk-battery">Battery model</label><select id="pk-battery" required></select></div>
        <div class="field"><label for="pk-notes">Notes (optional)</label><input id="pk-notes" maxlength="2000"></div>
        <button class="primary" type="submit" id="pk-submit">Add pack</button>
      </div>
    </form>
    <div class="card" style="margin-top:0.8rem"><h2>Packs</h2>
      <div class="table-wrap"><table id="pk-list"></table></div></div>`;
  const $ = (s) => el.querySelector(s);
  const batteries = new Map();
  try {
    api.items(await api.get("/api/batteries")).forEach((b) => batteries.set(String(b.id), b));
    $("#pk-battery").innerHTML = [...batteries.values()]
      .map((b) => `<option value="${esc(b.id)}">${esc(b.name)} (${esc(b.cells_series)}S, ${ah(b.capacity_ah, 1)})</option>`).join("");
  } catch (err) {
    showError(err, "loading battery models");
  }
  $("#pk-battery").addEventListener("change", () => {
    const b = batteries.get($("#pk-battery").value);
    if (b) {
      $("#pk-cells").value = b.cells_series;
      $("#pk-cap").value = b.capacity_ah;
    }
  });
  $("#pk-battery").dispatchEvent(new Event("change"));

  async function list() {
    try {
      const rows = api.items(await api.get("/api/packs?limit=200"));
      $("#pk-list").innerHTML = `<thead><tr><th>name</th><th>serial</th><th>chemistry</th><th class="r">cells</th>
        <th class="r">nominal</th><th>battery model</th><th class="r">flights</th><th class="r">capacity</th>
        <th class="r">resistance</th><th>health</th></tr></thead><tbody>${rows.map((p) => {
          const e = p.estimate;
          return `<tr data-pack="${esc(p.id)}"><td><a href="#/pack/${esc(p.id)}">${esc(p.name)}</a></td><td>${esc(p.serial || DASH)}</td>
            <td>${esc(p.chemistry)}</td><td class="r num">${esc(p.cells_series)}S</td><td class="r num">${ah(p.capacity_ah)}</td>
            <td>${esc(p.battery_name)}</td><td class="r num">${esc(p.n_flights)}</td>
            <td class="r num">${pm(e.capacity_ah, e.capacity_std_ah, (x) => ah(x))}${isNum(e.capacity_fraction) ? ` (${(100 * e.capacity_fraction).toFixed(0)} %)` : ""}</td>
            <td class="r num">${pm(e.resistance_ohm, e.resistance_std_ohm, (x) => mohm(x))}${isNum(e.resistance_ratio) ? ` (×${e.resistance_ratio.toFixed(2)})` : ""}</td>
            <td>${healthBadge(p.pack_health)}</td></tr>`;
        }).join("")}</tbody>`;
    } catch (err) {
      showError(err, "packs");
    }
  }
  list();

  $("#pk-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const body = {
      name: $("#pk-name").value,
      serial: $("#pk-serial").value,
      chemistry: $("#pk-chem").value,
      cells_series: Number($("#pk-cells").value),
      capacity_ah: Number($("#pk-cap").value),
      battery_id: Number($("#pk-battery").value),
      notes: $("#pk-notes").value,
    };
    $("#pk-submit").disabled = true;
    try {
      await api.post("/api/packs", { json: body });
      $("#pk-name").value = "";
      $("#pk-serial").value = "";
      await list();
    } catch (err) {
      showError(err, "adding the pack");
    } finally {
      $("#pk-submit").disabled = false;
    }
  });
  return () => {};
}

async function mountOne(el, packId) {
  el.innerHTML = `<p><a href="#/packs">← Packs</a></p><div id="pk-one" class="card">Loading…</div>`;
  let p;
  try {
    p = await api.get(`/api/packs/${encodeURIComponent(packId)}`);
  } catch (err) {
    el.querySelector("#pk-one").textContent = "";
    showError(err, `pack ${packId}`);
    return () => {};
  }
  const e = p.estimate;
  const th = p.pack_health;
  el.querySelector("#pk-one").innerHTML = `
    <h1 id="pk-title">${esc(p.name)} ${healthBadge(th)}</h1>
    <p class="muted">${esc(p.chemistry)} ${esc(p.cells_series)}S, nominal ${ah(p.capacity_ah)}, battery model ${esc(p.battery_name)}
      ${p.serial ? `, serial ${esc(p.serial)}` : ""}; ${esc(p.n_flights)} recorded flight(s)</p>
    <p>Capacity <b class="num" id="pk-cap-now">${pm(e.capacity_ah, e.capacity_std_ah, (x) => ah(x))}</b>
      ${isNum(e.capacity_fraction) ? `(${(100 * e.capacity_fraction).toFixed(0)} % of nominal)` : ""};
      resistance <b class="num" id="pk-res-now">${pm(e.resistance_ohm, e.resistance_std_ohm, (x) => mohm(x))}</b>
      ${isNum(e.resistance_ratio) ? `(×${e.resistance_ratio.toFixed(2)} the model's ${mohm(e.nominal_resistance_ohm)})` : ""}
      (± one sigma; the band drawn is ±${K} sigma).
      Health thresholds: capacity below ${(100 * th.min_capacity_fraction).toFixed(0)} % of nominal, resistance above
      ×${th.max_resistance_ratio} the model's.</p>
    ${th.flag ? `<p class="badge red" id="pk-reasons">${esc(th.reasons.join("; "))}</p>` : ""}
    <h2>Capacity across flights</h2><div id="pk-cap-chart" class="chart"></div>
    <h2>Resistance across flights</h2><div id="pk-res-chart" class="chart"></div>
    ${p.history.length ? "" : `<p class="muted" id="pk-empty">No recorded flight yet: connect a vehicle with this pack and fly.</p>`}`;
  const h = p.history;
  const cycles = h.map((r) => r.cycle);
  const after = (key) => h.map((r) => r.after.estimate[key]);
  const band = (v, s, sign) => v.map((x, i) => (isNum(x) && isNum(s[i]) ? x + sign * K * s[i] : null));
  const capV = after("capacity_ah");
  const capS = after("capacity_std_ah");
  const resV = after("resistance_ohm").map((x) => (isNum(x) ? x * 1000 : null));
  const resS = after("resistance_std_ohm").map((x) => (isNum(x) ? x * 1000 : null));
  const cycleFmt = (v) => (Number.isInteger(v) ? String(v) : "");
  const cap = new TimeChart(el.querySelector("#pk-cap-chart"), {
    xLabel: "cycle (flight)", xFormat: cycleFmt, yLabel: "capacity (Ah)", yFormat: (v) => `${v.toFixed(2)} Ah`,
    series: [
      { label: "estimate +1.96σ", stroke: "rgba(36,87,197,0.35)", width: 1 },
      { label: "estimate", stroke: "#2457c5" },
      { label: "estimate −1.96σ", stroke: "rgba(36,87,197,0.35)", width: 1 },
      { label: "this flight", stroke: "#666", width: 0, points: true },
      { label: "nominal", stroke: "#1a7f37", dash: [6, 4], width: 1 },
      { label: "threshold", stroke: "#c62828", dash: [2, 3], width: 1 },
    ],
    bands: [[1, 3]],
  });
  cap.set(cycles, [
    band(capV, capS, 1), capV, band(capV, capS, -1), h.map((r) => r.capacity_ah),
    h.map(() => p.capacity_ah), h.map(() => p.capacity_ah * th.min_capacity_fraction),
  ]);
  const r0 = e.nominal_resistance_ohm * 1000;
  const res = new TimeChart(el.querySelector("#pk-res-chart"), {
    xLabel: "cycle (flight)", xFormat: cycleFmt, yLabel: "resistance R_i (mΩ)", yFormat: (v) => `${v.toFixed(1)} mΩ`,
    series: [
      { label: "estimate +1.96σ", stroke: "rgba(36,87,197,0.35)", width: 1 },
      { label: "estimate", stroke: "#2457c5" },
      { label: "estimate −1.96σ", stroke: "rgba(36,87,197,0.35)", width: 1 },
      { label: "this flight", stroke: "#666", width: 0, points: true },
      { label: "model", stroke: "#1a7f37", dash: [6, 4], width: 1 },
      { label: "threshold", stroke: "#c62828", dash: [2, 3], width: 1 },
    ],
    bands: [[1, 3]],
  });
  res.set(cycles, [
    band(resV, resS, 1), resV, band(resV, resS, -1), h.map((r) => (isNum(r.resistance_ohm) ? r.resistance_ohm * 1000 : null)),
    h.map(() => r0), h.map(() => r0 * th.max_resistance_ratio),
  ]);
  return () => {};
}
