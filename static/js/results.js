// Results page. Default view: the per-participant analysis (results_repeated.js) with its
// figures; one click away, the paper's pooled Table II, figures, α, item correlations and
// per-variant summaries. CSV/PNG/PDF/analysis downloads. All endpoints need the
// experimenter token, so images and files are fetched with it and shown through object URLs.

import { api, ApiError, el, fmt, getToken, setToken, showStatus } from "./api.js";
import { pfmt, renderRepeated } from "./results_repeated.js";

const $ = (id) => document.getElementById(id);
const urls = [];
// Leave out simulated trials? null until the server's default for this study is known.
let excludeSim = null;
const simQuery = () => (excludeSim === null ? "" : `&exclude_simulated=${excludeSim}`);

document.addEventListener("DOMContentLoaded", async () => {
  $("login-form").addEventListener("submit", onLogin);
  $("reload").addEventListener("click", load);
  $("exclude-sim").addEventListener("change", () => { excludeSim = $("exclude-sim").checked; load(); });
  $("dl-csv").addEventListener("click", () => download("/api/export/trials.csv", "pedsafe-trials.csv"));
  for (const b of document.querySelectorAll("[data-export]")) {
    // The analysis of the trials shown: the page's choice about simulated trials goes along.
    b.addEventListener("click", () => download(`/api/export/analysis.${b.dataset.export}${excludeSim === null ? "" : `?exclude_simulated=${excludeSim}`}`,
                                               `pedsafe-analysis.${b.dataset.export}`));
  }
  $("tab-repeated").addEventListener("click", () => selectView("repeated"));
  $("tab-paper").addEventListener("click", () => selectView("paper"));
  for (const b of document.querySelectorAll("[data-dl]")) {
    b.addEventListener("click", () => download(`/api/results/figure.${b.dataset.fmt}?keys=${b.dataset.dl}${simQuery()}`, `pedsafe-${b.dataset.dl}.${b.dataset.fmt}`));
  }
  if (getToken()) await load(); else showLogin();
});

function selectView(name) {
  for (const v of ["repeated", "paper"]) {
    $(`view-${v}`).hidden = v !== name;
    $(`tab-${v}`).setAttribute("aria-selected", String(v === name));
  }
}

function showLogin(msg) {
  $("results").hidden = true;
  $("login-panel").hidden = false;
  if (msg) showStatus($("login-status"), msg, "error");
  $("password").focus();
}

async function onLogin(ev) {
  ev.preventDefault();
  try {
    const out = await api("POST", "/api/login", { password: $("password").value }, { auth: false });
    setToken(out.token);
    $("password").value = "";
    await load();
  } catch (err) {
    showStatus($("login-status"), err.status === 401 ? "Wrong password." : err.message, "error");
  }
}

async function fetchBlob(path) {
  const resp = await fetch(path, { headers: { Authorization: `Bearer ${getToken()}` } });
  if (!resp.ok) throw new ApiError(resp.status, `HTTP ${resp.status} for ${path}`);
  return resp.blob();
}

async function download(path, name) {
  try {
    const url = URL.createObjectURL(await fetchBlob(path));
    const a = el("a", { href: url, download: name });
    document.body.append(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  } catch (err) { showStatus($("status"), err.message, "error"); }
}

async function load() {
  let res;
  // The models take seconds on a study's worth of trials; say so instead of looking stuck.
  showStatus($("status"), "Computing the analysis…", "info");
  try {
    res = await api("GET", `/api/results${excludeSim === null ? "" : `?exclude_simulated=${excludeSim}`}`);
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) { setToken(null); showLogin("Log in to see the results."); return; }
    $("results").hidden = false;
    showStatus($("status"), err.message, "error");
    return;
  }
  $("login-panel").hidden = true;
  $("results").hidden = false;
  renderProvenance(res);
  const c = res.counts;
  const states = Object.entries(c.by_state).map(([s, n]) => `${n} ${s}`).join(", ") || "none";
  $("counts").textContent = `${c.trials} trials (${states}); ${c.rated_complete} rated trials with all four items.` +
    (res.blinded ? " The study is blinded: results are grouped by letter code; the 2×2 model and Table II need unblinding." : "");
  renderRepeated(res.analysis);
  renderTable2(res);
  renderAlpha(res);
  renderCorr(res);
  renderSummaries(res);
  await Promise.all([showFigure("fig-metrics", "/api/results/figure.svg?keys=metrics"),
    showFigure("fig-ratings", "/api/results/figure.svg?keys=ratings"),
    ...["participants", "interaction", "likert"].map((k) => showFigure(`fig-${k}`, `/api/results/figure/${k}.svg`))]);
  showStatus($("status"), `Updated ${new Date().toLocaleTimeString()}.`, "ok");
}

// What the trials are, said as it is: simulated participants (pedsafe demo), people who
// rated a simulated robot (the simulator or the emulator), or people with the robot.
function renderProvenance(res) {
  const p = res.provenance;
  excludeSim = p.exclude_simulated;
  $("exclude-sim").checked = p.exclude_simulated;
  $("exclude-sim-row").hidden = !(p.simulated_people || p.simulated_robot);
  $("exclude-sim-default").textContent = p.default_exclude ? "(default for a study with the real robot)" : "(default: off for a simulated study)";
  const parts = [];
  if (p.simulated_people) parts.push(`${p.simulated_people} trial${p.simulated_people === 1 ? "" : "s"} of a SIMULATED campaign (simulated participants and ratings, not from people)`);
  if (p.simulated_robot) parts.push(`${p.simulated_robot} trial${p.simulated_robot === 1 ? "" : "s"} rated by people against a SIMULATED robot (the simulator or pedsafe emulate)`);
  const shown = res.simulated && !p.exclude_simulated;
  $("sim-badge").hidden = !shown;
  $("sim-note").hidden = !parts.length;
  $("sim-note").className = `status ${shown ? "error" : "info"}`;
  $("sim-note").textContent = parts.length ? `${parts.join("; ")}${p.real ? `; ${p.real} with the real robot` : ""}. ` +
    (p.exclude_simulated ? "The simulated ones are left out of the statistics below." : "They are included in the statistics below.") : "";
}

async function showFigure(id, path) {
  const img = $(id);
  const note = $(`${id}-note`);
  if (!img.dataset.url) note.textContent = "Rendering the figure…";
  try {
    const url = URL.createObjectURL(await fetchBlob(`${path}${path.includes("?") ? simQuery() : simQuery().replace("&", "?")}`));
    urls.push(url);
    const old = img.dataset.url;
    await new Promise((resolve) => { img.onload = resolve; img.onerror = resolve; img.src = url; });
    img.dataset.url = url;
    img.hidden = false;
    note.textContent = "";
    if (old) URL.revokeObjectURL(old);
  } catch (err) {
    note.textContent = `The figure could not be rendered: ${err.message}`;
  }
}

function renderTable2(res) {
  const t2 = res.table2;
  const head1 = el("tr", {}, el("th", { scope: "col", rowspan: 2 }, "Measure"),
    ...t2.comparisons.map((c) => el("th", { scope: "colgroup", colspan: 5, style: "text-align:center" }, c)));
  const head2 = el("tr", {}, ...t2.comparisons.flatMap(() => [el("th", { scope: "col", class: "num" }, "medians"),
    el("th", { scope: "col", class: "num" }, "r", el("sub", {}, "rb")), el("th", { scope: "col", class: "num" }, "p"),
    el("th", { scope: "col", class: "num" }, "U"), el("th", { scope: "col", class: "num" }, "n")]));
  const rows = [];
  let lastKind = null;
  for (const r of t2.rows) {
    if (r.kind !== lastKind) {
      lastKind = r.kind;
      rows.push(el("tr", {}, el("th", { scope: "rowgroup", colspan: 1 + 5 * t2.comparisons.length },
        r.kind === "rating" ? "Subjective ratings (1–5)" : "Objective metrics")));
    }
    const cells = t2.comparisons.flatMap((c) => {
      const x = r.cells[c];
      const [va, vb] = c.split(" vs ");
      const med = (v) => { const s = (res.summaries[v] || {})[r.key]; return s && s.median !== null ? fmt(s.median) : "—"; };
      const medians = el("td", { class: "num", style: "white-space:nowrap" }, `${med(va)} / ${med(vb)}`);
      if (x.p === null) return [medians, el("td", { colspan: 4, class: "reason" }, x.reason || "—")];
      return [medians,
        el("td", { class: "num" }, fmt(x.r_rb, 2)),
        el("td", { class: `num${x.p < 0.05 ? " sig" : ""}`, title: x.method }, pfmt(x.p)),
        el("td", { class: "num" }, fmt(x.U, 1)),
        el("td", { class: "num" }, `${x.n_a} / ${x.n_b}`)];
    });
    rows.push(el("tr", {}, el("th", { scope: "row" }, r.label), ...cells));
  }
  $("table2").replaceChildren(el("caption", { class: "visually-hidden" }, "Mann–Whitney comparisons SFM vs PSFM and TSFM vs PTSFM"),
    el("thead", {}, head1, head2), el("tbody", {}, ...rows));
  $("convention").textContent = `${t2.label ? `Trials pooled, ${t2.label}. ` : ""}${t2.convention} Medians: first / second variant, all trials pooled. Bold: p < 0.05 (unadjusted, as in the paper).`;
}

function renderAlpha(res) {
  const a = res.cronbach_alpha;
  $("alpha").replaceChildren(
    "Cronbach's α over the four items: ",
    el("strong", {}, a.value === null ? "not defined" : a.value.toFixed(2)),
    ` (n = ${a.n} rated trials, k = ${a.k} items)`,
    a.reason ? el("span", { class: "reason" }, ` — ${a.reason}`) : "");
}

function renderCorr(res) {
  const c = res.correlations;
  const label = (k) => res.labels[k] || k;
  const head = el("tr", {}, el("th", { scope: "col" }, "Pearson r \\ Spearman ρ"), ...c.items.map((k) => el("th", { scope: "col", class: "num" }, label(k))));
  const body = c.items.map((a, i) => el("tr", {}, el("th", { scope: "row" }, label(a)),
    ...c.items.map((b, j) => {
      if (i === j) return el("td", { class: "num" }, "1");
      const v = i < j ? c.pearson[i][j] : c.spearman[i][j];
      return el("td", { class: "num", title: i < j ? "Pearson" : "Spearman" }, v === null ? "—" : v.toFixed(2));
    })));
  const reasons = c.pairs.filter((p) => p.reason).map((p) => `${p.a}–${p.b}: ${p.reason}`);
  $("corr").replaceChildren(el("caption", { class: "reason", style: "caption-side: bottom; text-align: left; padding-top: 6px" },
    "Above the diagonal: Pearson r; below: Spearman ρ." + (reasons.length ? ` Undefined: ${reasons.join("; ")}.` : "")),
    el("thead", {}, head), el("tbody", {}, ...body));
}

function renderSummaries(res) {
  const keys = [...res.metrics, ...res.ratings];
  const head = el("tr", {}, el("th", { scope: "col" }, "Variant"), ...keys.map((k) => el("th", { scope: "col", class: "num" }, k)));
  const body = res.variants.map((v) => el("tr", {}, el("th", { scope: "row" }, v), ...keys.map((k) => {
    const s = res.summaries[v][k];
    if (!s.n) return el("td", { class: "num" }, "—");
    const iqr = s.q1 === null || s.q3 === null ? "IQR —" : `[${fmt(s.q1)}, ${fmt(s.q3)}]`;
    return el("td", { class: "num" }, el("strong", {}, s.median === null ? (s.n_inf ? "∞" : "—") : fmt(s.median)),
      el("div", { class: "reason", style: "white-space:nowrap" }, iqr), el("div", { class: "reason" }, `n=${s.n}`));
  })));
  $("summaries").replaceChildren(el("thead", {}, head), el("tbody", {}, ...(body.length ? body : [el("tr", {}, el("td", { colspan: keys.length + 1 }, "No finished trials yet."))])));
}
