// What the console shows of the study's progress: the participant picker, the selected
// participant's schedule table (with each trial's data files) and the current trial's
// panel (counter, state, metrics, ratings; which trial buttons are enabled), plus a
// status line when a trial changes state on its own.

import { noteTrials } from "./aborts.js";
import { api, ApiError, el, fmt, getToken, showStatus } from "./api.js";
import { $, apiErr, currentTrial, state, variantLabel } from "./console_common.js";

const PID_KEY = "pedsafe.participant";

export async function loadParticipants(selectId) {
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

export async function selectParticipant(pid) {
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

export async function loadTrials() {
  if (!state.pid) { state.trials = []; renderSchedule(); return; }
  const pid = state.pid;
  const trials = await api("GET", `/api/trials?participant_id=${pid}`);
  if (pid !== state.pid) return; // another participant was picked meanwhile
  state.trials = trials;
  noteTrials(pid, trials);
  renderSchedule();
}

export function renderSchedule() {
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

export function renderCurrent(t) {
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
