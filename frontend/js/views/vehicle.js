// One vehicle in flight: go/no-go banner, key figures, the map (mission, flown track,
// position, point of no return) and three live charts: SoC with SoC_min and SoC_s; t_m with
// its band; measured against predicted power. Fed by /ws/vehicles/{id} (the estimate objects
// of app/vehicles/estimate.py), seeded from GET /api/vehicles/{id}/live.

import * as api from "../api.js";
import { showError } from "../errors.js";
import { healthBadge } from "./packs.js";
import { DASH, ago, esc, isNum, kJ, kJBand, mmss, mmssBand, pct, watts } from "../format.js";
import { MissionMap, legendHtml } from "../map.js";
import { TimeChart, pctFormat, socRange, wattFormat } from "../charts.js";
import { classify, PHASE_TEXT, THRESHOLDS_TEXT } from "../verdict.js";
import { LiveSocket } from "../ws.js";
import { mapPoints } from "./preflight.js";
import { mountCalibration } from "./calibration.js";

const STALE_AFTER_S = 3;
const REFILL_AFTER_MS = 6000;

export async function mount(el, [rawId]) {
  const id = decodeURIComponent(rawId);
  const vehicle = await api.get(`/api/vehicles/${encodeURIComponent(id)}`).catch((err) => {
    showError(err, `vehicle ${id}`);
    return { id, name: `vehicle ${id}` };
  });
  el.innerHTML = `
    <div class="form-row" style="justify-content:space-between;margin-bottom:0.6rem">
      <h1 style="margin:0">${esc(vehicle.name)} <span class="muted small">#${esc(vehicle.id)}</span></h1>
      <form class="form-row" id="vh-connect">
        <div class="field"><label for="vh-url">MAVLink URL</label>
          <input id="vh-url" size="28" placeholder="udpin://127.0.0.1:14550" value="${esc(vehicle.mavlink_url ?? "")}"></div>
        <div class="field"><label for="vh-pack" title="the physical pack fitted for this flight (Packs page)">Pack</label>
          <select id="vh-pack"><option value="">nominal profile</option></select></div>
        <button type="submit" class="primary">Connect</button>
        <button type="button" id="vh-disconnect">Disconnect</button>
      </form>
    </div>
    <div class="banner none" id="vh-banner"><div class="word">NO DATA</div><div class="why">waiting for the first estimate</div><div class="why small muted"></div></div>
    <div class="figures" id="vh-figures" style="margin:0.7rem 0"></div>
    <div class="split">
      <div class="card"><div class="map" id="vh-map"></div>${legendHtml({ live: true })}
        <div class="small muted" id="vh-map-note"></div>
        <div class="chart"><div class="title">Altitude above home (m), as flown</div><div id="vh-alt"></div></div></div>
      <div class="grid">
        <div class="card chart"><div class="title">SoC (%): EKF, coulomb counting, SoC_min, SoC_s</div><div id="vh-soc"></div></div>
        <div class="card chart"><div class="title">Flight-time margin t_m with its band (mm:ss)</div><div id="vh-tm"></div></div>
      </div>
    </div>
    <div class="card chart" style="margin-top:0.8rem"><div class="title">Power (W): measured, predicted (subsystem 1, Eq. 13), mean ahead P_m</div><div id="vh-power"></div></div>
    <p class="muted small">Banner colours: ${esc(THRESHOLDS_TEXT)}. No estimate for ${STALE_AFTER_S} s counts as a stale link.</p>
    <div id="vh-calibration" style="margin-top:0.8rem"></div>`;
  const $ = (s) => el.querySelector(s);
  mountCalibration($("#vh-calibration"), id);

  const map = new MissionMap($("#vh-map"));
  const socChart = new TimeChart($("#vh-soc"), {
    yLabel: "SoC (%)", yFormat: pctFormat, height: 180, yRange: socRange,
    series: [
      { label: "SoC EKF", stroke: "#2457c5" },
      { label: "SoC CC", stroke: "#7a8aa8", dash: [2, 3], width: 1.5 },
      { label: "SoC_min", stroke: "#c0262d", dash: [6, 4] },
      { label: "SoC_s", stroke: "#b86e00", dash: [2, 4] },
    ],
  });
  const tmChart = new TimeChart($("#vh-tm"), {
    yLabel: "t_m (mm:ss)", yFormat: mmss, height: 180,
    series: [
      { label: "t_m", stroke: "#2457c5" },
      { label: "optimistic", stroke: "rgba(36,87,197,0.35)", width: 1 },
      { label: "pessimistic", stroke: "rgba(36,87,197,0.35)", width: 1 },
    ],
    bands: [[2, 3]],
  });
  const altChart = new TimeChart($("#vh-alt"), {
    yLabel: "altitude (m)", yFormat: (v) => `${Math.round(v)} m`, height: 140,
    series: [{ label: "altitude", stroke: "#1e8a4c" }],
  });
  const powerChart = new TimeChart($("#vh-power"), {
    yLabel: "power (W)", yFormat: wattFormat, height: 200,
    series: [
      { label: "measured", stroke: "#d2337d", width: 1.5 },
      { label: "predicted (Eq. 13)", stroke: "#2457c5" },
      { label: "mean ahead P_m", stroke: "#1e8a4c", dash: [6, 4] },
    ],
  });

  let last = null;
  let lastAt = null;
  let lastSampleSeen = null;
  const received = []; // live estimates of this flight, to join to the recorded history
  const refilled = new Set();
  const timers = [];
  let missionKey = null;

  /**
   * The flight being monitored (GET /api/flights/{id}): the mission the server downloaded
   * from the vehicle, and the track and estimates recorded so far, so a page opened
   * mid-flight shows the whole flight, not only what arrives after it opened.
   */
  async function loadFlight(flightId) {
    const note = $("#vh-map-note");
    let flight = null;
    if (isNum(flightId)) {
      try {
        flight = await api.get(`/api/flights/${encodeURIComponent(flightId)}?max_points=2000`);
      } catch (err) {
        showError(err, `flight ${flightId}`);
      }
    }
    if (flight) {
      const track = (flight.samples ?? []).filter((r) => isNum(r.lat_deg) && isNum(r.lon_deg)).map((r) => [r.lat_deg, r.lon_deg]);
      map.setTrack(track);
      const flown = (flight.samples ?? []).filter((r) => isNum(r.time_s) && isNum(r.alt_m));
      const liveAlt = received.filter((x) => isNum(x.position?.alt_m) && x.time_s > (flown.length ? flown[flown.length - 1].time_s : -Infinity));
      altChart.set([...flown.map((r) => r.time_s), ...liveAlt.map((x) => x.time_s)], [[...flown.map((r) => r.alt_m), ...liveAlt.map((x) => x.position.alt_m)]]);
      const recorded = (flight.estimates ?? []).filter((x) => isNum(x.time_s));
      // The recorder writes in batches, so the history stops a little before the live frames
      // this page already has: keep those, and break the lines where neither has data.
      const lastT = recorded.length ? recorded[recorded.length - 1].time_s : -Infinity;
      const newer = received.filter((x) => x.time_s > lastT);
      const ests = [...recorded];
      if (recorded.length && newer.length && newer[0].time_s - lastT > 2) {
        ests.push({ time_s: (lastT + newer[0].time_s) / 2 });
        // the next batch will be on disk in a few seconds: fetch once more to close the gap
        if (!refilled.has(flightId)) {
          refilled.add(flightId);
          timers.push(setTimeout(() => loadFlight(flightId), REFILL_AFTER_MS));
        }
      }
      ests.push(...newer);
      if (ests.length) {
        const xs = ests.map((x) => x.time_s);
        const col = (f) => ests.map(f);
        socChart.set(xs, [col((x) => x.soc_ekf), col((x) => x.soc_cc), col((x) => x.soc_min), col((x) => x.soc_s)]);
        tmChart.set(xs, [col((x) => x.flight_time_margin_s), col((x) => x.flight_time_margin_band_s?.[1]), col((x) => x.flight_time_margin_band_s?.[0])]);
        powerChart.set(xs, [col((x) => x.power_w), col((x) => x.power_now_w), col((x) => x.mean_power_ahead_w)]);
      }
    }
    await map.ready;
    // First choice: the server's report on the mission it downloaded from the vehicle (legs
    // and point of no return, evaluated at the flight's initial SoC).
    let refused = "";
    try {
      const m = await api.get(`/api/vehicles/${encodeURIComponent(id)}/mission`);
      if (m && Array.isArray(m.legs)) {
        const { pts, pnr } = mapPoints(m);
        map.setMission(pts, pnr);
        note.textContent = `Mission as downloaded from the vehicle, with the server's point of no return for it at the flight's start SoC ${pct(m.soc0)}.`;
        note.dataset.source = "vehicle";
        delete note.dataset.evaluationId;
        return;
      }
    } catch (err) {
      // 404: nothing downloaded yet. Anything else: say so, and fall back to the other sources.
      if (!(err instanceof api.ApiError && err.status === 404)) {
        refused = ` (GET /api/vehicles/${id}/mission failed: ${err.body?.detail ?? err.message})`;
      }
    }
    // Otherwise the point of no return comes from a pre-flight evaluation of this very
    // mission on this vehicle: the live estimate does not carry one.
    let evals = [];
    try {
      // whole reports (the route and its point of no return), the latest 200 of this vehicle
      evals = api.items(await api.get(`/api/vehicles/${encodeURIComponent(id)}/evaluations?limit=200&view=full`));
    } catch (err) {
      showError(err, "pre-flight evaluations");
    }
    evals.sort((a, b) => b.id - a.id);
    const flown = flight?.mission;
    if (flown && Array.isArray(flown.items)) {
      const match = evals.find((ev) => sameRoute(ev.mission_native, flown));
      if (match) {
        const { pts, pnr } = mapPoints(match);
        map.setMission(pts, pnr);
        note.textContent = `Mission as downloaded from the vehicle; point of no return from pre-flight evaluation #${match.id} of the same mission (${match.feasible ? "GO" : "NO-GO"} before take-off).${refused}`;
        note.dataset.source = "evaluation";
        note.dataset.evaluationId = String(match.id);
      } else {
        map.setMission(routePoints(flown), null);
        note.textContent = `Mission as downloaded from the vehicle. No point of no return: this vehicle has no pre-flight evaluation of this mission (run one on the Pre-flight page).${refused}`;
        note.dataset.source = "flight";
        delete note.dataset.evaluationId;
      }
      return;
    }
    const latest = evals[0];
    if (latest && Array.isArray(latest.legs)) {
      const { pts, pnr } = mapPoints(latest);
      map.setMission(pts, pnr);
      note.textContent = `No mission downloaded from the vehicle yet: showing the latest pre-flight evaluation #${latest.id} (${latest.mission ?? `mission #${latest.mission_id}`}), which may not be what the vehicle flies.${refused}`;
      note.dataset.source = "latest-evaluation";
      note.dataset.evaluationId = String(latest.id);
      return;
    }
    note.textContent = "No mission to draw yet (none downloaded from the vehicle, no pre-flight evaluation): track and position only.";
  }

  function onEstimate(e) {
    if (!e || (e.type && e.type !== "estimate")) return;
    if (String(e.vehicle_id ?? id) !== String(id)) return;
    last = e;
    lastAt = performance.now();
    const key = `${e.flight_id}:${e.mission_items}`;
    if (key !== missionKey) {
      // a new flight, or the vehicle's mission arrived or changed: reload what the server recorded
      if (missionKey !== null && !missionKey.startsWith(`${e.flight_id}:`)) received.length = 0; // a new flight
      missionKey = key;
      loadFlight(e.flight_id);
    }
    const p = e.position ?? {};
    if (isNum(p.lat_deg) && isNum(p.lon_deg)) {
      map.setPosition(p.lat_deg, p.lon_deg, vehicle.name);
      if (e.sample_index !== lastSampleSeen) map.addTrackPoint(p.lat_deg, p.lon_deg);
    }
    lastSampleSeen = e.sample_index;
    if (isNum(e.time_s)) {
      if (received.length && e.time_s < received[received.length - 1].time_s) received.length = 0;
      received.push(e);
      if (received.length > 20000) received.shift();
      const band = e.flight_time_margin_band_s ?? [null, null];
      socChart.push(e.time_s, [e.soc_ekf, e.soc_cc, e.soc_min, e.soc_s]);
      tmChart.push(e.time_s, [e.flight_time_margin_s, band[1], band[0]]);
      powerChart.push(e.time_s, [e.power_w, e.power_now_w, e.mean_power_ahead_w]);
      if (isNum(p.alt_m)) altChart.push(e.time_s, [p.alt_m]);
    }
    render();
  }

  function render() {
    const ageS = lastAt === null ? null : (performance.now() - lastAt) / 1000;
    let e = last;
    if (e && ageS > STALE_AFTER_S && e.link === "live") e = { ...e, link: "stale" };
    const v = classify(e, { live: true });
    const banner = $("#vh-banner");
    banner.className = `banner ${v.level}`;
    banner.dataset.level = v.level;
    banner.dataset.timeS = e && isNum(e.time_s) ? String(e.time_s) : "";
    banner.dataset.seq = e && isNum(e.seq) ? String(e.seq) : "";
    banner.innerHTML = `<div class="word">${v.word}</div><div class="why">${esc(v.reasons.join("; "))}</div>
      <div class="why small">${e ? `server verdict ${esc(e.verdict ?? DASH)} · link <b>${esc(e.link ?? DASH)}</b>${isNum(e.heartbeat_age_s) ? ` (heartbeat ${e.heartbeat_age_s.toFixed(1)} s ago)` : ""} · updated ${ageS === null ? "never" : ago(ageS)}` : "no estimate yet"}</div>`;
    if (!e) return;
    const f = (k, val, b = "", role = "") => `<div class="figure"${role ? ` data-role="${role}"` : ""}><div class="k">${k}</div><div class="v">${val}</div><div class="b">${b}</div></div>`;
    $("#vh-figures").innerHTML = [
      f("SoC (EKF)", pct(e.soc_ekf), `coulomb counting ${pct(e.soc_cc)}`, "soc"),
      f("Flight-time margin t_m", mmss(e.flight_time_margin_s), `band ${mmssBand(e.flight_time_margin_band_s)}`, "margin"),
      f("Energy required Ê_R", kJ(e.energy_required_j), `band ${kJBand(e.energy_required_band_j)}`),
      f("SoC_f / SoC_min", pct(e.soc_final), `SoC_min ${pct(e.soc_min)} · SoC_s ${pct(e.soc_s)}`),
      f("Hover time left", mmss(e.hover_after_s), "after the mission"),
      f("Mission ahead", mmss(e.time_ahead_s), `item ${isNum(e.mission_seq) && e.mission_seq >= 0 ? e.mission_seq : DASH}${isNum(e.mission_items) ? ` of ${e.mission_items}` : ""}`),
      f("Power", watts(e.power_w), `predicted ${watts(e.power_now_w)} · e~_p ${watts(e.e_p_smoothed_w, 1)}`),
      f("Battery", isNum(e.voltage_v) ? `${e.voltage_v.toFixed(2)} V` : DASH, isNum(e.current_a) ? `${e.current_a.toFixed(1)} A` : ""),
      ...(e.pack ? [f("Pack", `<a href="#/pack/${esc(e.pack.id)}">${esc(e.pack.name)}</a>`, healthBadge(e.pack.pack_health), "pack")] : []),
      f("Flight time", mmss(e.time_s), e.degraded ? `degraded: ${esc(e.degraded)}` : esc(PHASE_TEXT[e.phase] ?? (e.in_air ? "in the air" : "on the ground")), "phase"),
    ].join("");
  }

  api.get("/api/packs?limit=200").then((rows) => {
    $("#vh-pack").innerHTML += api.items(rows)
      .map((p) => `<option value="${esc(p.id)}">${esc(p.name)}${p.pack_health?.flag ? " (pack health!)" : ""}</option>`).join("");
  }).catch((err) => showError(err, "loading packs"));

  $("#vh-connect").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const url = $("#vh-url").value.trim();
    const pack = $("#vh-pack").value;
    try {
      const body = url ? { url } : {};
      if (pack) body.pack = Number(pack);
      await api.post(`/api/vehicles/${encodeURIComponent(id)}/connect`, { json: body });
    } catch (err) {
      showError(err, `connecting ${vehicle.name}`);
    }
  });
  $("#vh-disconnect").addEventListener("click", async () => {
    try {
      await api.post(`/api/vehicles/${encodeURIComponent(id)}/disconnect`);
    } catch (err) {
      showError(err, `disconnecting ${vehicle.name}`);
    }
  });

  try {
    const seed = await api.get(`/api/vehicles/${encodeURIComponent(id)}/live`);
    if (seed && seed.time_s !== undefined) onEstimate(seed);
  } catch (err) {
    if (!(err instanceof api.ApiError && err.status === 404)) showError(err, "last estimate");
  }
  if (missionKey === null) loadFlight(null);
  const socket = new LiveSocket(`/ws/vehicles/${encodeURIComponent(id)}`, { onMessage: onEstimate });
  const timer = setInterval(render, 1000);
  render();
  return () => {
    socket.close();
    clearInterval(timer);
    timers.forEach(clearTimeout);
  };
}

/** MAV_CMD_NAV_* commands that move the vehicle to a position (what a map draws). */
const NAV_COMMANDS = new Set([16, 17, 18, 19, 21, 22, 31, 82]);

function positional(mission) {
  return (mission?.items ?? []).filter((it) => NAV_COMMANDS.has(it.command) && isNum(it.lat_deg) && isNum(it.lon_deg) && !(it.lat_deg === 0 && it.lon_deg === 0));
}

/** Map points of a native mission: home, then every positional item. */
export function routePoints(mission) {
  const pts = [];
  if (mission.home && isNum(mission.home.lat_deg)) pts.push({ lat: mission.home.lat_deg, lon: mission.home.lon_deg, label: "home" });
  for (const it of positional(mission)) pts.push({ lat: it.lat_deg, lon: it.lon_deg, label: `item ${it.seq ?? ""} (command ${it.command})` });
  return pts;
}

/** Do two native missions fly the same positions (to 1e-6°, about 0.1 m)? */
export function sameRoute(a, b) {
  if (!a || !b) return false;
  const pa = positional(a);
  const pb = positional(b);
  if (!pa.length || pa.length !== pb.length) return false;
  return pa.every((p, k) => Math.abs(p.lat_deg - pb[k].lat_deg) < 1e-6 && Math.abs(p.lon_deg - pb[k].lon_deg) < 1e-6);
}
