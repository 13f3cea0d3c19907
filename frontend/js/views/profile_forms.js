// The Profiles page's editors, one per kind of profile, written for people: every field has
// its name, its unit and its own input; parts are chosen by name; buttons say what they do.
// Each editor returns { html, read(form) -> body, submitLabel } and never shows raw JSON:
// a battery's OCV curve is drawn, a power model is summarised, documents come as files.

import uPlot from "../../vendor/uplot/uPlot.esm.js";
import { DASH, esc, isNum } from "../format.js";

// --- one field ----------------------------------------------------------------------------

/**
 * A field: {key, label, unit, kind: "number"|"integer"|"text"|"textarea"|"select"|"percent",
 * step, help, options: [[value, text]], required}. `percent` shows a 0-1 fraction
 * as % (the API keeps fractions) so that "10 %" reads as the paper's SoC_s = 0.10.
 */
export function fieldHtml(f, value, prefix = "f") {
  const id = `${prefix}-${f.key}`;
  const req = f.required ? " required" : "";
  const shown = f.kind === "percent" && isNum(value) ? round12(value * 100) : value;
  const v = shown === undefined || shown === null ? "" : esc(shown);
  let input;
  if (f.kind === "textarea") input = `<textarea id="${id}" name="${esc(f.key)}" rows="3">${v}</textarea>`;
  else if (f.kind === "select") {
    input = `<select id="${id}" name="${esc(f.key)}"${req}>${f.options
      .map(([o, text]) => `<option value="${esc(o)}"${String(o) === String(value) ? " selected" : ""}>${esc(text)}</option>`)
      .join("")}</select>`;
  } else {
    const num = ["number", "integer", "percent"].includes(f.kind);
    const step = f.step ?? (f.kind === "integer" ? "1" : "any");
    // No min/max in the browser: the server is the one judge of a value, and its refusal
    // names the field (errors.js), where a browser tooltip would not say why.
    input = `<input type="${num ? "number" : "text"}"${num ? ` step="${step}"` : ""} id="${id}" name="${esc(f.key)}" value="${v}"${req}>`;
  }
  const unit = f.kind === "percent" ? "%" : f.unit ?? "";
  return `<div class="field"${f.help ? ` title="${esc(f.help)}"` : ""}><label for="${id}">${esc(f.label)}${f.required ? " *" : ""}</label>${input}${unit ? `<span class="unit">${esc(unit)}</span>` : ""}${f.help ? `<div class="muted small">${esc(f.help)}</div>` : ""}</div>`;
}

function round12(x) {
  return Number(x.toPrecision(12));
}

/** The value of one field of a form, in the API's terms (null for an empty box). */
export function readField(form, f, prefix = "f") {
  const input = form.querySelector(`#${prefix}-${CSS.escape(f.key)}`);
  if (!input) return undefined;
  const raw = input.value.trim();
  if (raw === "") return null;
  if (f.kind === "integer" || (f.kind === "select" && f.numeric)) return Number.parseInt(raw, 10);
  if (f.kind === "number") return Number(raw);
  if (f.kind === "percent") return round12(Number(raw) / 100);
  return raw;
}

function section(title, fields, values, prefix) {
  return `<fieldset><legend>${esc(title)}</legend><div class="form-grid">${fields.map((f) => fieldHtml(f, values[f.key], prefix)).join("")}</div></fieldset>`;
}

function same(a, b) {
  return JSON.stringify(a ?? null) === JSON.stringify(b ?? null);
}

// --- vehicles -----------------------------------------------------------------------------

const NAV_FIELDS = [
  ["cruise_speed_mps", "cruise speed", "m/s"], ["max_horizontal_speed_mps", "maximum horizontal speed", "m/s"],
  ["climb_speed_mps", "climb speed", "m/s"], ["descent_speed_mps", "descent speed", "m/s"],
  ["takeoff_speed_mps", "take-off climb speed", "m/s"], ["land_speed_mps", "landing speed", "m/s"],
  ["horizontal_accel_mps2", "horizontal acceleration", "m/s²"], ["up_accel_mps2", "upward acceleration", "m/s²"],
  ["down_accel_mps2", "downward acceleration", "m/s²"], ["acceptance_radius_m", "waypoint acceptance radius", "m"],
  ["takeoff_alt_m", "take-off altitude", "m"], ["rtl_return_alt_m", "return-to-launch altitude", "m"],
].map(([key, label, unit]) => ({ key, label, unit, kind: "number" }));

const MARGIN_FIELDS = [
  { key: "delta_t_max", label: "maximum thrust share δT,max", kind: "percent", help: "Section 3.4: the share of full thrust the vehicle may use (paper 78 %)" },
  { key: "v_b_s_v", label: "minimum battery voltage V_b,s", unit: "V", kind: "number", help: "Section 3.4: the lowest voltage under load (paper 9.6 V for 3S)" },
  { key: "soc_s", label: "reserve state of charge SoC_s", kind: "percent", help: "Section 3.4: the charge that must be left (paper 10 %)" },
];

/** A vehicle's form. `parts` = {batteries: [...], powerModels: [...]} from the lists; its
 * inputs are `#${prefix}-field` (the edit form "f", the new-vehicle form "new"). */
export function vehicleEditor(item, parts, prefix = "f") {
  const batteryOptions = parts.batteries.map((b) => [b.id, `${b.name} · ${fmtNum(b.capacity_ah)} Ah ${b.cells_series}S${b.cells_parallel}P`]);
  const modelOptions = parts.powerModels.map((m) => [m.id, m.name]);
  const ident = [
    { key: "name", label: "name", kind: "text", required: true },
    { key: "description", label: "description", kind: "textarea" },
  ];
  const partsFields = [
    { key: "battery_id", label: "battery", kind: "select", numeric: true, options: batteryOptions, required: true },
    { key: "power_model_id", label: "power model", kind: "select", numeric: true, options: modelOptions, required: true },
  ];
  const airframe = [
    { key: "mass_kg", label: "take-off mass", unit: "kg", kind: "number", help: "with the pack; a payload given at evaluation is added to it" },
    { key: "rotors", label: "rotors", kind: "integer" },
    { key: "mavlink_url", label: "MAVLink address", kind: "text", help: "e.g. udpin://0.0.0.0:14540 (add ?sysid=N behind a router)" },
  ];
  const alpha = item.thrust_voltage_alpha ?? [null, null];
  const alphaFields = [
    { key: "alpha_1", label: "α1 (V)", kind: "number", help: "Eq. (33) prior from earlier flights; empty: learnt in flight" },
    { key: "alpha_2", label: "α2 (V per unit thrust)", kind: "number" },
  ];
  const fm = item.flight_model;
  const html = `
    ${section("Vehicle", ident, item, prefix)}
    ${section("Parts", partsFields, item, prefix)}
    ${section("Airframe and link", airframe, item, prefix)}
    ${section("Safety margins", MARGIN_FIELDS, item.margin ?? {}, prefix)}
    ${section("How it flies a mission", NAV_FIELDS, item.navigation ?? {}, prefix)}
    ${section("Voltage against thrust (optional)", alphaFields, { alpha_1: alpha[0], alpha_2: alpha[1] }, prefix)}
    <p class="muted small">Flight model: ${fm ? `fitted (${esc(fm.source ?? fm.kind ?? "fit-flight")})` : "none (the navigation above is used as given)"}.</p>`;
  const all = [...ident, ...partsFields, ...airframe];
  function read(form, original) {
    const body = {};
    for (const f of all) {
      const v = readField(form, f, prefix);
      if (original && (same(v, original[f.key]) || (v === null && original[f.key] === ""))) continue;
      if (v === null && !original) continue;
      body[f.key] = v;
    }
    for (const [group, fields] of [["margin", MARGIN_FIELDS], ["navigation", NAV_FIELDS]]) {
      const was = original?.[group] ?? {};
      const part = {};
      for (const f of fields) {
        const v = readField(form, f, prefix);
        if (v === null || (original && same(v, was[f.key]))) continue;
        part[f.key] = v;
      }
      if (Object.keys(part).length) body[group] = part;
    }
    const a = [readField(form, alphaFields[0], prefix), readField(form, alphaFields[1], prefix)];
    const aNew = a[0] === null && a[1] === null ? null : a;
    if (!original ? aNew !== null : !same(aNew, original.thrust_voltage_alpha)) {
      if (aNew !== null && (a[0] === null || a[1] === null)) throw new Error("α1 and α2: give both, or neither");
      body.thrust_voltage_alpha = aNew;
    }
    if (!original) body.flight_model = item.flight_model ?? null;
    return body;
  }
  return { html, read };
}

// --- batteries ----------------------------------------------------------------------------

const BATTERY_FIELDS = [
  { key: "name", label: "name", kind: "text", required: true },
  { key: "capacity_ah", label: "capacity Q_B", unit: "Ah", kind: "number" },
  { key: "nominal_voltage_v", label: "nominal voltage", unit: "V", kind: "number" },
  { key: "cells_series", label: "cells in series", kind: "integer" },
  { key: "cells_parallel", label: "cells in parallel", kind: "integer" },
];
const ECM_FIELDS = [
  { key: "r_i_ohm", label: "internal resistance R_i", unit: "Ω", kind: "number", help: "Eq. (21), the 1-RC circuit" },
  { key: "r_d_ohm", label: "polarisation resistance R_d", unit: "Ω", kind: "number" },
  { key: "c_d_f", label: "polarisation capacitance C_d", unit: "F", kind: "number" },
  { key: "c_t_f", label: "bulk capacitance C_t", unit: "F", kind: "number", help: "Eq. (20): 3600 Q_B; follows the capacity unless you change it" },
];

/** A battery's form: its figures, and its OCV(SoC) curve drawn (Eq. (25) rules). */
export function batteryEditor(item) {
  const doc = item.document ?? {};
  const html = `
    ${section("Pack", BATTERY_FIELDS, doc, "f")}
    ${section("Equivalent circuit", ECM_FIELDS, doc.ecm ?? {}, "f")}
    <fieldset><legend>Open-circuit voltage against state of charge</legend>
      <div class="ocv-chart" id="pr-ocv"></div>
      <p class="muted small">${ocvSummary(doc)}. The curve is the fitted model's; fit a new battery from a pulse test to change it.</p>
    </fieldset>`;
  function read(form) {
    const out = structuredClone(doc);
    for (const f of BATTERY_FIELDS) {
      const v = readField(form, f);
      if (v !== null) out[f.key] = v;
    }
    out.ecm = { ...(doc.ecm ?? {}) };
    for (const f of ECM_FIELDS) {
      const v = readField(form, f);
      if (v !== null) out.ecm[f.key] = v;
    }
    // C_T is the charge store of Eq. (20), 3600 Q_B: it follows a new capacity unless it
    // was changed too (the server refuses the two out of step).
    const ct = doc.ecm?.c_t_f;
    if (isNum(ct) && out.ecm.c_t_f === ct && isNum(doc.capacity_ah) && out.capacity_ah !== doc.capacity_ah) {
      out.ecm.c_t_f = round12((ct * out.capacity_ah) / doc.capacity_ah);
    }
    return out;
  }
  return { html, read, after: (box) => drawOcv(box.querySelector("#pr-ocv"), doc) };
}

function ocvSummary(doc) {
  const rules = doc.ocv_of_soc?.rules ?? [];
  const v = ocvCurve(doc);
  if (!v) return "no OCV curve in this document";
  return `${rules.length} fuzzy rules; ${fmtNum(v.volts[0])} V empty to ${fmtNum(v.volts[v.volts.length - 1])} V full`;
}

/** OCV(SoC) of a Takagi-Sugeno model with trapezoid premises, Eq. (25): weighted mean of lines. */
export function ocvCurve(doc) {
  const rules = doc.ocv_of_soc?.rules;
  if (!Array.isArray(rules) || !rules.length) return null;
  const socs = [];
  const volts = [];
  for (let i = 0; i <= 100; i++) {
    const x = i / 100;
    let num = 0;
    let den = 0;
    for (const r of rules) {
      const mu = trapezoid(x, r.trapezoid);
      num += mu * (r.slope * x + r.intercept);
      den += mu;
    }
    if (den > 0) {
      socs.push(x * 100);
      volts.push(num / den);
    }
  }
  return socs.length ? { socs, volts } : null;
}

function trapezoid(x, [a, b, c, d]) {
  if (x < a || x > d) return 0;
  if (x < b) return b > a ? (x - a) / (b - a) : 1;
  if (x <= c) return 1;
  return d > c ? (d - x) / (d - c) : 1;
}

function drawOcv(el, doc) {
  const curve = ocvCurve(doc);
  if (!el || !curve) return;
  new uPlot(
    {
      width: Math.max(240, el.clientWidth), height: 180, legend: { show: false },
      scales: { x: { time: false } },
      series: [{ label: "SoC (%)" }, { label: "OCV (V)", stroke: "#2457c5", width: 2 }],
      axes: [{ label: "state of charge (%)" }, { label: "open-circuit voltage (V)", size: 56 }],
    },
    [curve.socs, curve.volts],
    el,
  );
}

// --- power models -------------------------------------------------------------------------

/** A power model: a summary (no JSON), a new name, or a replacement document as a file. */
export function powerModelEditor(item) {
  const doc = item.document ?? {};
  const rows = [];
  for (const key of ["subsystem1", "subsystem2"]) {
    const s = doc[key];
    if (!s) continue;
    rows.push([`${key === "subsystem1" ? "subsystem 1 (power from motion)" : "subsystem 2 (power error)"}`,
      `${s.clusters ?? DASH} clusters, FCM exponent m = ${isNum(s.fcm_exponent_m) ? s.fcm_exponent_m.toFixed(3) : DASH}; inputs: ${(s.inputs ?? []).join(", ") || DASH}`]);
  }
  const t = doc.training ?? {};
  if (t.source) rows.push(["trained from", t.source]);
  if (isNum(t.pso_particles)) rows.push(["PSO", `${t.pso_particles} particles × ${t.pso_iterations} iterations`]);
  const mass = doc.mass_model;
  if (mass) {
    const payloads = (mass.trained_payloads_kg ?? []).map((m) => `${fmtNum(m)} kg`).join(", ") || DASH;
    rows.push(["mass in the model", `empty vehicle ${fmtNum(mass.vehicle_mass_kg)} kg, power × mass^${fmtNum(mass.exponent)}; trained payloads ${payloads}`]);
  } else rows.push(["mass in the model", "not trained with payloads (a payload scales with the vehicle's take-off mass)"]);
  const val = doc.validation ?? {};
  for (const [k, v] of Object.entries(val)) if (isNum(v)) rows.push([k.replace(/_/g, " "), fmtNum(v)]);
  if (isNum(doc.sample_period_s)) rows.push(["sample period", `${doc.sample_period_s} s`]);
  if (isNum(doc.maf_window)) rows.push(["moving average, Eq. (15)", `${doc.maf_window} samples`]);
  const html = `
    <table class="kv">${rows.map(([k, v]) => `<tr><th>${esc(k)}</th><td>${esc(v)}</td></tr>`).join("")}</table>
    <fieldset><legend>Change</legend>
      ${fieldHtml({ key: "name", label: "name", kind: "text", required: true }, item.name)}
      <div class="field"><label for="f-file">replace with a trained model (file from train-power --out)</label><input type="file" id="f-file" accept=".json,application/json"></div>
    </fieldset>`;
  async function read(form) {
    const file = form.querySelector("#f-file").files[0];
    const document = file ? await readJsonFile(file) : doc;
    return { name: readField(form, { key: "name", kind: "text" }), document };
  }
  return { html, read };
}

/** A JSON file chosen in a form, parsed; a clear error names the file. */
export async function readJsonFile(file) {
  const text = await file.text();
  try {
    return JSON.parse(text);
  } catch (err) {
    throw new Error(`${file.name}: not a JSON document (${err.message})`);
  }
}

function fmtNum(x) {
  return isNum(x) ? String(Number(x.toPrecision(4))) : DASH;
}
