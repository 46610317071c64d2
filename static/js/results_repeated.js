// The per-participant view of the results page: medians per variant, paired tests with
// Holm-adjusted p and bootstrap CIs, Friedman, the 2×2 factorial model, order effects
// and reliability, all from GET /api/results → analysis (app.analysis.analyze).
// Undefined statistics show their reason, never an error.

import { el, fmt } from "./api.js";

const $ = (id) => document.getElementById(id);

export function pfmt(p) {
  if (p === null || p === undefined) return "—";
  return p < 0.001 ? "< 0.001" : p.toFixed(3);
}

function num(x, d = 3) { return x === null || x === undefined ? "—" : fmt(x, d); }
function ci(pair, d = 3) {
  return !pair || pair[0] === null || pair[1] === null ? "" : ` [${fmt(pair[0], d)}, ${fmt(pair[1], d)}]`;
}
function th(text, attrs = {}) { return el("th", { scope: "col", ...attrs }, text); }
function empty(n, text) { return el("tr", {}, el("td", { colspan: n, class: "reason" }, text)); }

export function renderRepeated(a) {
  const labels = Object.fromEntries(a.measures.map((m) => [m.key, m.label]));
  $("rm-notes").replaceChildren(...a.notes.map((n) => el("li", {}, n)),
    el("li", {}, `${a.participants.length} participants; variants ${a.variants.join(", ") || "none"}.`));
  renderAgg(a, labels);
  renderPaired(a, labels);
  renderFriedman(a, labels);
  renderFactorial(a, labels);
  renderOrder(a, labels);
  renderReliability(a, labels);
}

function renderAgg(a, labels) {
  const head = el("tr", {}, th("Measure"), th("Unit"), ...a.variants.map((v) => th(v, { class: "num" })));
  const body = a.measures.map((m) => el("tr", {}, el("th", { scope: "row" }, labels[m.key]), el("td", {}, m.unit),
    ...a.variants.map((v) => {
      const s = a.aggregates[m.key][v];
      return el("td", { class: "num" }, el("strong", {}, num(s.median)), el("div", { class: "reason" }, `n=${s.n}`));
    })));
  $("agg").replaceChildren(el("thead", {}, head),
    el("tbody", {}, ...(body.length ? body : [empty(2 + a.variants.length, "No finished trials yet.")])));
}

function renderPaired(a, labels) {
  const head = el("tr", {}, th("Measure"), th("Pair"), th("n", { class: "num" }), th("Δ [95 % CI]", { class: "num" }),
    th("W", { class: "num" }), th("p", { class: "num" }), th("p Holm", { class: "num" }),
    th("r_rb [95 % CI]", { class: "num" }), th("MDE", { class: "num" }), th("Note"));
  const rows = [];
  let last = null;
  for (const t of a.paired) {
    if (t.key !== last) {
      last = t.key;
      rows.push(el("tr", { class: "group" }, el("th", { scope: "rowgroup", colspan: 10 }, labels[t.key])));
    }
    const sig = t.p_holm !== null && t.p_holm < 0.05;
    rows.push(el("tr", { "data-key": t.key, "data-pair": `${t.a}-${t.b}` },
      el("th", { scope: "row" }, labels[t.key]), el("td", {}, `${t.a} → ${t.b}`),
      el("td", { class: "num" }, String(t.n)),
      el("td", { class: "num" }, num(t.median_diff), el("span", { class: "reason" }, ci(t.median_diff_ci))),
      el("td", { class: "num" }, num(t.W, 1)), el("td", { class: "num", title: t.method || "" }, pfmt(t.p)),
      el("td", { class: `num${sig ? " sig" : ""}` }, pfmt(t.p_holm)),
      el("td", { class: "num" }, num(t.r_rb, 2), el("span", { class: "reason" }, ci(t.r_rb_ci, 2))),
      el("td", { class: "num" }, num(t.mde)),
      el("td", { class: "reason" }, t.reason || t.ci_reason || t.method || "")));
  }
  $("paired").replaceChildren(el("thead", {}, head), el("tbody", {}, ...(rows.length ? rows : [empty(10, "No comparisons yet.")])));
}

function renderFriedman(a, labels) {
  const head = el("tr", {}, th("Measure"), th("n", { class: "num" }), th("χ²", { class: "num" }), th("p", { class: "num" }),
    th("p Holm", { class: "num" }), th("Kendall's W", { class: "num" }), th("Note"));
  const body = Object.entries(a.friedman).map(([k, f]) => el("tr", {}, el("th", { scope: "row" }, labels[k]),
    el("td", { class: "num" }, String(f.n)), el("td", { class: "num" }, num(f.chi2, 2)), el("td", { class: "num" }, pfmt(f.p)),
    el("td", { class: `num${f.p_holm !== null && f.p_holm < 0.05 ? " sig" : ""}` }, pfmt(f.p_holm)),
    el("td", { class: "num" }, num(f.kendall_w, 2)), el("td", { class: "reason" }, f.reason || "")));
  $("friedman").replaceChildren(el("thead", {}, head), el("tbody", {}, ...(body.length ? body : [empty(7, "No data yet.")])));
}

function renderFactorial(a, labels) {
  const head = el("tr", {}, th("Measure"), th("Term"), th("Estimate [95 % CI]", { class: "num" }), th("p", { class: "num" }),
    th("MDE", { class: "num" }), th("Model"));
  const rows = [];
  for (const [k, m] of Object.entries(a.factorial)) {
    if (!m.terms.length) {
      rows.push(el("tr", { "data-key": k }, el("th", { scope: "row" }, labels[k]), el("td", { colspan: 5, class: "reason" }, m.reason || "—")));
      continue;
    }
    m.terms.forEach((t, i) => rows.push(el("tr", { "data-key": k, "data-term": t.term },
      el("th", { scope: "row" }, i === 0 ? labels[k] : ""), el("td", {}, t.label),
      el("td", { class: "num" }, num(t.estimate), el("span", { class: "reason" }, ci([t.ci_low, t.ci_high]))),
      el("td", { class: `num${t.p !== null && t.p < 0.05 ? " sig" : ""}` }, pfmt(t.p)), el("td", { class: "num" }, num(t.mde)),
      el("td", { class: "reason" }, i === 0 ? `${m.model}; n=${m.n}` + (m.dropped_nonfinite ? `, ${m.dropped_nonfinite} non-finite left out` : "") : ""))));
  }
  $("factorial").replaceChildren(el("thead", {}, head), el("tbody", {}, ...(rows.length ? rows : [empty(6, "No data yet.")])));
}

function renderOrder(a, labels) {
  const head = el("tr", {}, th("Measure"), th("n", { class: "num" }), th("Position slope", { class: "num" }),
    th("p (position)", { class: "num" }), th("χ² preceding variant", { class: "num" }), th("p (preceding)", { class: "num" }), th("Note"));
  const body = Object.entries(a.order).map(([k, o]) => el("tr", {}, el("th", { scope: "row" }, labels[k]),
    el("td", { class: "num" }, o.n === undefined ? "—" : String(o.n)), el("td", { class: "num" }, num(o.position_slope)),
    el("td", { class: "num" }, pfmt(o.position_p)), el("td", { class: "num" }, num(o.previous_chi2, 2)),
    el("td", { class: "num" }, pfmt(o.previous_p)), el("td", { class: "reason" }, o.reason || "")));
  $("order").replaceChildren(el("thead", {}, head), el("tbody", {}, ...(body.length ? body : [empty(7, "No data yet.")])));
}

function renderReliability(a, labels) {
  const al = a.reliability.alpha;
  $("alpha-ci").replaceChildren("Cronbach's α over the four items: ",
    el("strong", {}, al.value === null ? "not defined" : al.value.toFixed(2)),
    al.ci && al.ci[0] !== null ? ` (95 % CI ${al.ci[0].toFixed(2)} to ${al.ci[1].toFixed(2)}, cluster bootstrap over participants)` : "",
    al.reason ? el("span", { class: "reason" }, ` — ${al.reason}`) : "");
  const rows = Object.entries(a.reliability.icc).map(([k, i]) => el("tr", {}, el("th", { scope: "row" }, labels[k]),
    el("td", { class: "num" }, num(i.icc, 2)), el("td", { class: "reason" }, i.reason || `${i.participants} participants, ${i.n} ratings`)));
  $("icc").replaceChildren(el("thead", {}, el("tr", {}, th("Rating"), th("ICC by participant", { class: "num" }), th("Note"))),
    el("tbody", {}, ...(rows.length ? rows : [empty(3, "No rated trials yet.")])));
}
