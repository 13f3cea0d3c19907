// Every number the dashboard shows goes through one of these: each carries its unit, and a
// missing value (null, undefined, NaN, which the API sends as null) reads as an em dash, never 0.

export const DASH = "—";

export function isNum(x) {
  return typeof x === "number" && Number.isFinite(x);
}

/** Seconds as mm:ss (h:mm:ss from an hour), signed: -75 -> "-01:15". */
export function mmss(seconds) {
  if (!isNum(seconds)) return DASH;
  const sign = seconds < 0 ? "-" : "";
  let s = Math.round(Math.abs(seconds));
  const h = Math.floor(s / 3600);
  s -= h * 3600;
  const m = Math.floor(s / 60);
  const ss = String(s - m * 60).padStart(2, "0");
  return h > 0 ? `${sign}${h}:${String(m).padStart(2, "0")}:${ss}` : `${sign}${String(m).padStart(2, "0")}:${ss}`;
}

/** A [low, high] band of seconds as "[mm:ss, mm:ss]". */
export function mmssBand(band) {
  if (!Array.isArray(band) || band.length !== 2) return DASH;
  return `[${mmss(band[0])}, ${mmss(band[1])}]`;
}

/** A fraction 0-1 as a percentage. */
export function pct(fraction, digits = 1) {
  return isNum(fraction) ? `${(fraction * 100).toFixed(digits)} %` : DASH;
}

export function kJ(joules, digits = 2) {
  return isNum(joules) ? `${(joules / 1000).toFixed(digits)} kJ` : DASH;
}

export function kJBand(band) {
  if (!Array.isArray(band) || band.length !== 2) return DASH;
  return `[${kJ(band[0])}, ${kJ(band[1])}]`;
}

export function watts(w, digits = 0) {
  return isNum(w) ? `${w.toFixed(digits)} W` : DASH;
}

export function metres(m) {
  if (!isNum(m)) return DASH;
  return Math.abs(m) >= 1000 ? `${(m / 1000).toFixed(2)} km` : `${m.toFixed(1)} m`;
}

/** Age of a sample in seconds, for "last update 3 s ago". */
export function ago(seconds) {
  if (!isNum(seconds)) return DASH;
  return seconds < 60 ? `${seconds.toFixed(0)} s ago` : `${mmss(seconds)} ago`;
}

/** A number with a unit worked out from the field name's suffix (the project's naming rule:
 * units in names). Used where the dashboard shows fields it has no bespoke layout for. */
const SUFFIX_UNITS = [
  ["_mps", "m/s"], ["_kg", "kg"], ["_ah", "Ah"], ["_v", "V"], ["_a", "A"], ["_w", "W"],
  ["_j", "J"], ["_wh", "Wh"], ["_m", "m"], ["_s", "s"], ["_ohm", "Ω"], ["_hz", "Hz"],
  ["_deg", "°"], ["_pa", "Pa"], ["_n", "N"], ["_c", "°C"], ["_kgm3", "kg/m³"],
];

export function unitOf(name) {
  const n = String(name).toLowerCase();
  for (const [suffix, unit] of SUFFIX_UNITS) if (n.endsWith(suffix)) return unit;
  if (n.startsWith("soc") || n.endsWith("_fraction")) return "fraction 0-1";
  return "";
}

export function withUnit(name, value) {
  if (!isNum(value)) return value === null || value === undefined ? DASH : String(value);
  const unit = unitOf(name);
  const v = Number.isInteger(value) ? String(value) : value.toPrecision(5).replace(/\.?0+$/, "");
  if (unit === "s") return `${v} s (${mmss(value)})`;
  return unit && unit !== "fraction 0-1" ? `${v} ${unit}` : v;
}

/** HTML-escape text put into templates. */
export function esc(text) {
  return String(text ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}
