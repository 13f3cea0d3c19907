// Error display. The API's error bodies say what is wrong and where; this shows that as given:
// the request, the status, and each problem with its location (file, item, field or the
// pydantic `loc` path). Nothing is swallowed: anything thrown in a view ends up here.

import { ApiError } from "./api.js";
import { esc } from "./format.js";

const box = () => document.getElementById("errors");

/** Turn a FastAPI / FlightMargin error body into [{what, where}] entries. */
export function problems(body) {
  if (body === null || body === undefined) return [];
  if (typeof body === "string") return [{ what: body, where: "" }];
  // The services layer's errors: {error, message, location: [file, item, field], detail, details: [...]}
  if (typeof body.message === "string" && Array.isArray(body.location)) {
    return [
      { what: body.message, where: body.location.join(", ") },
      ...(Array.isArray(body.details) ? body.details.flatMap((d) => problems(d)) : []),
    ];
  }
  // FastAPI may wrap that object in {"detail": {...}}
  if (body.detail && typeof body.detail === "object" && !Array.isArray(body.detail)) return problems(body.detail);
  const detail = body.detail ?? body.error ?? body.errors ?? body;
  if (typeof detail === "string") return [{ what: detail, where: whereOf(body) }];
  if (Array.isArray(detail)) return detail.flatMap((d) => problems(typeof d === "string" ? d : { ...d, detail: d.msg ?? d.message ?? d.detail }));
  if (typeof detail === "object") {
    const what = detail.message ?? detail.msg ?? detail.detail ?? JSON.stringify(detail);
    return [{ what: typeof what === "string" ? what : JSON.stringify(what), where: whereOf(detail) }];
  }
  return [{ what: String(detail), where: "" }];
}

function whereOf(obj) {
  if (!obj || typeof obj !== "object") return "";
  const parts = [];
  if (Array.isArray(obj.loc)) parts.push(obj.loc.join(" → "));
  for (const key of ["file", "filename", "item", "field", "line", "column", "where", "location"]) {
    if (obj[key] !== undefined && obj[key] !== null && typeof obj[key] !== "object") parts.push(`${key} ${obj[key]}`);
  }
  return parts.join(", ");
}

/** Show an error (ApiError or anything thrown); `context` says what the user was doing. */
export function showError(err, context = "") {
  console.error(context, err);
  const el = document.createElement("div");
  el.className = "error";
  el.dataset.status = err instanceof ApiError ? String(err.status) : "";
  let head;
  let list = [];
  if (err instanceof ApiError) {
    head = `${context ? context + ": " : ""}${err.method} ${err.path} failed with ${err.status || "no answer"} ${err.statusText}`;
    list = problems(err.body);
    if (err.status === 401 || err.status === 403) {
      list.push({ what: "Set this server's token with the “API token” button at the top (the operator's to change things, a viewer's to read).", where: "" });
    }
  } else {
    head = `${context ? context + ": " : ""}${err?.message ?? String(err)}`;
  }
  el.innerHTML = `<div class="what">${esc(head)}</div>` +
    (list.length ? `<ul>${list.map((p) => `<li>${esc(p.what)}${p.where ? ` <span class="where">(${esc(p.where)})</span>` : ""}</li>`).join("")}</ul>` : "") +
    `<button type="button" aria-label="dismiss">×</button>`;
  el.querySelector("button").addEventListener("click", () => el.remove());
  box().prepend(el);
  // Keep the last few only.
  while (box().children.length > 4) box().lastElementChild.remove();
  return el;
}

export function clearErrors() {
  box().replaceChildren();
}
