// Fleet: one card per vehicle with its SoC, flight-time margin, verdict and link state,
// updated live from /ws/fleet (every vehicle's estimates on one socket). A vehicle with no
// estimate says so; a card whose last estimate is older than STALE_AFTER_S is marked stale
// here too, whatever the last message said, so a dead server never leaves a GO on screen.

import * as api from "../api.js";
import { showError } from "../errors.js";
import { DASH, ago, esc, isNum, mmss, mmssBand, pct } from "../format.js";
import { classify, PHASE_TEXT, THRESHOLDS_TEXT } from "../verdict.js";
import { LiveSocket } from "../ws.js";

const STALE_AFTER_S = 3;

export async function mount(el) {
  el.innerHTML = `
    <h1>Fleet</h1>
    <p class="muted small" id="fleet-stream">live stream: connecting…</p>
    <div class="fleet" id="fleet"></div>
    <p class="muted small">Colours: ${esc(THRESHOLDS_TEXT)}. A card with no estimate for ${STALE_AFTER_S} s is shown as stale.</p>`;
  const grid = el.querySelector("#fleet");
  const cards = new Map(); // vehicle id (string) -> {el, vehicle, last, at}

  function card(id, vehicle) {
    let c = cards.get(id);
    if (c) return c;
    const a = document.createElement("a");
    a.className = "card vcard none";
    a.href = `#/vehicle/${encodeURIComponent(id)}`;
    a.dataset.vehicleId = id;
    grid.append(a);
    c = { el: a, vehicle: vehicle ?? { id, name: `vehicle ${id}` }, last: null, at: null };
    cards.set(id, c);
    render(c);
    return c;
  }

  try {
    for (const v of api.items(await api.get("/api/vehicles"))) card(String(v.id), v);
  } catch (err) {
    showError(err, "listing vehicles");
  }
  if (!cards.size) grid.innerHTML = `<div class="card muted">No vehicles yet: add one on the <a href="#/profiles">Profiles</a> page.</div>`;

  const socket = new LiveSocket("/ws/fleet", {
    onState: (s) => {
      const note = el.querySelector("#fleet-stream");
      if (note) note.textContent = `live stream /ws/fleet: ${s}`;
    },
    onMessage: (msg) => {
      for (const m of Array.isArray(msg) ? msg : msg.estimates ?? [msg]) {
        if (!m || (m.type && m.type !== "estimate")) continue;
        if (m.vehicle_id === undefined || m.vehicle_id === null) continue;
        const c = card(String(m.vehicle_id));
        c.last = m;
        c.at = performance.now();
        render(c);
      }
    },
  });
  const timer = setInterval(() => cards.forEach(render), 1000);
  return () => {
    socket.close();
    clearInterval(timer);
  };
}

function render(c) {
  const ageS = c.at === null ? null : (performance.now() - c.at) / 1000;
  let e = c.last;
  if (e && ageS > STALE_AFTER_S && e.link === "live") e = { ...e, link: "stale" };
  const v = classify(e, { live: true });
  const link = e ? e.link ?? DASH : "not connected";
  c.el.className = `card vcard ${v.level}`;
  c.el.dataset.level = v.level;
  // which estimate is on screen (its vehicle time and counter), so it can be checked against the stream
  c.el.dataset.timeS = e && isNum(e.time_s) ? String(e.time_s) : "";
  c.el.dataset.seq = e && isNum(e.seq) ? String(e.seq) : "";
  const soc = e?.soc_ekf;
  const socMin = e?.soc_min;
  c.el.innerHTML = `
    <div class="head"><span class="name">${esc(c.vehicle.name)}</span><span class="badge ${v.level}" data-role="verdict">${v.word}</span></div>
    <div class="socbar" title="SoC (EKF) with SoC_min in red">
      <div class="fill" style="width:${isNum(soc) ? Math.max(0, Math.min(100, soc * 100)) : 0}%"></div>
      ${isNum(socMin) ? `<div class="min" style="left:${socMin * 100}%"></div>` : ""}
    </div>
    <div class="rows">
      <span class="k">SoC (EKF)</span><span class="num" data-role="soc">${pct(soc)}</span>
      <span class="k">margin t_m</span><span class="num" data-role="margin">${mmss(e?.flight_time_margin_s)} <span class="muted small">${e ? mmssBand(e.flight_time_margin_band_s) : ""}</span></span>
      <span class="k">phase</span><span data-role="phase">${esc(PHASE_TEXT[e?.phase] ?? DASH)}</span>
      <span class="k">link</span><span data-role="link" class="${link === "live" ? "link-live" : "link-stale"}">${esc(link)}${e && isNum(e.heartbeat_age_s) ? ` <span class="muted small">(heartbeat ${e.heartbeat_age_s.toFixed(1)} s)</span>` : ""}</span>
      <span class="k">mission item</span><span class="num">${isNum(e?.mission_seq) && e.mission_seq >= 0 ? `${e.mission_seq}${isNum(e.mission_items) ? ` of ${e.mission_items}` : ""}` : DASH}</span>
      <span class="k">updated</span><span class="num">${ageS === null ? "never" : ago(ageS)}</span>
    </div>
    <div class="small muted" style="margin-top:0.35rem">${esc(v.reasons[0] ?? "")}</div>`;
}
