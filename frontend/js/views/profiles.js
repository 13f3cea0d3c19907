// Profiles: list and edit batteries, power models and vehicles; start a battery fit or a
// power-model training run and follow it with a progress bar driven by GET /api/jobs/{id}.
//
// The editors (profile_forms.js) are written per kind of profile, for people: names, units
// and one input per field, parts chosen by name, documents as files, never JSON text. The
// job forms are built from the request schemas in the server's /openapi.json (openapi.js),
// so an option the API adds to a fit or a training run shows up without a copy of it.

import * as api from "../api.js";
import { showError } from "../errors.js";
import { DASH, esc, isNum, mmss, unitOf, withUnit } from "../format.js";
import * as oas from "../openapi.js";
import { batteryEditor, fieldHtml as simpleField, powerModelEditor, readJsonFile, vehicleEditor } from "./profile_forms.js";

const RESOURCES = {
  batteries: {
    title: "Batteries", one: "battery", path: "/api/batteries",
    columns: [["capacity_ah", "capacity"], ["nominal_voltage_v", "nominal voltage"], ["cells", "cells"], ["source", "from"]],
    job: { title: "Fit a battery from a pulse test", path: "/api/batteries/fit", resultKey: "battery_id" },
  },
  "power-models": {
    title: "Power models", one: "power model", path: "/api/power-models",
    columns: [["source", "from"], ["updated_at", "last changed"]],
    job: { title: "Train a power model from flight logs", path: "/api/power-models/train", resultKey: "power_model_id" },
  },
  vehicles: {
    title: "Vehicles", one: "vehicle", path: "/api/vehicles",
    columns: [["battery", "battery"], ["power_model", "power model"], ["mass_kg", "take-off mass"], ["rotors", "rotors"], ["mavlink_url", "MAVLink address"]],
    job: null,
  },
};

const POLL_MS = 400;
const LIST = "?limit=500";

export async function mount(el) {
  el.innerHTML = `
    <h1>Profiles</h1>
    <div class="tabs" id="pr-tabs">
      ${Object.entries(RESOURCES).map(([k, r]) => `<button type="button" data-tab="${k}">${r.title}</button>`).join("")}
    </div>
    <div class="split">
      <div class="card"><h2 id="pr-list-title"></h2><div class="table-wrap"><table id="pr-list"></table></div>
        <div style="margin-top:0.6rem"><button type="button" id="pr-new">Add…</button></div></div>
      <div class="card" id="pr-editor"><p class="muted">Pick a name to see and edit it.</p></div>
    </div>
    <div class="card" id="pr-job" style="margin-top:0.8rem"></div>`;
  const state = { tab: "batteries", timers: new Set(), alive: true };
  const $ = (s) => el.querySelector(s);

  async function show(tab) {
    state.tab = tab;
    el.querySelectorAll("[data-tab]").forEach((b) => b.classList.toggle("active", b.dataset.tab === tab));
    $("#pr-list-title").textContent = RESOURCES[tab].title;
    $("#pr-editor").innerHTML = `<p class="muted">Pick a name to see and edit it.</p>`;
    await Promise.all([refreshList(), renderJobForm()]);
  }

  /** The batteries and power models by id, so that a vehicle shows its parts' names. */
  async function partsByName() {
    const [batteries, powerModels] = await Promise.all([
      api.get(`/api/batteries${LIST}`).then(api.items),
      api.get(`/api/power-models${LIST}`).then(api.items),
    ]);
    return { batteries, powerModels };
  }

  async function refreshList() {
    const r = RESOURCES[state.tab];
    const table = $("#pr-list");
    try {
      const rows = api.items(await api.get(r.path + LIST));
      const parts = state.tab === "vehicles" ? await partsByName() : null;
      const nameOf = (list, id) => list?.find((x) => x.id === id)?.name ?? `#${id}`;
      const value = (row, key) => {
        if (key === "battery") return nameOf(parts?.batteries, row.battery_id);
        if (key === "power_model") return nameOf(parts?.powerModels, row.power_model_id);
        if (key === "cells") return `${row.cells_series}S${row.cells_parallel}P`;
        if (key === "updated_at") return row.updated_at ? new Date(row.updated_at).toLocaleString() : DASH;
        return cell(key, row[key]);
      };
      // The name opens the editor: the first column, never scrolled out of sight.
      table.innerHTML = `<thead><tr><th>name</th>${r.columns.map(([, title]) => `<th>${esc(title)}</th>`).join("")}</tr></thead>
        <tbody>${rows.map((row) => `<tr data-id="${esc(row.id)}">
          <td><button type="button" class="link" data-edit="${esc(row.id)}">${esc(row.name)}</button>${row.builtin ? ` <span class="badge none">built-in</span>` : ""}</td>
          ${r.columns.map(([key]) => `<td class="num">${esc(value(row, key))}</td>`).join("")}</tr>`).join("")}</tbody>`;
      table.querySelectorAll("[data-edit]").forEach((b) => b.addEventListener("click", () => edit(b.dataset.edit)));
    } catch (err) {
      table.innerHTML = "";
      showError(err, `listing ${r.title.toLowerCase()}`);
    }
  }

  function editorFor(tab, item, parts) {
    if (tab === "vehicles") return vehicleEditor(item, parts);
    if (tab === "batteries") return batteryEditor(item);
    return powerModelEditor(item);
  }

  async function edit(id) {
    const r = RESOURCES[state.tab];
    const tab = state.tab;
    const box = $("#pr-editor");
    try {
      const item = await api.get(`${r.path}/${encodeURIComponent(id)}`);
      const parts = tab === "vehicles" ? await partsByName() : null;
      const ed = editorFor(tab, item, parts);
      box.innerHTML = `<h2>${esc(cap(r.one))}: ${esc(item.name ?? "")}</h2>
        <form id="pr-edit-form">${ed.html}
          ${item.builtin ? `<p class="muted small">Built in: the server keeps it as shipped. Use “Add…” to start a copy from it.</p>` : ""}
          <div class="form-row"><button class="primary" type="submit"${item.builtin ? " disabled" : ""}>Save changes</button>
          <button type="button" id="pr-delete"${item.builtin ? " disabled" : ""}>Delete this ${esc(r.one)}</button></div></form>`;
      ed.after?.(box);
      box.querySelector("#pr-edit-form").addEventListener("submit", async (ev) => {
        ev.preventDefault();
        try {
          const path = `${r.path}/${encodeURIComponent(id)}`;
          if (tab === "vehicles") {
            await api.patch(path, { json: ed.read(ev.target, item) });
          } else if (tab === "batteries") {
            await api.put(path, { json: ed.read(ev.target) });
          } else {
            const body = await ed.read(ev.target);
            const q = body.name && body.name !== item.name ? `?name=${encodeURIComponent(body.name)}` : "";
            await api.put(path + q, { json: body.document });
          }
          await refreshList();
          await edit(id);
          flash(box, "saved");
        } catch (err) {
          showError(err, `saving ${r.one} ${item.name ?? id}`);
        }
      });
      box.querySelector("#pr-delete").addEventListener("click", async () => {
        if (!confirm(`Delete ${item.name ?? `#${id}`}?`)) return;
        try {
          await api.del(`${r.path}/${encodeURIComponent(id)}`);
          box.innerHTML = `<p class="muted">Deleted ${esc(item.name ?? id)}.</p>`;
          await refreshList();
        } catch (err) {
          showError(err, `deleting ${r.one} ${item.name ?? id}`);
        }
      });
    } catch (err) {
      showError(err, `opening ${r.one} #${id}`);
    }
  }

  async function create() {
    const r = RESOURCES[state.tab];
    const tab = state.tab;
    const box = $("#pr-editor");
    if (tab === "vehicles") {
      // Start from the first stored vehicle (e.g. the built-in one's margins), never from nothing.
      const first = api.items(await api.get(r.path + LIST))[0];
      const template = first ? await api.get(`${r.path}/${encodeURIComponent(first.id)}`) : {};
      const ed = vehicleEditor({ ...template, name: "", description: "" }, await partsByName(), "new");
      box.innerHTML = `<h2>New vehicle</h2><form id="pr-new-form">${ed.html}
        <button class="primary" type="submit">Add this vehicle</button></form>`;
      box.querySelector("#pr-new-form").addEventListener("submit", async (ev) => {
        ev.preventDefault();
        try {
          const body = ed.read(ev.target, null);
          const created = await api.post(r.path, { json: body });
          await refreshList();
          if (created?.id !== undefined) await edit(created.id);
        } catch (err) {
          showError(err, "adding a vehicle");
        }
      });
      return;
    }
    // Batteries and power models come from a fit or a training run (below), or as a file.
    const how = tab === "batteries" ? "fit-battery --json" : "train-power --out";
    box.innerHTML = `<h2>Add a ${esc(r.one)}</h2><form id="pr-new-form">
      ${simpleField({ key: "name", label: "name (empty: the file's own)", kind: "text" }, "", "new")}
      <div class="field"><label for="new-file">file written by <code>flightmargin ${how}</code> *</label><input type="file" id="new-file" accept=".json,application/json" required></div>
      <p class="muted small">Or make one from measurements with the form below.</p>
      <button class="primary" type="submit">Add this ${esc(r.one)}</button></form>`;
    box.querySelector("#pr-new-form").addEventListener("submit", async (ev) => {
      ev.preventDefault();
      try {
        const file = ev.target.querySelector("#new-file").files[0];
        if (!file) throw new Error("choose a file");
        const document = await readJsonFile(file);
        const name = ev.target.querySelector("#new-name").value.trim();
        if (name && tab === "batteries") document.name = name;
        const q = name && tab === "power-models" ? `?name=${encodeURIComponent(name)}` : "";
        const created = await api.post(r.path + q, { json: document });
        await refreshList();
        if (created?.id !== undefined) await edit(created.id);
      } catch (err) {
        showError(err, `adding a ${r.one}`);
      }
    });
  }

  async function renderJobForm() {
    const r = RESOURCES[state.tab];
    const box = $("#pr-job");
    if (!r.job) {
      box.hidden = true;
      return;
    }
    box.hidden = false;
    const { fields } = await oas.bodyFields(r.job.path, "post");
    box.innerHTML = `<h2>${esc(r.job.title)}</h2>
      ${fields.length ? "" : `<p class="muted">The server does not publish <code>POST ${esc(r.job.path)}</code>.</p>`}
      <form id="pr-job-form"><div class="form-row">${fields.map((f) => fieldHtml(f, f.default, 5, "job")).join("")}
        <button class="primary" type="submit" ${fields.length ? "" : "disabled"}>Start</button></div></form>
      <div id="pr-job-status" style="margin-top:0.7rem"></div>`;
    box.querySelector("#pr-job-form").addEventListener("submit", async (ev) => {
      ev.preventDefault();
      try {
        const job = await api.post(r.job.path, { form: readMultipart(ev.target, fields) });
        follow(job.id ?? job.job_id, r);
      } catch (err) {
        showError(err, `starting: ${r.job.title.toLowerCase()}`);
      }
    });
  }

  function follow(jobId, r) {
    const box = $("#pr-job-status");
    box.innerHTML = `<div class="progress" id="job-progress" role="progressbar" aria-valuemin="0" aria-valuemax="100" aria-valuenow="0" data-fraction="0">
        <div class="bar"></div></div>
      <div class="small" id="job-text" style="margin-top:0.3rem">job ${esc(jobId)}: queued</div>
      <button type="button" id="job-cancel" style="margin-top:0.4rem">Cancel</button>`;
    box.querySelector("#job-cancel").addEventListener("click", async () => {
      try {
        const cancelPath = await oas.findPath("/api/jobs/", "/cancel", "post");
        if (cancelPath) await api.post(`/api/jobs/${encodeURIComponent(jobId)}/cancel`);
        else await api.del(`/api/jobs/${encodeURIComponent(jobId)}`);
      } catch (err) {
        showError(err, `cancelling job ${jobId}`);
      }
    });
    const started = performance.now();
    const tick = async () => {
      if (!state.alive) return;
      let job;
      try {
        job = await api.get(`/api/jobs/${encodeURIComponent(jobId)}`);
      } catch (err) {
        showError(err, `following job ${jobId}`);
        return;
      }
      renderJob(box, job, (performance.now() - started) / 1000, r);
      if (["queued", "running"].includes(job.state)) {
        const t = setTimeout(tick, POLL_MS);
        state.timers.add(t);
      } else if (job.state === "succeeded") {
        await refreshList();
      }
    };
    tick();
  }

  el.querySelectorAll("[data-tab]").forEach((b) => b.addEventListener("click", () => show(b.dataset.tab)));
  $("#pr-new").addEventListener("click", () => create().catch((err) => showError(err, "new profile")));
  await show(state.tab);
  return () => {
    state.alive = false;
    state.timers.forEach(clearTimeout);
  };
}

export function jobFraction(job) {
  if (job.state === "succeeded") return 1; // finished, whatever the last progress write said
  const p = job.progress ?? {};
  if (isNum(p.fraction)) return Math.max(0, Math.min(1, p.fraction));
  if (isNum(p.iteration) && isNum(p.n_iterations) && p.n_iterations > 0) return Math.min(1, p.iteration / p.n_iterations);
  return job.state === "succeeded" ? 1 : 0;
}

function renderJob(box, job, elapsedS, r) {
  const f = jobFraction(job);
  const bar = box.querySelector("#job-progress");
  bar.dataset.fraction = String(f);
  bar.setAttribute("aria-valuenow", String(Math.round(f * 100)));
  bar.classList.toggle("done", job.state === "succeeded");
  bar.classList.toggle("failed", job.state === "failed" || job.state === "cancelled");
  bar.querySelector(".bar").style.width = `${(f * 100).toFixed(1)}%`;
  const p = job.progress ?? {};
  const parts = [`job ${job.id}: ${job.state}`, `${(f * 100).toFixed(0)} %`];
  if (p.stage) parts.push(p.stage);
  if (isNum(p.subsystem)) parts.push(`subsystem ${p.subsystem} of 2`);
  if (isNum(p.iteration)) parts.push(`PSO iteration ${p.iteration}${isNum(p.n_iterations) ? ` / ${p.n_iterations}` : ""}`);
  if (isNum(p.best_cost)) parts.push(`best cost ${p.best_cost.toPrecision(4)}`);
  if (isNum(p.best_clusters)) parts.push(`${p.best_clusters} clusters`);
  parts.push(`elapsed ${mmss(elapsedS)}`);
  let text = parts.join(" · ");
  if (job.state === "failed") text += ` — ${job.error ?? "no reason given"}`;
  const res = job.result ?? {};
  if (job.state === "succeeded" && res[r.job.resultKey] !== undefined) text += ` — stored as #${res[r.job.resultKey]}`;
  box.querySelector("#job-text").textContent = text;
  box.querySelector("#job-text").dataset.state = job.state;
  box.querySelector("#job-cancel").hidden = !["queued", "running"].includes(job.state);
}




function cell(name, value) {
  if (value === null || value === undefined) return DASH;
  if (typeof value === "object") return JSON.stringify(value).slice(0, 60);
  return isNum(value) ? withUnit(name, value) : String(value);
}

function fieldHtml(f, value, rows = 5, prefix = "f") {
  const id = `${prefix}-${f.name}`;
  const unit = unitOf(f.name);
  const help = f.description ? ` title="${esc(f.description)}"` : "";
  const req = f.required ? " required" : "";
  let input;
  if (f.kind === "file") input = `<input type="file" id="${id}" name="${esc(f.name)}"${req}>`;
  else if (f.kind === "files") input = `<input type="file" id="${id}" name="${esc(f.name)}" multiple${req}>`;
  else if (f.kind === "boolean") input = `<input type="checkbox" id="${id}" name="${esc(f.name)}"${value ? " checked" : ""}>`;
  else if (f.kind === "json") input = `<textarea id="${id}" name="${esc(f.name)}" rows="${rows}">${value === undefined || value === null ? "" : esc(JSON.stringify(value, null, 1))}</textarea>`;
  else if (f.enum) input = `<select id="${id}" name="${esc(f.name)}">${f.enum.map((o) => `<option${o === value ? " selected" : ""}>${esc(o)}</option>`).join("")}</select>`;
  else {
    const type = f.kind === "number" || f.kind === "integer" ? "number" : "text";
    const step = f.kind === "integer" ? "1" : "any";
    input = `<input type="${type}" ${type === "number" ? `step="${step}"` : ""} id="${id}" name="${esc(f.name)}" value="${value === undefined || value === null ? "" : esc(value)}"${req}>`;
  }
  // The field's own name (units in names); pydantic's titles ("Maf Window", "MarginPatch") hide them.
  const title = f.name === "document" ? f.title : f.name;
  return `<div class="field"${help}><label for="${id}">${esc(title)}${f.required ? " *" : ""}${f.description ? ` <span class="muted">(${esc(f.description)})</span>` : ""}</label>${input}${unit && unit !== "fraction 0-1" && !["file", "files", "json"].includes(f.kind) ? `<span class="unit">${esc(unit)}</span>` : ""}</div>`;
}


/** A multipart body: files as files, everything else as text fields (the server parses). */
function readMultipart(form, fields) {
  const data = new FormData();
  for (const f of fields) {
    const input = form.elements[f.name];
    if (!input) continue;
    if (f.kind === "file" || f.kind === "files") {
      for (const file of input.files) data.append(f.name, file, file.name);
    } else if (f.kind === "boolean") {
      data.append(f.name, input.checked ? "true" : "false");
    } else if (input.value !== "") {
      data.append(f.name, input.value);
    }
  }
  return data;
}

function flash(box, text) {
  const s = document.createElement("span");
  s.className = "badge go";
  s.textContent = text;
  box.prepend(s);
  setTimeout(() => s.remove(), 2500);
}

function cap(text) {
  return text.charAt(0).toUpperCase() + text.slice(1);
}
