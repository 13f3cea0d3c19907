// The dashboard's entry point: a hash router (#/fleet, #/vehicle/ID, #/flight/ID, #/preflight,
// #/profiles, #/packs, #/pack/ID)
// so the static files need no server-side routes. Each view exports
// `mount(el, params) -> unmount()`; the router calls unmount before the next mount, which is
// where views close their WebSockets and timers.

import { getToken, setToken } from "./api.js";
import { showError } from "./errors.js";
import * as fleet from "./views/fleet.js";
import * as vehicle from "./views/vehicle.js";
import * as preflight from "./views/preflight.js";
import * as profiles from "./views/profiles.js";
import * as flight from "./views/flight.js";
import * as packs from "./views/packs.js";

const routes = [
  [/^#?\/?(fleet)?$/, fleet, "fleet"],
  [/^#\/vehicle\/([^/]+)$/, vehicle, "fleet"],
  [/^#\/flight\/([^/]+)$/, flight, "fleet"],
  [/^#\/preflight$/, preflight, "preflight"],
  [/^#\/profiles$/, profiles, "profiles"],
  [/^#\/packs$/, packs, "packs"],
  [/^#\/pack\/([^/]+)$/, packs, "packs"],
];

let unmount = null;

async function route() {
  const hash = location.hash || "#/fleet";
  const main = document.getElementById("view");
  if (unmount) {
    try {
      unmount();
    } catch (err) {
      console.error(err);
    }
    unmount = null;
  }
  main.replaceChildren();
  for (const [re, view, nav] of routes) {
    const m = hash.match(re);
    if (!m) continue;
    document.querySelectorAll("[data-nav]").forEach((a) => a.classList.toggle("active", a.dataset.nav === nav));
    try {
      unmount = (await view.mount(main, m.slice(1))) ?? null;
    } catch (err) {
      showError(err, `opening ${hash}`);
    }
    return;
  }
  main.innerHTML = `<div class="card">No page at <code>${hash.replace(/</g, "&lt;")}</code>. <a href="#/fleet">Fleet</a></div>`;
}

async function health() {
  const el = document.getElementById("server-state");
  try {
    const r = await fetch("/api/health", { headers: { Accept: "application/json" } });
    el.textContent = r.ok ? "server: ready" : `server: ${r.status}`;
    el.className = `server-state ${r.ok ? "ok" : "down"}`;
  } catch {
    el.textContent = "server: unreachable";
    el.className = "server-state down";
  }
}

function tokenButton() {
  const b = document.getElementById("token-button");
  const label = () => (b.textContent = getToken() ? "API token ✓" : "API token");
  label();
  b.addEventListener("click", () => {
    const t = prompt("API token (the operator's for writes, or a viewer's to read; empty to clear):", getToken());
    if (t !== null) setToken(t.trim());
    label();
  });
}

window.addEventListener("hashchange", route);
tokenButton();
window.addEventListener("unhandledrejection", (ev) => showError(ev.reason, "unexpected"));
route();
health();
setInterval(health, 10000);
