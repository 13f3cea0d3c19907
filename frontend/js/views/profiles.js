// Profiles: list and edit batteries, power models and vehicles; start a battery fit or a
// power-model training run and follow it with a progress bar driven by GET /api/jobs/{id}.
//
// The edit and job forms are built from the request schemas in the server's /openapi.json
// (see openapi.js), so a field the API adds shows up here without a copy of the contract.

import * as api from "../api.js";
import { showError } from "../errors.js";
import { DASH, esc, isNum, mmss, unitOf, withUnit } from "../format.js";
import * as oas from "../openapi.js";

const RESOURCES = {
  batteries: {
    title: "Batteries", path: "/api/batteries",
    columns: ["name", "capacity_ah", "nominal_voltage_v", "cells_series", "cells_parallel", "source"],
    job: { title: "Fit a battery from a pulse test", path: "/api/batteries/fit", resultKey: "battery_id" },
  },
  "power-models": {
    title: "Power models", path: "/api/power-models",
    columns: ["name", "source"],
    job: { title: "Train a power model from flight logs", path: "/api/power-models/train", resultKey: "power_model_id" },
  },
  vehicles: {
    title: "Vehicles", path: "/api/vehicles",
    columns: ["name", "battery_id", "power_model_id", "mass_kg", "rotors", "mavlink_url"],
    job: null,
  },
};

const POLL_MS = 400;

export async function mount(el) {
  el.innerHTML = `
    <h1>Profiles</h1>
    <div class="tabs" id="pr-tabs">
      ${Object.entries(RESOURCES).map(([k, r]) => `<button type="button" data-tab="${k}">${r.title}</button>`).join("")}
    </div>
    <div class="split">
      <div class="card"><h2 id="pr-list-title"></h2><div class="table-wrap"><table id="pr-list"></table></div>
        <div style="margin-top:0.6rem"><button type="button" id="pr-new">New…</button></div></div>
      <div class="card" id="pr-editor"><p class="muted">Pick a row to see and edit it.</p></div>
    </div>
    <div class="card" id="pr-job" style="margin-top:0.8rem"></div>`;
  const state = { tab: "batteries", timers: new Set(), alive: true };
  const $ = (s) => el.querySelector(s);

  async function show(tab) {
    state.tab = tab;
    el.querySelectorAll("[data-tab]").forEach((b) => b.classList.toggle("active", b.dataset.tab === tab));
    $("#pr-list-title").textContent = RESOURCES[tab].title;
    $("#pr-editor").innerHTML = `<p class="muted">Pick a row to see and edit it.</p>`;
    await Promise.all([refreshList(), renderJobForm()]);
  }

  async function refreshList() {
    const r = RESOURCES[state.tab];
    const table = $("#pr-list");
    try {
      const rows = api.items(await api.get(r.path));
      table.innerHTML = `<thead><tr><th class="r">id</th>${r.columns.slice(0).map((c) => `<th>${esc(label(c))}</th>`).join("")}<th></th></tr></thead>
        <tbody>${rows.map((row) => `<tr data-id="${esc(row.id)}">
          <td class="r num">${esc(row.id)}</td>
          ${r.columns.map((c) => `<td class="num">${esc(cell(c, row[c]))}</td>`).join("")}
          <td><button type="button" data-edit="${esc(row.id)}">Edit</button>${row.builtin ? ` <span class="badge none">built-in</span>` : ""}</td></tr>`).join("")}</tbody>`;
      table.querySelectorAll("[data-edit]").forEach((b) => b.addEventListener("click", () => edit(b.dataset.edit)));
    } catch (err) {
      table.innerHTML = "";
      showError(err, `listing ${r.title.toLowerCase()}`);
    }
  }

  async function edit(id) {
    const r = RESOURCES[state.tab];
    const box = $("#pr-editor");
    try {
      const item = await api.get(`${r.path}/${encodeURIComponent(id)}`);
      const method = await oas.firstMethod(`${r.path}/{id}`, ["patch", "put"]) ??
        (await oas.firstMethod(`${r.path}/{${singular(state.tab)}_id}`, ["patch", "put"]));
      const template = method ? await templatePath(r.path) : null;
      let { fields } = template ? await oas.bodyFields(template, method) : { fields: [] };
      // A PUT whose body is the whole stored document (batteries, power models): edit that
      // document as JSON; the server validates it as it validates an upload.
      const wholeDocument = method === "PUT" && !fields.length && item.document !== undefined;
      const nameInQuery = wholeDocument && (await oas.queryParams(template, "put")).includes("name");
      if (wholeDocument) {
        fields = [
          ...(nameInQuery ? [{ name: "name", kind: "string", required: false, title: "name" }] : []),
          { name: "document", kind: "json", required: true, title: "document (JSON, validated by the server)" },
        ];
      }
      box.innerHTML = `<h2>${esc(r.title.replace(/s$/, ""))} #${esc(item.id)} ${esc(item.name ?? "")}</h2>
        <form id="pr-edit-form">${fields.map((f) => fieldHtml(f, item[f.name], f.kind === "json" && wholeDocument ? 16 : 5)).join("") || `<p class="muted">This resource has no edit operation in the API.</p>`}
          ${item.builtin ? `<p class="muted small">Built in: the server keeps it as shipped. Use “New…” to start a copy from it.</p>` : ""}
          <div class="form-row">${fields.length ? `<button class="primary" type="submit"${item.builtin ? " disabled" : ""}>Save (${method})</button>` : ""}
          <button type="button" id="pr-delete"${item.builtin ? " disabled" : ""}>Delete</button></div></form>
        ${wholeDocument ? "" : `<h3>As stored</h3><textarea rows="12" readonly>${esc(JSON.stringify(item, null, 1))}</textarea>`}`;
      box.querySelector("#pr-edit-form").addEventListener("submit", async (ev) => {
        ev.preventDefault();
        try {
          const path = `${r.path}/${encodeURIComponent(id)}`;
          if (wholeDocument) {
            const body = readForm(ev.target, fields, null);
            const q = nameInQuery && body.name && body.name !== item.name ? `?name=${encodeURIComponent(body.name)}` : "";
            await api.put(path + q, { json: body.document });
          } else {
            const body = readForm(ev.target, fields, method === "PATCH" ? item : null);
            await api.request(method, path, { json: body });
          }
          await refreshList();
          await edit(id);
          flash(box, "saved");
        } catch (err) {
          showError(err, `saving ${r.title.toLowerCase()} #${id}`);
        }
      });
      box.querySelector("#pr-delete").addEventListener("click", async () => {
        if (!confirm(`Delete ${item.name ?? `#${id}`}?`)) return;
        try {
          await api.del(`${r.path}/${encodeURIComponent(id)}`);
          box.innerHTML = `<p class="muted">Deleted #${esc(id)}.</p>`;
          await refreshList();
        } catch (err) {
          showError(err, `deleting ${r.title.toLowerCase()} #${id}`);
        }
      });
    } catch (err) {
      showError(err, `opening ${r.title.toLowerCase()} #${id}`);
    }
  }

  async function create() {
    const r = RESOURCES[state.tab];
    const box = $("#pr-editor");
    let { fields, multipart } = await oas.bodyFields(r.path, "post");
    const wholeDocument = !fields.length && (await oas.has(r.path, "post"));
    if (wholeDocument) {
      // The body is the document itself (as fit-battery --json / train-power --out write it).
      fields = [{ name: "document", kind: "json", required: true, title: "document (JSON, as the CLI writes it)" }];
    } else if (!fields.length) {
      box.innerHTML = `<p class="muted">The API offers no create operation for ${esc(r.title.toLowerCase())}.</p>`;
      return;
    }
    // Start from the first stored one (e.g. the built-in vehicle's margins), never from nothing.
    const template = api.items(await api.get(r.path))[0] ?? {};
    const start = (f) => (f.default !== undefined ? f.default : f.name === "name" || f.kind === "file" ? undefined : template[f.name]);
    box.innerHTML = `<h2>New ${esc(r.title.replace(/s$/, "").toLowerCase())}</h2><form id="pr-new-form">
      ${fields.map((f) => fieldHtml(f, start(f), 5, "new")).join("")}<button class="primary" type="submit">Create</button></form>`;
    box.querySelector("#pr-new-form").addEventListener("submit", async (ev) => {
      ev.preventDefault();
      try {
        const created = wholeDocument
          ? await api.post(r.path, { json: readForm(ev.target, fields, null).document })
          : multipart
            ? await api.post(r.path, { form: readMultipart(ev.target, fields) })
            : await api.post(r.path, { json: readForm(ev.target, fields, null) });
        await refreshList();
        if (created?.id !== undefined) await edit(created.id);
      } catch (err) {
        showError(err, `creating a ${r.title.replace(/s$/, "").toLowerCase()}`);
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

async function templatePath(prefix) {
  const doc = await oas.spec();
  return Object.keys(doc?.paths ?? {}).find((p) => p.startsWith(`${prefix}/{`) && p.split("/").length === prefix.split("/").length + 1) ?? null;
}

function singular(tab) {
  return { batteries: "battery", "power-models": "power_model", vehicles: "vehicle" }[tab];
}

function label(name) {
  const unit = unitOf(name);
  return unit && unit !== "fraction 0-1" ? `${name} (${unit})` : name;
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

/** A JSON body from a form; with `original`, only the fields that changed (PATCH). */
function readForm(form, fields, original) {
  const body = {};
  for (const f of fields) {
    const input = form.elements[f.name];
    if (!input || f.kind === "file" || f.kind === "files") continue;
    let v;
    if (f.kind === "boolean") v = input.checked;
    else if (input.value === "") v = null;
    else if (f.kind === "number" || f.kind === "integer") v = Number(input.value);
    else if (f.kind === "json") {
      try {
        v = JSON.parse(input.value);
      } catch (err) {
        throw new Error(`${f.name}: not valid JSON (${err.message})`);
      }
    } else v = input.value;
    if (v === null && !f.required && original === null) continue;
    // Unchanged (an empty box is unchanged for a field stored as "" or null).
    const was = original ? original[f.name] : undefined;
    if (original && (JSON.stringify(was) === JSON.stringify(v) || (v === null && (was === "" || was === null)))) continue;
    body[f.name] = v;
  }
  return body;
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
