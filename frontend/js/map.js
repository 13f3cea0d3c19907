// The mission map (Leaflet). It must work with no tiles at all (no internet at the field):
// without a tile URL it is a blank, gridded background with a scale bar, and the mission,
// track, position and point of no return are vectors drawn on it.
//
// Tile URL, first found wins:
//   1. the page's query string: ?tiles=https://host/{z}/{x}/{y}.png (&tiles_attribution=...)
//   2. GET /api/config -> {"tile_url": ..., "tile_attribution": ...} (if the server offers it)
//   3. localStorage "flightmargin.tiles"
// "?tiles=none" forces the blank background.

import * as L from "../vendor/leaflet/leaflet-src.esm.js";
import { has } from "./openapi.js";

let tileConfigPromise = null;

export function tileConfig() {
  if (!tileConfigPromise) tileConfigPromise = resolveTileConfig();
  return tileConfigPromise;
}

async function resolveTileConfig() {
  const q = new URLSearchParams(location.search);
  if (q.has("tiles")) {
    const url = q.get("tiles");
    return url && url !== "none" ? { url, attribution: q.get("tiles_attribution") || "" } : null;
  }
  try {
    // Only ask when the server publishes the route (no 404 noise in the console otherwise).
    if (!(await has("/api/config", "get"))) throw new Error("no /api/config");
    const r = await fetch("/api/config", { headers: { Accept: "application/json" } });
    if (r.ok) {
      const c = await r.json();
      if (c && c.tile_url) return { url: c.tile_url, attribution: c.tile_attribution || "" };
    }
  } catch {
    // no config endpoint: fall through
  }
  const stored = localStorage.getItem("flightmargin.tiles");
  return stored ? { url: stored, attribution: "" } : null;
}

const COLOURS = { mission: "#2457c5", track: "#d2337d", noreturn: "#c0262d" };

function dotIcon(cls, size) {
  return L.divIcon({ className: cls, iconSize: [size, size], iconAnchor: [size / 2, size / 2] });
}

export class MissionMap {
  /** @param {HTMLElement} el */
  constructor(el) {
    this.el = el;
    this.map = L.map(el, { zoomControl: true, attributionControl: true, preferCanvas: false });
    this.map.setView([0, 0], 2);
    L.control.scale({ imperial: false }).addTo(this.map);
    this.layers = L.layerGroup().addTo(this.map);
    // The flown track is wide and translucent, under the thin dashed mission line, so both
    // show where the vehicle flies the plan exactly.
    this.trackLine = L.polyline([], { color: COLOURS.track, weight: 7, opacity: 0.55 }).addTo(this.map);
    this.position = null;
    this.fitted = false;
    this.ready = tileConfig().then((tiles) => {
      if (tiles) {
        L.tileLayer(tiles.url, { maxZoom: 20, attribution: tiles.attribution }).addTo(this.map);
        el.classList.remove("blank");
      } else {
        el.classList.add("blank");
        this.map.attributionControl.addAttribution("no map tiles (set ?tiles=URL)");
      }
    });
    new ResizeObserver(() => this.map.invalidateSize()).observe(el);
  }

  /**
   * Draw the mission path.
   * @param {{lat:number, lon:number, label?:string, canReturn?:boolean}[]} points in flight order,
   *   home first
   * @param {number|null} pnrIndex index into `points` of the point of no return (null: none)
   */
  setMission(points, pnrIndex = null) {
    this.layers.clearLayers();
    const pts = points.filter((p) => Number.isFinite(p.lat) && Number.isFinite(p.lon));
    if (!pts.length) return;
    const latlngs = pts.map((p) => [p.lat, p.lon]);
    L.polyline(latlngs, { color: COLOURS.mission, weight: 3, opacity: 0.85, dashArray: "6 4" }).addTo(this.layers);
    pts.forEach((p, i) => {
      const noReturn = p.canReturn === false;
      L.circleMarker([p.lat, p.lon], {
        radius: 5, color: noReturn ? COLOURS.noreturn : COLOURS.mission, weight: 2,
        fillColor: "#fff", fillOpacity: 1,
      }).bindTooltip(p.label ?? `#${i}`).addTo(this.layers);
    });
    L.marker(latlngs[0], { icon: dotIcon("home-icon", 12), title: "home" }).bindTooltip("home / launch").addTo(this.layers);
    if (pnrIndex !== null && pnrIndex !== undefined && points[pnrIndex]) {
      const p = points[pnrIndex];
      L.marker([p.lat, p.lon], { icon: dotIcon("pnr-icon", 18), title: "point of no return", zIndexOffset: 500 })
        .bindTooltip(`point of no return: ${p.label ?? `#${pnrIndex}`}`, { permanent: true, direction: "auto", offset: [10, 0] })
        .addTo(this.layers);
    }
    // Re-fit only for a different route, so a redraw keeps the user's zoom.
    const sig = JSON.stringify(latlngs);
    if (sig !== this.routeSig) this.fit(latlngs);
    this.routeSig = sig;
  }

  fit(latlngs) {
    const b = L.latLngBounds(latlngs);
    if (!b.isValid()) return;
    if (b.getNorthEast().equals(b.getSouthWest())) this.map.setView(b.getCenter(), 18);
    else this.map.fitBounds(b.pad(0.15), { maxZoom: 19 });
    this.fitted = true;
  }

  /** Replace the flown track: [[lat, lon], ...]. */
  setTrack(latlngs) {
    this.trackLine.setLatLngs(latlngs);
  }

  addTrackPoint(lat, lon) {
    if (!Number.isFinite(lat) || !Number.isFinite(lon)) return;
    this.trackLine.addLatLng([lat, lon]);
  }

  setPosition(lat, lon, label = "vehicle") {
    if (!Number.isFinite(lat) || !Number.isFinite(lon)) return;
    if (!this.position) {
      this.position = L.marker([lat, lon], { icon: dotIcon("pos-icon", 14), zIndexOffset: 1000, title: label }).addTo(this.map);
    } else {
      this.position.setLatLng([lat, lon]);
    }
    if (!this.fitted) this.fit([[lat, lon]]);
  }
}

export function legendHtml({ live = false } = {}) {
  return `<div class="map-legend">
    <span><span class="sw" style="background:${COLOURS.mission}"></span>mission</span>
    ${live ? `<span><span class="sw" style="background:${COLOURS.track}"></span>flown track</span><span>● position</span>` : ""}
    <span>■ home</span>
    <span><span class="sw" style="background:#b86e00;height:10px;width:10px;border-radius:50%"></span>point of no return</span>
    <span><span class="sw" style="background:${COLOURS.noreturn}"></span>no return from here</span>
  </div>`;
}
