// The REST client. Every call goes through `request`, which turns a non-2xx answer into an
// ApiError carrying the method, the path, the status and the server's own description of what
// is wrong and where (file, item, field), so errors.js can show it as the server said it.

const TOKEN_KEY = "flightmargin.token";

export class ApiError extends Error {
  constructor({ method, path, status, statusText, body }) {
    super(`${method} ${path}: ${status} ${statusText}`);
    this.method = method;
    this.path = path;
    this.status = status;
    this.statusText = statusText;
    this.body = body;
  }
}

/** The API token (FLIGHTMARGIN_API_TOKEN, or the read-only FLIGHTMARGIN_VIEWER_TOKEN on the
 * server), kept in this browser only and sent with every request: with a token set, the server
 * answers reads only to those who hold one. */
export function getToken() {
  return localStorage.getItem(TOKEN_KEY) || "";
}
export function setToken(token) {
  if (token) localStorage.setItem(TOKEN_KEY, token);
  else localStorage.removeItem(TOKEN_KEY);
}

/**
 * request("POST", "/api/missions", { form }) or request("GET", "/api/vehicles").
 * `json` is sent as application/json, `form` (a FormData) as multipart.
 */
export async function request(method, path, { json, form, signal } = {}) {
  const headers = { Accept: "application/json" };
  const token = getToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  let body;
  if (json !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(json);
  } else if (form !== undefined) {
    body = form; // the browser sets the multipart boundary
  }
  let response;
  try {
    response = await fetch(path, { method, headers, body, signal });
  } catch (err) {
    if (err.name === "AbortError") throw err;
    throw new ApiError({ method, path, status: 0, statusText: "no answer from the server", body: { detail: String(err.message || err) } });
  }
  const text = await response.text();
  let data = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = { detail: text.slice(0, 500) };
    }
  }
  if (!response.ok) {
    throw new ApiError({ method, path, status: response.status, statusText: response.statusText, body: data });
  }
  return data;
}

export const get = (path, opts) => request("GET", path, opts);
export const post = (path, opts) => request("POST", path, opts);
export const put = (path, opts) => request("PUT", path, opts);
export const patch = (path, opts) => request("PATCH", path, opts);
export const del = (path, opts) => request("DELETE", path, opts);

/** A list endpoint may answer a bare array or {items: [...]}: give the array. */
export function items(data) {
  if (Array.isArray(data)) return data;
  if (data && Array.isArray(data.items)) return data.items;
  return [];
}

/** ws://host/path for a path on this server (the dashboard is served by the API itself). */
export function wsUrl(path) {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  // a browser cannot put a header on a WebSocket: the token goes as a query parameter
  const token = getToken();
  const query = token ? `${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : "";
  return `${proto}//${location.host}${path}${query}`;
}
