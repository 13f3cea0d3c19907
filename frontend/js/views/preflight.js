// Pre-flight: upload a mission (or pick one already uploaded), pick a vehicle and a start SoC
// (or a rested pack voltage), and read the go/no-go: verdict, margin with its band, the point
// of no return on the map, and energy and SoC at every waypoint (table and charts).
//
// API: GET /api/vehicles, GET /api/missions, POST /api/missions (multipart `file`),
// POST /api/missions/{id}/evaluations {"vehicle_id", "soc0" | "rested_voltage_v", "extra_hover_s", "wind_mps", "payload_kg",
// "pack_id"}; GET /api/packs.

import * as api from "../api.js";
import { showError } from "../errors.js";
import { DASH, esc, isNum, kJ, kJBand, metres, mmss, mmssBand, pct, watts } from "../format.js";
import { MissionMap, legendHtml } from "../map.js";
import { TimeChart, kJFormat, pctFormat, socRange } from "../charts.js";
import { classify, THRESHOLDS_TEXT } from "../verdict.js";
import { healthBadge } from "./packs.js";

export async function mount(el) {
  el.innerHTML = `
    <h1>Pre-flight check</h1>
    <form class="card" id="pf-form">
      <div class="form-row">
        <div class="field"><label for="pf-file">Mission file (.plan, .waypoints, native .json)</label>
          <input type="file" id="pf-file" name="file" accept=".plan,.waypoints,.txt,.json"></div>
        <div class="field"><label for="pf-mission">or an uploaded mission</label>
          <select id="pf-mission"><option value="">—</option></select></div>
        <div class="field"><label for="pf-vehicle">Vehicle</label><select id="pf-vehicle" required></select></div>
        <div class="field"><label for="pf-soc-mode">Start charge from</label>
          <select id="pf-soc-mode"><option value="soc">SoC</option><option value="voltage">rested pack voltage</option></select></div>
        <div class="field" id="pf-soc-field"><label for="pf-soc0">SoC at take-off</label>
          <input type="number" id="pf-soc0" min="1" max="100" step="0.1" value="100" style="width:6em"><span class="unit">%</span></div>
        <div class="field" id="pf-volt-field" hidden><label for="pf-volt">Rested voltage</label>
          <input type="number" id="pf-volt" min="0" step="0.01" style="width:7em"><span class="unit">V</span></div>
        <div class="field"><label for="pf-hover">Extra hover</label>
          <input type="number" id="pf-hover" min="0" step="1" value="0" style="width:6em"><span class="unit">s</span></div>
        <div class="field"><label for="pf-wind" title="checked against the winds the power model was trained in">Forecast wind (optional)</label>
          <input type="number" id="pf-wind" min="0" max="60" step="0.1" style="width:6em"><span class="unit">m/s</span></div>
        <div class="field"><label for="pf-payload" title="an input of a power model trained with the vehicle's mass; flagged outside the payloads it was trained on">Payload (optional)</label>
          <input type="number" id="pf-payload" min="0" max="1000" step="0.01" style="width:6em"><span class="unit">kg</span></div>
        <div class="field"><label for="pf-pack" title="the physical pack fitted: the check uses its estimated capacity and resistance (Packs page)">Pack (optional)</label>
          <select id="pf-pack"><option value="">nominal profile</option></select></div>
        <button class="primary" type="submit" id="pf-submit">Evaluate</button>
      </div>
    </form>
    <div id="pf-result"></div>
    <div class="card" style="margin-top:0.8rem"><h2>Stored evaluations</h2>
      <p class="muted small">Every go/no-go is stored as it was given, so what was predicted before a flight can be shown later.</p>
      <div class="table-wrap" style="max-height:260px"><table id="pf-history"></table></div></div>`;

  const $ = (sel) => el.querySelector(sel);
  const form = $("#pf-form");
  const vehicleNames = new Map();
  $("#pf-soc-mode").addEventListener("change", (ev) => {
    const byVoltage = ev.target.value === "voltage";
    $("#pf-soc-field").hidden = byVoltage;
    $("#pf-volt-field").hidden = !byVoltage;
  });

  try {
    const [vehicles, missions] = await Promise.all([api.get("/api/vehicles"), api.get("/api/missions").catch(() => [])]);
    api.items(vehicles).forEach((v) => vehicleNames.set(String(v.id), v.name));
    $("#pf-vehicle").innerHTML = api.items(vehicles)
      .map((v) => `<option value="${esc(v.id)}">${esc(v.name)}</option>`).join("");
    $("#pf-mission").innerHTML += api.items(missions)
      .map((m) => `<option value="${esc(m.id)}">#${esc(m.id)} ${esc(m.name ?? m.filename ?? "")}</option>`).join("");
  } catch (err) {
    showError(err, "loading vehicles");
  }
  try {
    $("#pf-pack").innerHTML += api.items(await api.get("/api/packs?limit=200"))
      .map((p) => `<option value="${esc(p.id)}">${esc(p.name)}${p.pack_health?.flag ? " (pack health!)" : ""}</option>`).join("");
  } catch (err) {
    showError(err, "loading packs");
  }

  async function history() {
    const table = $("#pf-history");
    try {
      // newest first, as summaries (the whole reports load when one is shown)
      const rows = api.items(await api.get("/api/evaluations?limit=50"));
      table.innerHTML = `<thead><tr><th class="r">#</th><th>when</th><th>mission</th><th>vehicle</th><th>verdict</th>
        <th class="r">t_m (mm:ss)</th><th class="r">Ê_R</th><th class="r">start SoC</th><th></th></tr></thead>
        <tbody>${rows.map((r) => `<tr><td class="r num">${esc(r.id)}</td><td class="num">${esc(new Date(r.created_at).toLocaleString())}</td>
          <td>${esc(r.mission ?? `#${r.mission_id}`)}</td><td>${esc(r.vehicle ?? vehicleNames.get(String(r.vehicle_id)) ?? `#${r.vehicle_id}`)}</td>
          <td><span class="badge ${r.feasible ? "go" : "red"}">${r.feasible ? "GO" : "NO-GO"}</span></td>
          <td class="r num">${mmss(r.flight_time_margin_s)}</td><td class="r num">${kJ(r.energy_required_j)}</td><td class="r num">${pct(r.soc0)}</td>
          <td><button type="button" data-show="${esc(r.id)}">Show</button></td></tr>`).join("")}</tbody>`;
      table.querySelectorAll("[data-show]").forEach((b) => b.addEventListener("click", async () => {
        try {
          renderReport($("#pf-result"), await api.get(`/api/evaluations/${encodeURIComponent(b.dataset.show)}`));
          $("#pf-result").scrollIntoView({ behavior: "smooth" });
        } catch (err) {
          showError(err, `evaluation #${b.dataset.show}`);
        }
      }));
    } catch (err) {
      showError(err, "stored evaluations");
    }
  }
  history();

  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const button = $("#pf-submit");
    button.disabled = true;
    button.textContent = "Evaluating…";
    try {
      const report = await evaluate({
        file: $("#pf-file").files[0],
        missionId: $("#pf-mission").value,
        vehicleId: $("#pf-vehicle").value,
        mode: $("#pf-soc-mode").value,
        socPct: parseFloat($("#pf-soc0").value),
        voltage: parseFloat($("#pf-volt").value),
        hoverS: parseFloat($("#pf-hover").value),
        wind: $("#pf-wind").value,
        payload: $("#pf-payload").value,
        packId: $("#pf-pack").value,
      });
      renderReport($("#pf-result"), report);
      history();
    } catch (err) {
      $("#pf-result").innerHTML = "";
      showError(err, "pre-flight evaluation");
    } finally {
      button.disabled = false;
      button.textContent = "Evaluate";
    }
  });
  return () => {};
}

async function evaluate({ file, missionId, vehicleId, mode, socPct, voltage, hoverS, wind, payload, packId }) {
  if (!vehicleId) throw new Error("pick a vehicle (none is defined: add one on the Profiles page)");
  let id = missionId;
  if (file) {
    const form = new FormData();
    form.append("file", file, file.name);
    const mission = await api.post("/api/missions", { form });
    id = mission.id;
  }
  if (!id) throw new Error("choose a mission file to upload, or an uploaded mission");
  const body = { vehicle_id: Number.isNaN(Number(vehicleId)) ? vehicleId : Number(vehicleId) };
  // Sent as typed; the server validates (an empty field goes as null and is refused there).
  if (mode === "voltage") body.rested_voltage_v = Number.isFinite(voltage) ? voltage : null;
  else body.soc0 = Number.isFinite(socPct) ? socPct / 100 : null;
  if (Number.isFinite(hoverS) && hoverS !== 0) body.extra_hover_s = hoverS;
  // a number field's value is "" (empty, or not a number: "not given") or a valid number,
  // which is sent whatever its range; the server refuses one outside 0-60 m/s
  if (wind !== "") body.wind_mps = Number(wind);
  if (payload !== undefined && payload !== "") body.payload_kg = Number(payload);
  if (packId) body.pack_id = Number(packId);
  return api.post(`/api/missions/${encodeURIComponent(id)}/evaluations`, { json: body });
}

/** Points for the map: home, then the end of every leg (index k+1 is leg k's end). */
export function mapPoints(report) {
  const legs = Array.isArray(report.legs) ? report.legs : [];
  const home = report.home ?? legs[0]?.from;
  const pts = [];
  if (home) pts.push({ lat: home.lat_deg, lon: home.lon_deg, label: "home" });
  legs.forEach((lg) => {
    pts.push({ lat: lg.to.lat_deg, lon: lg.to.lon_deg, label: `leg ${lg.leg} (item ${lg.item_index}, ${lg.kind})`, canReturn: lg.can_return });
  });
  const pnrLeg = report.point_of_no_return_leg;
  return { pts, pnr: isNum(pnrLeg) ? pnrLeg + 1 : null };
}

export function renderReport(out, r) {
  const v = classify(r);
  const wps = Array.isArray(r.waypoints) ? r.waypoints : [];
  // Where the pack runs out: the first waypoint the model reaches below 0 % (a charge the
  // pack does not have; shown as "empty", never as a negative percentage).
  const emptyAt = wps.find((w) => isNum(w.soc) && w.soc < 0) ?? null;
  const pnrLeg = r.point_of_no_return_leg;
  const pnrText = r.point_of_no_return_index === null || r.point_of_no_return_index === undefined
    ? "none (no waypoint allows a return)"
    : `item ${r.point_of_no_return_index}${isNum(pnrLeg) ? `, leg ${pnrLeg}` : ""}`;
  out.innerHTML = `
    <div class="banner ${v.level}" id="pf-banner" data-level="${v.level}">
      <div class="word" id="pf-verdict">${r.feasible ? "GO" : "NO-GO"}${v.level === "amber" ? " (caution)" : ""}</div>
      <div class="why">${esc(r.reason ?? "")}</div>
      <div class="why small">${v.level === "amber" ? esc(v.reasons.join("; ")) + " · " : ""}<span class="muted">Colours: ${esc(THRESHOLDS_TEXT)}</span></div>
    </div>
    <div class="figures" style="margin:0.7rem 0">
      ${fig("Flight-time margin t_m", mmss(r.flight_time_margin_s), `band ${mmssBand(r.flight_time_margin_band_s)}`, "pf-margin")}
      ${fig("Energy required Ê_R", kJ(r.energy_required_j), `band ${kJBand(r.energy_required_band_j)}`)}
      ${fig("Battery energy E_T", kJ(r.energy_total_j), `start SoC ${pct(r.soc0)}${r.soc0_source ? ` (${esc(r.soc0_source)})` : ""}`)}
      ${fig("SoC at the end / SoC_min", socText(r.soc_final), `SoC_min ${pct(r.soc_min)}${emptyAt ? ` · empty before item ${emptyAt.item_index} (leg ${emptyAt.leg})` : ""}`, "pf-soc-end")}
      ${fig("Mission time", mmss(r.mission_time_s), `${metres(r.distance_m)} flown`)}
      ${fig("Mean power P_m", watts(r.mean_power_w), `hover ${watts(r.hover_power_w)}`)}
      ${fig("Extra hover time", r.feasible ? mmss(r.extra_hover_time_s) : DASH, r.feasible ? `on the battery circuit ${mmss(r.extra_hover_time_direct_s)}` : "the mission does not fit")}
      ${fig("Point of no return", esc(pnrText), "")}
      ${r.payload_kg == null ? "" : fig("Payload", `${Number(r.payload_kg).toFixed(2)} kg`, Array.isArray(r.training_payloads_kg) ? `trained on ${r.training_payloads_kg.map((x) => Number(x).toFixed(2)).join(", ")} kg` : "the power model takes no payload", "pf-payload-fig")}
      ${r.pack ? fig("Pack", `${esc(r.pack.name)} ${healthBadge(r.pack_health)}`, `capacity ${isNum(r.pack.estimate.capacity_ah) ? `${r.pack.estimate.capacity_ah.toFixed(2)} ± ${r.pack.estimate.capacity_std_ah.toFixed(2)} Ah` : "nominal (not yet estimated)"}, resistance ${isNum(r.pack.estimate.resistance_ratio) ? `×${r.pack.estimate.resistance_ratio.toFixed(2)}` : "nominal"} the model's`, "pf-pack-fig") : ""}
      ${r.wind_mps == null ? "" : fig("Forecast wind", `${Number(r.wind_mps).toFixed(1)} m/s`, Array.isArray(r.training_wind_mps) ? `trained in ${r.training_wind_mps.map((x) => Number(x).toFixed(1)).join("–")} m/s` : "training winds unknown", "pf-wind-fig")}
    </div>
    ${Array.isArray(r.warnings) && r.warnings.length ? `<div class="card" style="margin-bottom:0.7rem"><b>Warnings</b><ul>${r.warnings.map((w) => `<li>${esc(w)}</li>`).join("")}</ul></div>` : ""}
    <div class="split">
      <div class="card"><h2>Mission ${esc(r.mission ?? "")}${r.vehicle ? ` on ${esc(r.vehicle)}` : ""}</h2>
        <div class="map" id="pf-map"></div>${legendHtml()}
        <div class="chart"><div class="title">Altitude above home (m) along the distance flown</div><div id="pf-alt-chart"></div></div></div>
      <div class="grid">
        <div class="card chart"><div class="title">SoC along the flight (%)</div><div id="pf-soc-chart"></div></div>
        <div class="card chart"><div class="title">Energy used and energy to return home (kJ)</div><div id="pf-energy-chart"></div></div>
      </div>
    </div>
    <div class="card" style="margin-top:0.8rem"><h2>Per waypoint</h2>
      <div class="table-wrap"><table id="pf-table">
        <thead><tr><th class="r">leg</th><th class="r">item</th><th>kind</th><th class="r">arrival (mm:ss)</th>
        <th class="r">distance</th><th class="r">energy used</th><th class="r">SoC</th><th class="r">energy to return</th>
        <th class="r">time to return (mm:ss)</th><th>can return?</th></tr></thead>
        <tbody>${wps.map((w) => `<tr class="${w.leg === pnrLeg ? "pnr" : ""} ${w.can_return === false ? "noreturn" : ""}">
          <td class="r num">${w.leg}</td><td class="r num">${w.item_index}</td><td>${esc(w.kind)}${w.leg === pnrLeg ? " · point of no return" : ""}</td>
          <td class="r num">${mmss(w.time_s)}</td><td class="r num">${metres(w.distance_m)}</td><td class="r num">${kJ(w.energy_j)}</td>
          <td class="r num">${socText(w.soc)}</td><td class="r num">${kJ(w.return_energy_j)}</td><td class="r num">${mmss(w.return_time_s)}</td>
          <td>${w.can_return ? "yes" : "NO"}</td></tr>`).join("")}</tbody>
      </table></div></div>`;

  const map = new MissionMap(out.querySelector("#pf-map"));
  const { pts, pnr } = mapPoints(r);
  map.ready.then(() => map.setMission(pts, pnr));

  const profile = altitudeProfile(r);
  const alt = new TimeChart(out.querySelector("#pf-alt-chart"), {
    xLabel: "distance flown", xFormat: metres, yLabel: "altitude (m)", yFormat: (v) => `${Math.round(v)} m`, height: 150,
    series: [{ label: "planned altitude", stroke: "#1e8a4c", points: true }],
  });
  alt.set(profile.distances, [profile.altitudes]);

  const xs = [0, ...wps.map((w) => w.time_s)];
  const soc = new TimeChart(out.querySelector("#pf-soc-chart"), {
    yLabel: "SoC (%)", yFormat: pctFormat, height: 190, yRange: socRange,
    series: [
      { label: "SoC", stroke: "#2457c5", points: true },
      { label: "SoC_min", stroke: "#c0262d", dash: [6, 4] },
    ],
  });
  soc.set(xs, [[r.soc0, ...wps.map((w) => clip0(w.soc))], xs.map(() => r.soc_min)]);
  const energy = new TimeChart(out.querySelector("#pf-energy-chart"), {
    yLabel: "energy (kJ)", yFormat: kJFormat, height: 190,
    series: [
      { label: "used", stroke: "#2457c5", points: true },
      { label: "to return home", stroke: "#b86e00", points: true },
    ],
  });
  energy.set(xs, [
    [0, ...wps.map((w) => w.energy_j)],
    [0, ...wps.map((w) => w.return_energy_j)],
  ]);
}

function fig(k, v, b, id) {
  return `<div class="figure"${id ? ` id="${id}"` : ""}><div class="k">${k}</div><div class="v">${v}</div><div class="b">${b}</div></div>`;
}

/** A state of charge as a percentage; below 0 the pack is empty (no negative charge). */
function socText(soc) {
  return isNum(soc) && soc < 0 ? "empty (0 %)" : pct(soc);
}

function clip0(x) {
  return isNum(x) ? Math.max(0, x) : x;
}

/** The planned altitude above home at each leg's end, against the distance flown (m). */
export function altitudeProfile(report) {
  const legs = Array.isArray(report.legs) ? report.legs : [];
  const wps = Array.isArray(report.waypoints) ? report.waypoints : [];
  const distanceOf = new Map(wps.map((w) => [w.leg, w.distance_m]));
  const distances = [0];
  const altitudes = [0];
  for (const lg of legs) {
    const d = distanceOf.get(lg.leg);
    if (!isNum(d) || !isNum(lg.to?.alt_m)) continue;
    distances.push(d);
    altitudes.push(lg.to.alt_m);
  }
  return { distances, altitudes };
}
