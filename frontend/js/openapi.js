// The server's own OpenAPI document (/openapi.json) tells the dashboard which methods a
// resource accepts (PUT or PATCH to edit) and which fields an upload form has, so the
// Profiles page is built from the contract the API publishes instead of a copy of it.

let specPromise = null;

export function spec() {
  if (!specPromise) {
    specPromise = fetch("/openapi.json", { headers: { Accept: "application/json" } })
      .then((r) => (r.ok ? r.json() : null))
      .catch(() => null);
  }
  return specPromise;
}

function deref(doc, schema) {
  let s = schema;
  for (let i = 0; s && s.$ref && i < 10; i++) {
    const path = s.$ref.replace(/^#\//, "").split("/");
    s = path.reduce((o, k) => (o ? o[k] : undefined), doc);
  }
  return s ?? {};
}

/** Does the API declare `method` on `path` (an OpenAPI path template)? */
export async function has(path, method) {
  const doc = await spec();
  return Boolean(doc?.paths?.[path]?.[method.toLowerCase()]);
}

/** The first of `methods` that the API declares on `path`, or null. */
export async function firstMethod(path, methods) {
  for (const m of methods) if (await has(path, m)) return m.toUpperCase();
  return null;
}

/** Find an operation by a path that ends with `suffix` and the method, e.g. ("/cancel", "post"). */
export async function findPath(prefix, suffix, method) {
  const doc = await spec();
  if (!doc?.paths) return null;
  return Object.keys(doc.paths).find((p) => p.startsWith(prefix) && p.endsWith(suffix) && doc.paths[p][method]) ?? null;
}

/**
 * Fields of a request body: [{name, kind, required, description, default, enum, minimum, maximum}]
 * with kind one of "file", "files", "number", "integer", "boolean", "string", "json".
 * Works for multipart/form-data and application/json bodies.
 */
export async function bodyFields(path, method) {
  const doc = await spec();
  const op = doc?.paths?.[path]?.[method.toLowerCase()];
  const content = op?.requestBody?.content ?? {};
  const media = content["multipart/form-data"] ?? content["application/json"] ?? Object.values(content)[0];
  if (!media) return { fields: [], multipart: false };
  const schema = deref(doc, media.schema);
  const required = new Set(schema.required ?? []);
  const fields = Object.entries(schema.properties ?? {}).map(([name, raw]) => {
    let p = deref(doc, raw);
    // Optional fields come as anyOf [X, null]
    if (p.anyOf) p = deref(doc, p.anyOf.find((a) => a.type !== "null") ?? p.anyOf[0]);
    let kind = "string";
    if (p.type === "string" && (p.format === "binary" || p.contentMediaType)) kind = "file";
    else if (p.type === "array") {
      const it = deref(doc, p.items ?? {});
      kind = it.type === "string" && (it.format === "binary" || it.contentMediaType) ? "files" : "json";
    } else if (p.type === "number") kind = "number";
    else if (p.type === "integer") kind = "integer";
    else if (p.type === "boolean") kind = "boolean";
    else if (p.type === "object" || p.properties) kind = "json";
    return {
      name, kind, required: required.has(name), description: raw.description ?? p.description ?? "",
      title: raw.title ?? p.title ?? name, default: raw.default ?? p.default, enum: p.enum,
      minimum: p.minimum ?? p.exclusiveMinimum, maximum: p.maximum ?? p.exclusiveMaximum,
    };
  });
  return { fields, multipart: Boolean(content["multipart/form-data"]) };
}

/** Names of the query parameters an operation declares. */
export async function queryParams(path, method) {
  const doc = await spec();
  const op = doc?.paths?.[path]?.[method.toLowerCase()];
  return (op?.parameters ?? []).filter((p) => p.in === "query").map((p) => p.name);
}
