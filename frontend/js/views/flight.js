// A flight report (#/flight/ID): the pre-flight prediction it flew (E_R, time, t_m with
// their bands), the live estimates over the flight, and what was flown (energy from V·I,
// flight time, the margin left at landing from the pack's state), one against the other.
// From GET /api/flights/{id}/report (app/services/flights.py).

import * as api from "../api.js";
import { showError } from "../errors.js";
import { DASH, esc, isNum, kJ, kJBand, mmss, mmssBand, pct, watts } from "../format.js";
import { TimeChart, kJFormat } from "../charts.js";

const FIGURES = {
  energy: { title: "Energy", fmt: kJ, band: kJBand, unit: "j" },
  time: { title: "Flight time", fmt: mmss, band: mmssBand, unit: "s" },
  margin: { title: "Flight-time margin t_m (left at landing)", fmt: mmss, band: mmssBand, unit: "s" },
};

/** A signed difference in the figure's own unit: "+1.20 kJ", "-00:15". */
function signed(fmt, v) {
  if (!isNum(v)) return DASH;
  return `${v > 0 ? "+" : v < 0 ? "-" : ""}${fmt(Math.abs(v))}`;
}

export function comparisonRows(comparison) {
  return Object.entries(FIGURES)
    .filter(([key]) => comparison?.[key])
    .map(([key, f]) => {
      const c = comparison[key];
      const u = f.unit;
      const inside = c.inside_band === null ? DASH : c.inside_band ? "yes" : "no";
      return `<tr data-figure="${key}"><td>${f.title}</td>
        <td class="r" data-role="predicted">${f.fmt(c[`predicted_${u}`])}</td>
        <td class="r" data-role="band">${f.band(c[`band_${u}`])}</td>
        <td class="r" data-role="flown">${f.fmt(c[`flown_${u}`])}</td>
        <td class="r" data-role="error">${signed(f.fmt, c[`error_${u}`])} (${isNum(c.error_pct) ? `${c.error_pct > 0 ? "+" : ""}${c.error_pct.toFixed(1)} %` : DASH})</td>
        <td data-role="inside">${inside}</td><td data-role="side" class="side-${esc(c.side)}">${esc(c.side)}</td></tr>`;
    })
    .join("");
}

export async function mount(el, [rawId]) {
  const id = decodeURIComponent(rawId);
  let r;
  try {
    r = await api.get(`/api/flights/${encodeURIComponent(id)}/report`);
  } catch (err) {
    showError(err, `flight ${id}`);
    el.innerHTML = `<div class="card">No report for flight ${esc(id)}. <a href="#/fleet">Fleet</a></div>`;
    return null;
  }
  const fl = r.flight;
  const ev = r.evaluation;
  const pred = r.predicted;
  const flown = r.flown;
  const vehicleName = r.vehicle ?? fl.vehicle_name;
  const started = fl.started_at ? new Date(fl.started_at).toLocaleString() : DASH;
  const f = (k, val, b = "", role = "") => `<div class="figure"${role ? ` data-role="${role}"` : ""}><div class="k">${k}</div><div class="v">${val}</div><div class="b">${b}</div></div>`;
  el.innerHTML = `
    <h1 id="fr-title">Flight ${esc(fl.id)} of ${esc(vehicleName)}</h1>
    <p class="muted small" id="fr-sub">${esc(started)} · ${esc(fl.state)} · from ${esc(fl.source)} ·
      <a href="#/vehicle/${esc(fl.vehicle_id ?? "")}">vehicle page</a> ·
      <button type="button" class="small" id="fr-csv">Download record CSV</button></p>
    <div class="card" id="fr-predicted">
      <div class="title">Pre-flight prediction${ev ? `: ${esc(ev.mission ?? `mission ${ev.mission_id}`)}, evaluated ${esc(new Date(ev.created_at).toLocaleString())} (${esc(ev.matched)})` : ""}</div>
      ${pred ? `<div class="figures">
        ${f("Verdict before take-off", esc(pred.verdict ?? DASH), `start SoC ${pct(pred.soc0)}`, "verdict")}
        ${f("Energy required E_R", kJ(pred.energy_required_j), `band ${kJBand(pred.energy_required_band_j)}`, "pred-energy")}
        ${f("Mission time", mmss(pred.mission_time_s), `band ${mmssBand(pred.mission_time_band_s)}`, "pred-time")}
        ${f("Flight-time margin t_m", mmss(pred.flight_time_margin_s), `band ${mmssBand(pred.flight_time_margin_band_s)}`, "pred-margin")}
      </div>` : `<p class="muted">No pre-flight evaluation is tied to this flight.</p>`}
    </div>
    <div class="card" id="fr-flown" style="margin-top:0.7rem">
      <div class="title">What was flown</div>
      ${flown ? `<div class="figures">
        ${f("Energy (V·I)", kJ(flown.energy_j), `mean ${watts(flown.mean_power_w)}`, "flown-energy")}
        ${f("Flight time", mmss(flown.flight_time_s), "take-off to touchdown", "flown-time")}
        ${f("SoC at landing", pct(flown.soc_landing), `from ${pct(flown.soc0)} (coulomb counting)`, "flown-soc")}
        ${f("Margin left at landing", mmss(flown.margin_left_s), `hover at ${watts(flown.hover_power_w)} to the limit`, "flown-margin")}
      </div>` : `<p class="muted">No airborne stretch with battery samples.</p>`}
    </div>
    <div class="card" style="margin-top:0.7rem">
      <div class="title">Predicted against flown (error = predicted − flown; optimistic: said more than there was)</div>
      ${r.comparison ? `<div class="table-wrap"><table id="fr-compare"><thead><tr><th>figure</th><th class="r">predicted</th>
        <th class="r">band (pessimistic, optimistic)</th><th class="r">flown</th><th class="r">error</th><th>truth inside the band?</th><th>errs on the side</th></tr></thead>
        <tbody>${comparisonRows(r.comparison)}</tbody></table></div>` : `<p class="muted">Nothing to compare.</p>`}
      ${(r.notes ?? []).map((n) => `<p class="muted small">${esc(n)}</p>`).join("")}
    </div>
    <div class="grid" style="margin-top:0.7rem">
      <div class="card chart"><div class="title">t_m over the flight (mm:ss): live with its band, pre-flight with its band, left at landing</div><div id="fr-tm"></div></div>
      <div class="card chart"><div class="title">Energy (kJ): used so far (V·I), used + live Ê_R still needed, pre-flight E_R with its band</div><div id="fr-energy"></div></div>
    </div>`;
  const $ = (s) => el.querySelector(s);

  $("#fr-csv").addEventListener("click", async () => {
    // through fetch (the token goes in a header, which a plain link cannot carry)
    const headers = api.getToken() ? { Authorization: `Bearer ${api.getToken()}` } : {};
    try {
      const res = await fetch(`/api/flights/${encodeURIComponent(id)}/record.csv`, { headers });
      if (!res.ok) throw new api.ApiError({ method: "GET", path: `/api/flights/${id}/record.csv`, status: res.status, statusText: res.statusText, body: await res.json().catch(() => null) });
      const url = URL.createObjectURL(await res.blob());
      const a = Object.assign(document.createElement("a"), { href: url, download: `flight-${id}.csv` });
      a.click();
      setTimeout(() => URL.revokeObjectURL(url), 1000);
    } catch (err) {
      showError(err, `flight ${id} record`);
    }
  });

  const live = (r.live ?? []).filter((m) => isNum(m.time_s));
  const land = flown && isNum(flown.landing_time_s) ? flown.landing_time_s : null;
  const tm = new TimeChart($("#fr-tm"), {
    yLabel: "t_m (mm:ss)", yFormat: mmss, height: 220,
    series: [
      { label: "live t_m", stroke: "#2457c5" },
      { label: "live optimistic", stroke: "rgba(36,87,197,0.35)", width: 1 },
      { label: "live pessimistic", stroke: "rgba(36,87,197,0.35)", width: 1 },
      { label: "pre-flight t_m", stroke: "#b86e00", dash: [6, 4] },
      { label: "pre-flight band", stroke: "rgba(184,110,0,0.45)", dash: [2, 4], width: 1 },
      { label: "pre-flight band", stroke: "rgba(184,110,0,0.45)", dash: [2, 4], width: 1 },
      { label: "left at landing", stroke: "#c0262d", points: true, width: 0 },
    ],
    bands: [[2, 3]],
  });
  const xs = live.map((m) => m.time_s);
  if (land !== null && !xs.includes(land)) xs.push(land);
  xs.sort((a, b) => a - b);
  const at = new Map(live.map((m) => [m.time_s, m]));
  const pb = pred?.flight_time_margin_band_s ?? [null, null];
  tm.set(xs, [
    xs.map((x) => at.get(x)?.flight_time_margin_s ?? null),
    xs.map((x) => at.get(x)?.flight_time_margin_band_s?.[1] ?? null),
    xs.map((x) => at.get(x)?.flight_time_margin_band_s?.[0] ?? null),
    xs.map(() => pred?.flight_time_margin_s ?? null),
    xs.map(() => pb[0]),
    xs.map(() => pb[1]),
    xs.map((x) => (x === land ? flown.margin_left_s : null)),
  ]);

  const used = r.energy_used ?? { time_s: [], energy_j: [] };
  const usedAt = (t) => interp(used.time_s, used.energy_j, t);
  const en = new TimeChart($("#fr-energy"), {
    yLabel: "energy (kJ)", yFormat: kJFormat, height: 220,
    series: [
      { label: "used (V·I)", stroke: "#d2337d", width: 1.5, spanGaps: true },
      { label: "used + live Ê_R", stroke: "#2457c5", spanGaps: true },
      { label: "pre-flight E_R", stroke: "#b86e00", dash: [6, 4] },
      { label: "pre-flight band", stroke: "rgba(184,110,0,0.45)", dash: [2, 4], width: 1 },
      { label: "pre-flight band", stroke: "rgba(184,110,0,0.45)", dash: [2, 4], width: 1 },
    ],
  });
  const ex = [...new Set([...used.time_s, ...xs])].sort((a, b) => a - b);
  const eb = pred?.energy_required_band_j ?? [null, null];
  const takeoff = flown?.takeoff_time_s ?? null;
  const usedOff = takeoff === null ? 0 : usedAt(takeoff) ?? 0; // E_R counts from take-off
  en.set(ex, [
    ex.map((x) => usedAt(x)),
    ex.map((x) => {
      const m = at.get(x);
      const u = usedAt(x);
      // airborne estimates of the mission (before its download there is nothing ahead)
      const known = m && m.phase !== "pre-flight" && m.mission_items > 0;
      return known && isNum(m.energy_required_j) && isNum(u) ? u + m.energy_required_j : null;
    }),
    ex.map(() => (isNum(pred?.energy_required_j) ? usedOff + pred.energy_required_j : null)),
    ex.map(() => (isNum(eb[0]) ? usedOff + eb[0] : null)),
    ex.map(() => (isNum(eb[1]) ? usedOff + eb[1] : null)),
  ]);
  el.dataset.flightId = String(fl.id);
  return null;
}

/** Linear interpolation of (xs, ys) at x; null outside. */
function interp(xs, ys, x) {
  if (!xs.length || x < xs[0] || x > xs[xs.length - 1]) return null;
  let lo = 0;
  let hi = xs.length - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] <= x) lo = mid;
    else hi = mid;
  }
  if (xs[hi] === xs[lo]) return ys[lo];
  return ys[lo] + ((ys[hi] - ys[lo]) * (x - xs[lo])) / (xs[hi] - xs[lo]);
}
