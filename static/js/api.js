// HTTP helpers shared by the pages: bearer token, JSON, and readable errors.

export const TOKEN_KEY = "pedsafe.token";

export function getToken() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function setToken(token) {
  if (token) sessionStorage.setItem(TOKEN_KEY, token);
  else sessionStorage.removeItem(TOKEN_KEY);
}

/** An HTTP error with the server's reason and, for 422, the fields it names. */
export class ApiError extends Error {
  constructor(status, message, fields = {}) {
    super(message);
    this.status = status;
    this.fields = fields; // {fieldName: message}
  }
}

/**
 * Turn FastAPI's error body into {message, fields}.
 * Handles pydantic lists ({detail: [{loc, msg}]}), plain strings ("age: must be ..."),
 * and objects ({detail: {field, message}}).
 */
export function parseError(status, body) {
  const fields = {};
  let message = `HTTP ${status}`;
  const detail = body && typeof body === "object" ? body.detail : body;
  if (Array.isArray(detail)) {
    const parts = [];
    for (const d of detail) {
      const loc = Array.isArray(d.loc) ? d.loc.filter((x) => x !== "body" && x !== "query") : [];
      const name = loc.length ? String(loc[loc.length - 1]) : "";
      const msg = d.msg || String(d);
      if (name && !(name in fields)) fields[name] = msg;
      parts.push(name ? `${loc.join(".")}: ${msg}` : msg);
    }
    message = parts.join("; ") || message;
  } else if (typeof detail === "string") {
    message = detail;
    const m = /^([A-Za-z_][\w.]*):\s*(.+)$/.exec(detail);
    if (m && status === 422) fields[m[1].split(".")[0]] = m[2];
  } else if (detail && typeof detail === "object") {
    message = detail.message || detail.reason || JSON.stringify(detail);
    if (detail.field) fields[detail.field] = message;
  }
  return { message, fields };
}

/** fetch JSON; throws ApiError on non-2xx. ``opts.token`` overrides the stored token. */
export async function api(method, path, body, opts = {}) {
  const headers = { Accept: "application/json" };
  const token = opts.token !== undefined ? opts.token : getToken();
  if (token && opts.auth !== false) headers.Authorization = `Bearer ${token}`;
  const init = { method, headers };
  if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  let resp;
  try {
    resp = await fetch(path, init);
  } catch (err) {
    throw new ApiError(0, `Cannot reach the server (${err.message})`);
  }
  const text = await resp.text();
  let data = null;
  if (text) {
    try { data = JSON.parse(text); } catch { data = text; }
  }
  if (!resp.ok) {
    const { message, fields } = parseError(resp.status, data);
    throw new ApiError(resp.status, message, fields);
  }
  return data;
}

/** ws:// or wss:// URL for a path on this origin. */
export function wsUrl(path) {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${location.host}${path}`;
}

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = v;
    else if (k.startsWith("on") && typeof v === "function") node.addEventListener(k.slice(2), v);
    else if (v === true) node.setAttribute(k, "");
    else node.setAttribute(k, String(v));
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

export function fmt(x, digits = 2) {
  if (x === null || x === undefined || Number.isNaN(x)) return "—";
  if (x === Infinity) return "∞";
  if (typeof x !== "number") return String(x);
  return x.toFixed(digits);
}

export function showStatus(node, message, kind = "info") {
  node.textContent = message || "";
  node.className = `status ${kind}`;
}
