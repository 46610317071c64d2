// Experimenter console: login, study settings, registration, schedule, trial controls,
// live telemetry, E-STOP (button + space bar, latched), teleop and the 3D view slot.

import { api, ApiError, el, fmt, getToken, setToken, showStatus, wsUrl } from "./api.js";
import { countdown } from "./beep.js";
import { StripChart } from "./strip.js";
import { Teleop } from "./teleop.js";
import { TopView } from "./topview.js";

const $ = (id) => document.getElementById(id);

// Mirrors app/schemas.py (ParticipantIn); the server re-checks and its 422s are shown per field.
const GENDERS = [["female", "Female"], ["male", "Male"], ["diverse", "Diverse"], ["undisclosed", "Prefer not to say"]];
const EXPERIENCE = [["none", "None"], ["some", "Some"], ["regular", "Regular"]];
const CODE_RE = /^[A-Za-z0-9_-]+$/;
const ALL_VARIANTS = ["SFM", "TSFM", "PSFM", "PTSFM"];
const PID_KEY = "pedsafe.participant";

const state = {
  study: null,
  participants: [],
  pid: null,
  trials: [],
  pinned: null,      // trial the experimenter picked in the schedule
  tick: null,
  estop: false,
  busy: false,
  ws: null,
  wsTimes: [],
  lastTrialKey: "",
};

let topview, strips, teleop;

// ------------------------------------------------------------------ start-up and login

document.addEventListener("DOMContentLoaded", init);

async function init() {
  for (const [v, label] of GENDERS) $("reg-gender").append(el("option", { value: v }, label));
  for (const [v, label] of EXPERIENCE) $("reg-experience").append(el("option", { value: v }, label));
  $("login-form").addEventListener("submit", onLogin);
  $("logout").addEventListener("click", onLogout);
  bindEstop();
  if (getToken()) {
    try { await enter(); return; } catch (err) { if (!(err instanceof ApiError) || err.status !== 401) throw err; }
  }
  showLogin();
}

function showLogin(message) {
  setToken(null);
  $("app").hidden = true;
  $("logout").hidden = true;
  $("login-panel").hidden = false;
  if (message) showStatus($("login-status"), message, "error");
  $("password").focus();
}

async function onLogin(ev) {
  ev.preventDefault();
  const pw = $("password").value;
  if (!pw) { showStatus($("login-status"), "Enter the password.", "error"); return; }
  try {
    const out = await api("POST", "/api/login", { password: pw }, { auth: false });
    setToken(out.token);
    $("password").value = "";
    showStatus($("login-status"), "");
    await enter();
  } catch (err) {
    showStatus($("login-status"), err.status === 401 ? "Wrong password." : err.message, "error");
  }
}

async function onLogout() {
  try { await api("POST", "/api/logout"); } catch { /* token may have expired */ }
  if (state.ws) state.ws.close();
  if (teleop) teleop.disconnect();
  showLogin();
}

async function enter() {
  await loadStudy(); // throws 401 if the stored token is stale
  $("login-panel").hidden = true;
  $("app").hidden = false;
  $("logout").hidden = false;
  setupTelemetry();
  setupTeleop();
  setupStudyForm();
  $("reg-form").addEventListener("submit", onRegister);
  // Editing a field clears its error.
  for (const kind of ["input", "change"]) {
    $("reg-form").addEventListener(kind, (e) => {
      const name = e.target.name;
      if (!name) return;
      const p = $("reg-form").querySelector(`[data-error-for="${name}"]`);
      if (p) p.textContent = "";
      if ($("reg-status").classList.contains("error")) showStatus($("reg-status"), "");
      for (const i of $("reg-form").querySelectorAll(`[name="${name}"]`)) i.removeAttribute("aria-invalid");
    });
  }
  $("participant-select").addEventListener("change", () => selectParticipant(Number($("participant-select").value)));
  $("btn-arm").addEventListener("click", () => trialAction("arm"));
  $("btn-disarm").addEventListener("click", () => trialAction("disarm"));
  $("btn-start").addEventListener("click", onStart);
  $("btn-abort").addEventListener("click", () => trialAction("abort"));
  $("invalid-form").addEventListener("submit", onInvalid);
  await loadParticipants();
  loadView();
  setInterval(refresh, 1500);
  requestAnimationFrame(frame);
}

function apiErr(err, node) {
  if (err instanceof ApiError && err.status === 401) { showLogin("Session expired: log in again."); return; }
  showStatus(node || $("global-status"), err.message, "error");
}

// ------------------------------------------------------------------ study settings

async function loadStudy() {
  state.study = await api("GET", "/api/study");
  $("sim-badge").hidden = !state.study.simulated;
  return state.study;
}

function setupStudyForm() {
  renderStudy();
  $("study-form").addEventListener("submit", onSaveStudy);
}

function renderStudy() {
  const s = state.study;
  const box = $("study-variants");
  box.replaceChildren(...ALL_VARIANTS.map((v) => el("label", { class: "check" },
    el("input", { type: "checkbox", name: "variant", value: v, checked: s.variants.includes(v), disabled: s.frozen }), v)));
  $("study-repeats").value = s.repeats;
  $("study-repeats").disabled = s.frozen;
  $("study-timeout").value = s.timeout_s;
  $("study-timeout").disabled = s.frozen;
  $("study-blinded").checked = s.blinded;
  $("study-frozen").hidden = !s.frozen;
  const params = $("study-params");
  params.replaceChildren();
  for (const v of s.variants) {
    const grid = el("div", { class: "form-grid" });
    for (const [k, val] of Object.entries(s.params[v] || {})) {
      const id = `param-${v}-${k}`;
      const input = typeof val === "number" || val === null
        ? el("input", { id, type: "text", inputmode: "decimal", value: val === null ? "" : String(val), "data-variant": v, "data-key": k, "data-kind": "number", disabled: s.frozen, placeholder: val === null ? "off" : null })
        : el("input", { id, type: "text", value: String(val), "data-variant": v, "data-key": k, "data-kind": "string", disabled: s.frozen });
      grid.append(el("div", { class: "field" }, el("label", { for: id }, k), input, el("p", { class: "error", "data-error-for": `params.${v}.${k}` })));
    }
    params.append(el("details", {}, el("summary", {}, `Parameters · ${v}`), grid));
  }
  const counts = `${s.participants} participant(s), ${s.trials_per_participant} trials each`;
  showStatus($("study-status"), s.frozen ? `Frozen after the first trial (only blinding can change). ${counts}.` : counts, "info");
}

async function onSaveStudy(ev) {
  ev.preventDefault();
  const s = state.study;
  const body = { blinded: $("study-blinded").checked };
  if (!s.frozen) {
    body.variants = [...document.querySelectorAll("#study-variants input:checked")].map((i) => i.value);
    if (!body.variants.length) { showStatus($("study-status"), "variants: choose at least one variant", "error"); return; }
    const repeats = Number($("study-repeats").value);
    if (!Number.isInteger(repeats) || repeats < 1 || repeats > 50) { showStatus($("study-status"), "repeats: a whole number from 1 to 50", "error"); return; }
    body.repeats = repeats;
    const timeout = Number($("study-timeout").value);
    if (!(timeout > 0 && timeout <= 600)) { showStatus($("study-status"), "timeout_s: a number of seconds in (0, 600]", "error"); return; }
    body.timeout_s = timeout;
    const params = {};
    for (const input of document.querySelectorAll("#study-params input")) {
      const v = input.dataset.variant, k = input.dataset.key;
      if (!body.variants.includes(v)) continue;
      params[v] = params[v] || {};
      if (input.dataset.kind === "number") {
        const txt = input.value.trim();
        if (txt === "" || txt === "off") params[v][k] = null;
        else if (Number.isFinite(Number(txt))) params[v][k] = Number(txt);
        else { showStatus($("study-status"), `params.${v}.${k}: not a number`, "error"); input.focus(); return; }
      } else params[v][k] = input.value;
    }
    body.params = params;
  }
  try {
    state.study = await api("PUT", "/api/study", body);
    renderStudy();
    showStatus($("study-status"), "Settings saved.", "ok");
    await loadParticipants();
  } catch (err) { apiErr(err, $("study-status")); }
}

// ------------------------------------------------------------------ registration

function clearFieldErrors(form) {
  for (const p of form.querySelectorAll("[data-error-for]")) p.textContent = "";
  for (const i of form.querySelectorAll("[aria-invalid]")) i.removeAttribute("aria-invalid");
}

function setFieldError(form, name, message) {
  const p = form.querySelector(`[data-error-for="${name}"]`);
  if (p) p.textContent = message;
  const input = form.querySelector(`[name="${name}"]`);
  if (input) input.setAttribute("aria-invalid", "true");
  return Boolean(p);
}

/** Client-side checks, the same rules as the server's ParticipantIn (422 otherwise). */
export function validateParticipant(v) {
  const errors = {};
  if (!v.code) errors.code = "Enter a pseudonymous code.";
  else if (v.code.length > 32) errors.code = "At most 32 characters.";
  else if (!CODE_RE.test(v.code)) errors.code = "Only letters, digits, - and _ (no spaces).";
  if (v.age === "" || v.age === null) errors.age = "Enter the age.";
  else if (!Number.isInteger(Number(v.age))) errors.age = "A whole number of years.";
  else if (Number(v.age) < 18 || Number(v.age) > 120) errors.age = "Participants must be 18–120 years old.";
  if (!GENDERS.some(([g]) => g === v.gender)) errors.gender = "Choose an option.";
  if (!EXPERIENCE.some(([e]) => e === v.experience)) errors.experience = "Choose an option.";
  if (!(v.trust >= 1 && v.trust <= 5)) errors.trust = "Choose 1 to 5.";
  if (v.consent !== true) errors.consent = "Consent must be confirmed before registering.";
  return errors;
}

async function onRegister(ev) {
  ev.preventDefault();
  const form = $("reg-form");
  clearFieldErrors(form);
  showStatus($("reg-status"), "");
  const trust = form.querySelector("input[name=trust]:checked");
  const values = {
    code: $("reg-code").value.trim(),
    age: $("reg-age").value.trim(),
    gender: $("reg-gender").value,
    experience: $("reg-experience").value,
    trust: trust ? Number(trust.value) : null,
    consent: $("reg-consent").checked,
  };
  // data-novalidate-client="1" on the form skips the browser-side checks, so the server's
  // own 422 field errors can be seen (the end-to-end test uses it).
  const errors = form.dataset.novalidateClient === "1" ? {} : validateParticipant(values);
  if (Object.keys(errors).length) {
    for (const [k, m] of Object.entries(errors)) setFieldError(form, k, m);
    showStatus($("reg-status"), "Please correct the marked fields.", "error");
    form.querySelector("[aria-invalid=true]")?.focus();
    return;
  }
  const body = { ...values, age: Number(values.age) };
  try {
    const out = await api("POST", "/api/participants", body);
    form.reset();
    showStatus($("reg-status"), `Registered ${out.participant.code}: ${out.schedule.length} trials scheduled.`, "ok");
    state.pinned = null;
    await loadParticipants(out.participant.id);
  } catch (err) {
    if (err instanceof ApiError && err.status === 422) {
      let shown = false;
      for (const [k, m] of Object.entries(err.fields)) shown = setFieldError(form, k, m) || shown;
      showStatus($("reg-status"), `The server refused the registration: ${err.message}`, "error");
      if (shown) form.querySelector("[aria-invalid=true]")?.focus();
    } else if (err instanceof ApiError && err.status === 409) {
      setFieldError(form, "code", err.message);
      showStatus($("reg-status"), err.message, "error");
    } else apiErr(err, $("reg-status"));
  }
}

// ------------------------------------------------------------------ participants and schedule

async function loadParticipants(selectId) {
  state.participants = await api("GET", "/api/participants");
  const sel = $("participant-select");
  sel.replaceChildren(...state.participants.map((p) =>
    el("option", { value: p.id }, `${p.code}${p.simulated ? " (simulated)" : ""} — ${p.done}/${p.total} done`)));
  if (!state.participants.length) sel.append(el("option", { value: "" }, "No participants yet"));
  const stored = Number(sessionStorage.getItem(PID_KEY));
  const want = selectId ?? (state.participants.some((p) => p.id === state.pid) ? state.pid
    : state.participants.some((p) => p.id === stored) ? stored : state.participants.at(-1)?.id);
  if (want) await selectParticipant(want);
  else renderSchedule();
}

async function selectParticipant(pid) {
  if (state.pid !== pid) state.pinned = null;
  state.pid = pid;
  sessionStorage.setItem(PID_KEY, String(pid));
  $("participant-select").value = String(pid);
  const p = state.participants.find((x) => x.id === pid);
  if (p) {
    $("survey-link").href = p.survey_url;
    $("survey-link").textContent = `survey page for ${p.code}`;
    $("survey-link-row").hidden = false;
  }
  await loadTrials();
}

async function loadTrials() {
  if (!state.pid) { state.trials = []; renderSchedule(); return; }
  state.trials = await api("GET", `/api/trials?participant_id=${state.pid}`);
  renderSchedule();
}

async function refresh() {
  if ($("app").hidden || state.busy) return;
  try {
    await loadTrials();
    const p = state.participants.find((x) => x.id === state.pid);
    const done = state.trials.filter((t) => ["finished", "rated", "invalid"].includes(t.state)).length;
    if (p && p.done !== done) {
      p.done = done;
      const opt = $("participant-select").querySelector(`option[value="${p.id}"]`);
      if (opt) opt.textContent = `${p.code}${p.simulated ? " (simulated)" : ""} — ${p.done}/${p.total} done`;
    }
    if (state.study && !state.study.frozen && state.trials.some((t) => t.state !== "scheduled")) {
      await loadStudy(); renderStudy();
    }
  } catch (err) { apiErr(err); }
}

function variantLabel(t) {
  return t.variant ? `${t.variant_code} · ${t.variant}` : t.variant_code;
}

function currentTrial() {
  const ts = state.trials;
  const active = ts.find((t) => t.state === "armed" || t.state === "running");
  if (active) return active;
  const pinned = ts.find((t) => t.id === state.pinned);
  if (pinned) return pinned;
  return ts.find((t) => t.state === "finished") || ts.find((t) => t.state === "scheduled") || ts.at(-1) || null;
}

function renderSchedule() {
  const tbody = $("schedule-table").querySelector("tbody");
  const cur = currentTrial();
  tbody.replaceChildren(...state.trials.map((t) => {
    const replaced = t.state === "aborted" || t.state === "interrupted";
    const pick = el("button", { type: "button", class: "pick", "aria-label": `Select trial ${t.k} of ${t.n} (${t.state})`,
      onclick: () => { state.pinned = t.id; renderSchedule(); } }, replaced ? `(${t.k} of ${t.n})` : `${t.k} of ${t.n}`);
    const fileLink = (path, name, label) => el("a", { href: path, onclick: (e) => { e.preventDefault(); download(path, name); } }, label);
    const files = [
      t.has_series ? fileLink(`/api/trials/${t.id}/series.npz`, `trial-${t.id}.npz`, "series") : null,
      t.has_recording ? fileLink(`/api/trials/${t.id}/recording.rrd`, `trial-${t.id}.rrd`, "rerun") : null,
    ].filter(Boolean);
    const data = files.length ? el("span", { class: "files" }, ...files.flatMap((a, i) => (i ? [" · ", a] : [a]))) : "—";
    const row = el("tr", { class: cur && cur.id === t.id ? "current" : null, "data-trial": t.id, "data-state": t.state },
      el("td", {}, pick, el("span", { class: "round" }, `round ${t.round}`)),
      el("td", { class: "mono" }, variantLabel(t)),
      el("td", {}, el("span", { class: `chip ${t.state}` }, t.state), t.reason ? el("div", { class: "reason" }, t.reason) : null),
      el("td", { class: "num" }, t.metrics ? fmt(t.metrics.D_min) : "—"),
      el("td", {}, t.ratings ? "✓" : "—"),
      el("td", {}, data));
    if (cur && cur.id === t.id) row.setAttribute("aria-current", "true");
    return row;
  }));
  renderCurrent(cur);
}

const END_TEXT = { goal: "reached the goal", timeout: "timed out", aborted: "aborted" };

function announce(t) {
  // Tell the experimenter when the current trial changes state on its own (finish, rating, E-STOP).
  const key = t ? `${t.id}:${t.state}` : "";
  if (key === state.lastAnnounced) return;
  const first = state.lastAnnounced === undefined;
  state.lastAnnounced = key;
  if (!t || first || state.busy) return;
  const head = `Trial ${t.k} of ${t.n}`;
  const msg = {
    armed: [`${head}: armed — robot held at the start. Start when the pedestrian is ready.`, "info"],
    running: [`${head}: running.`, "ok"],
    finished: [`${head}: finished (${END_TEXT[t.end_reason] || t.end_reason || "ended"}) — awaiting the participant's rating.`, "ok"],
    rated: [`${head}: rated.`, "ok"],
    aborted: [`${head}: aborted${t.reason ? ` (${t.reason})` : ""}; a replacement was added to the schedule.`, "error"],
    invalid: [`${head}: marked invalid (${t.reason || "no reason"}).`, "info"],
    scheduled: [`${head}: ready to arm.`, "info"],
  }[t.state];
  if (msg) showStatus($("trial-status"), msg[0], msg[1]);
}

function renderCurrent(t) {
  announce(t);
  const est = state.estop;
  $("trial-counter").textContent = t ? `Trial ${t.k} of ${t.n}` : "No trial";
  const chip = $("trial-state");
  chip.hidden = !t;
  if (t) { chip.className = `chip ${t.state}`; chip.textContent = t.state; }
  $("trial-variant").textContent = t ? `variant ${variantLabel(t)}` : "";
  const st = t ? t.state : null;
  const live = state.tick && state.tick.trial && t && state.tick.trial.id === t.id ? state.tick.trial.state : null;
  $("btn-arm").disabled = state.busy || !t || st !== "scheduled" || est;
  $("btn-arm").textContent = st === "armed" ? "Armed" : "Arm";
  $("btn-disarm").hidden = st !== "armed";
  $("btn-disarm").disabled = state.busy || live === "countdown" || live === "running";
  $("btn-start").disabled = state.busy || !t || st !== "armed" || live === "countdown" || est;
  $("btn-abort").disabled = state.busy || !t || !(st === "armed" || st === "running");
  $("btn-invalid").disabled = state.busy || !t || !(st === "finished" || st === "rated");
  $("invalid-reason").disabled = $("btn-invalid").disabled;
  const m = $("trial-metrics");
  m.replaceChildren();
  if (t && t.metrics) {
    for (const [k, unit] of [["T_p", "s"], ["v_vic", "m/s"], ["D_min", "m"], ["D_lat", "m"], ["rho_max", "1/m"], ["duration", "s"]]) {
      if (k in t.metrics) m.append(el("dt", {}, k), el("dd", {}, `${fmt(t.metrics[k])} ${unit}`));
    }
  }
  if (t && t.metrics_error) m.append(el("dt", {}, "metrics"), el("dd", {}, t.metrics_error));
  if (t && t.state === "finished") m.append(el("dt", {}, "survey"), el("dd", {}, "awaiting the participant's rating"));
  if (t && t.ratings) m.append(el("dt", {}, "ratings"), el("dd", {}, Object.entries(t.ratings).map(([k, v]) => `${k} ${v}`).join(", ")));
  if (t && t.end_reason) m.append(el("dt", {}, "ended"), el("dd", {}, t.end_reason));
}

async function download(path, name) {
  try {
    const resp = await fetch(path, { headers: { Authorization: `Bearer ${getToken()}` } });
    if (!resp.ok) throw new ApiError(resp.status, `Download failed (HTTP ${resp.status})`);
    const url = URL.createObjectURL(await resp.blob());
    const a = el("a", { href: url, download: name });
    document.body.append(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  } catch (err) { apiErr(err); }
}

// ------------------------------------------------------------------ trial controls

async function trialAction(action, body) {
  const t = currentTrial();
  if (!t) return;
  state.busy = true; renderCurrent(t);
  try {
    const out = await api("POST", `/api/trials/${t.id}/${action}`, body);
    showStatus($("trial-status"), `Trial ${out.k} of ${out.n}: ${out.state}.`, "ok");
    if (action !== "invalid") state.pinned = null;
  } catch (err) {
    apiErr(err, $("trial-status"));
  } finally {
    state.busy = false;
    await loadTrials().catch(() => {});
  }
}

async function onStart() {
  const t = currentTrial();
  if (!t || t.state !== "armed") return;
  state.busy = true; renderCurrent(t);
  const overlay = $("countdown");
  try {
    const out = await api("POST", `/api/trials/${t.id}/start`);
    showStatus($("trial-status"), `Trial ${out.trial.k} of ${out.trial.n}: starting…`, "info");
    overlay.hidden = false;
    const ctrl = new AbortController();
    state.countdownAbort = ctrl;
    // The server counts down on its own clock; the beeps follow the same schedule.
    await countdown((label) => { overlay.textContent = label; }, { stepMs: (out.countdown_s * 1000) / 3, signal: ctrl.signal });
    showStatus($("trial-status"), `Trial ${out.trial.k} of ${out.trial.n}: running.`, "ok");
    await new Promise((r) => setTimeout(r, 400));
  } catch (err) {
    if (err.name !== "AbortError") apiErr(err, $("trial-status"));
  } finally {
    overlay.hidden = true;
    state.countdownAbort = null;
    state.busy = false;
    state.pinned = null;
    await loadTrials().catch(() => {});
  }
}

async function onInvalid(ev) {
  ev.preventDefault();
  const reason = $("invalid-reason").value.trim();
  if (!reason) {
    showStatus($("trial-status"), "reason: say why the trial is invalid (e.g. sensor recording problem).", "error");
    $("invalid-reason").setAttribute("aria-invalid", "true");
    $("invalid-reason").focus();
    return;
  }
  $("invalid-reason").removeAttribute("aria-invalid");
  await trialAction("invalid", { reason });
  $("invalid-reason").value = "";
}

// ------------------------------------------------------------------ E-STOP

function isTextEntry(target) {
  if (!target || !target.tagName) return false;
  if (target.tagName === "TEXTAREA" || target.tagName === "SELECT") return true;
  return target.tagName === "INPUT" && !["checkbox", "radio", "range", "button", "submit"].includes(target.type);
}

function bindEstop() {
  $("estop").addEventListener("click", triggerEstop);
  $("estop-clear").addEventListener("click", clearEstop);
  // Space = E-STOP anywhere except while typing; its default (clicking the focused
  // button on key-up) is suppressed so the space bar never starts or arms a trial.
  window.addEventListener("keydown", (e) => {
    if (e.code !== "Space" || isTextEntry(e.target) || $("app").hidden) return;
    e.preventDefault();
    if (!e.repeat) triggerEstop();
  });
  window.addEventListener("keyup", (e) => {
    if (e.code === "Space" && !isTextEntry(e.target)) e.preventDefault();
  });
}

async function triggerEstop() {
  setEstop(true);
  if (state.countdownAbort) state.countdownAbort.abort();
  if (teleop) teleop.releaseAll();
  try {
    const out = await api("POST", "/api/estop", undefined, { auth: false });
    showStatus($("global-status"), out.aborted_trial ? `E-STOP: trial ${out.aborted_trial} aborted and re-queued.` : "E-STOP latched: the robot is stopped.", "error");
  } catch (err) {
    showStatus($("global-status"), `E-STOP request failed (${err.message}) — use the robot's physical stop!`, "error");
  }
  loadTrials().catch(() => {});
}

async function clearEstop() {
  try {
    await api("POST", "/api/estop/clear");
    setEstop(false);
    showStatus($("global-status"), "E-STOP cleared.", "ok");
  } catch (err) { apiErr(err); }
}

function setEstop(on, robotOwn = false) {
  state.estop = on;
  $("estop").setAttribute("aria-pressed", String(on));
  $("estop-state").classList.toggle("latched", on);
  $("estop-text").textContent = on ? (robotOwn ? "Robot E-STOP engaged" : "E-STOP LATCHED — robot stopped") : "E-STOP released";
  $("estop-clear").hidden = !on;
  renderCurrent(currentTrial());
}

// ------------------------------------------------------------------ telemetry

function setupTelemetry() {
  topview = new TopView($("topview"));
  strips = {
    v: new StripChart($("strip-v"), { label: "speed v", unit: "m/s", color: "#0b5cad", min: 0, max: 1 }),
    w: new StripChart($("strip-w"), { label: "ω", unit: "rad/s", color: "#7b3fb5", min: -0.5, max: 0.5 }),
    pttc: new StripChart($("strip-pttc"), { label: "PTTC (min)", unit: "s", color: "#d55e00", min: 0, max: 5, clampMax: 10 }),
    dist: new StripChart($("strip-dist"), { label: "distance", unit: "m", color: "#1a7f37", min: 0, max: 5 }),
  };
  connectTelemetry();
}

function connectTelemetry() {
  const ws = new WebSocket(wsUrl(`/ws/telemetry?token=${encodeURIComponent(getToken())}&hz=25`));
  state.ws = ws;
  ws.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch { return; }
    if (msg.type !== "tick") return;
    onTick(msg);
  };
  ws.onclose = (ev) => {
    state.tick = null;
    $("tele-rate").textContent = "offline";
    $("tele-rate").className = "chip bad";
    if (ev.code === 4401) { showLogin("Session expired: log in again."); return; }
    if (!$("app").hidden) setTimeout(connectTelemetry, 1500);
  };
}

function onTick(msg) {
  state.tick = msg;
  const now = performance.now();
  state.wsTimes.push(now);
  while (state.wsTimes.length && state.wsTimes[0] < now - 2000) state.wsTimes.shift();
  const t = msg.t ?? 0;
  const r = msg.robot || {};
  strips.v.push(t, r.v);
  strips.w.push(t, r.omega);
  const pt = (msg.pttc || []).filter((x) => x !== null && x > 0);
  strips.pttc.push(t, pt.length ? Math.min(...pt) : null);
  strips.dist.push(t, msg.dist);
  const robotEstop = Boolean(msg.health && msg.health.estop);
  const latched = Boolean(msg.estop) || robotEstop;
  if (latched !== state.estop) setEstop(latched, robotEstop && !msg.estop);
  if (msg.simulated) $("sim-badge").hidden = false;
  // A trial changing phase (armed → countdown → running → ended) refreshes the schedule.
  const key = msg.trial ? `${msg.trial.id}:${msg.trial.state}` : "";
  if (key !== state.lastTrialKey) {
    state.lastTrialKey = key;
    if (!state.busy) loadTrials().catch(() => {});
  }
  renderHealth(msg);
}

function ms(x) { return x === null || x === undefined ? "—" : `${x.toFixed(1)} ms`; }
function age(x) { return x === null || x === undefined ? "—" : `${(x * 1000).toFixed(0)} ms`; }

function renderHealth(msg) {
  const h = msg.health || {};
  const l = msg.loop || {};
  const r = msg.robot || {}, c = msg.cmd || {};
  $("h-robot").textContent = `v ${fmt(r.v)} m/s · ω ${fmt(r.omega)} rad/s · command v ${fmt(c.v)} m/s, ω ${fmt(c.omega)} rad/s` +
    (msg.dist === null || msg.dist === undefined ? "" : ` · distance ${fmt(msg.dist)} m`);
  $("h-robot").dataset.v = r.v ?? "";
  $("h-mode").textContent = `${msg.mode}${msg.trial ? ` · trial ${msg.trial.id} ${msg.trial.state}` : ""}`;
  $("h-link").replaceChildren(el("span", { class: `chip ${h.ok ? "ok" : "bad"}` }, h.ok ? "healthy" : "not healthy"),
    ` ${h.link_up ? "link up" : "link down"}${h.battery_voltage ? ` · battery ${h.battery_voltage.toFixed(1)} V` : ""}`);
  $("h-odom").textContent = age(h.odom_age);
  $("h-perc").textContent = age(h.perception_age);
  $("h-period").textContent = `${ms(l.period_p50_ms)} / ${ms(l.period_p99_ms)}${l.nominal_period_ms ? ` (nominal ${l.nominal_period_ms.toFixed(1)} ms)` : ""}`;
  $("h-compute").textContent = `${ms(l.compute_p50_ms)} / ${ms(l.compute_p99_ms)}`;
  $("h-jitter").textContent = `${ms(l.jitter_p99_ms)}${l.overruns ? ` · ${l.overruns} overruns` : ""}`;
  $("h-reasons").textContent = (h.reasons || []).join("; ") || "none";
}

function frame() {
  topview.draw(state.tick);
  for (const s of Object.values(strips)) s.draw();
  const w = state.wsTimes;
  const hz = w.length > 1 ? (w.length - 1) / ((w[w.length - 1] - w[0]) / 1000) : 0;
  if (state.tick) {
    $("tele-rate").textContent = `live ${hz.toFixed(0)} Hz · ${state.tick.mode}`;
    $("tele-rate").className = `chip ${hz >= 10 ? "ok" : "bad"}`;
  }
  requestAnimationFrame(frame);
}

// ------------------------------------------------------------------ teleop

function setupTeleop() {
  const speed = $("teleop-speed");
  speed.addEventListener("input", () => { $("teleop-speed-val").textContent = Number(speed.value).toFixed(2); });
  teleop = new Teleop({
    token: getToken,
    pad: $("teleop-pad"),
    deadmanButton: $("deadman"),
    statusNode: $("teleop-status"),
    vMax: () => Number(speed.value),
    omegaMax: () => Math.min(1.2, 2 * Number(speed.value)),
    onState: ({ reply }) => {
      if (reply && reply.ok === false && reply.reason && teleop.deadman) $("teleop-status").textContent = `Teleop refused: ${reply.reason}`;
    },
  });
  teleop.connect();
}

// ------------------------------------------------------------------ 3D view

async function loadView() {
  let url = null;
  try { url = (await api("GET", "/api/view"))?.url || null; } catch { /* no viewer configured */ }
  if (!url) {
    try { const h = await api("GET", "/api/health"); url = h.view_url || null; } catch { /* ignore */ }
  }
  if (url) {
    $("view-frame").src = url;
    $("view-panel").hidden = false;
  }
}
