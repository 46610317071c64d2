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
    el("option", { value: p.id }, participantLabel(p))));
  if (!state.participants.length) sel.append(el("option", { value: "" }, "No participants yet"));
  const stored = Number(sessionStorage.getItem(PID_KEY));
  const want = selectId ?? (state.participants.some((p) => p.id === state.pid) ? state.pid
    : state.participants.some((p) => p.id === stored) ? stored : state.participants.at(-1)?.id);
  if (want) await selectParticipant(want);
  else renderSchedule();
}

export function participantLabel(p) {
  return `${p.code}${p.simulated ? " (simulated)" : ""}${p.withdrawn ? " (withdrawn)" : ""} — ${p.done}/${p.total} done`;
}

/** The selected participant withdraws: asked for the reason (kept in the audit log). */
export async function withdrawParticipant() {
  const p = state.participants.find((x) => x.id === state.pid);
  if (!p || p.withdrawn) return;
  const reason = window.prompt(`Withdraw ${p.code}? Their trials stay in the audit log but leave the statistics, `
    + "and none is armed or surveyed again. Reason:", "the participant withdrew");
  if (reason === null) return;
  try {
    await api("POST", `/api/participants/${p.id}/withdraw`, { reason: reason.trim() || "the participant withdrew" });
    showStatus($("withdraw-status"), `${p.code} has withdrawn (${reason.trim() || "the participant withdrew"}).`, "info");
    await loadParticipants(p.id);
  } catch (err) { apiErr(err, $("withdraw-status")); }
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
    $("withdraw").disabled = Boolean(p.withdrawn);
    $("withdraw").textContent = p.withdrawn ? "Withdrawn" : "Withdraw participant…";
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

// Rows are kept across refreshes (keyed by trial id) and rebuilt only when what they show
// changed: rebuilding the whole table every 1.5 s dropped the keyboard focus and could
// swallow a click that straddled a rebuild.
const rows = new Map(); // trial id → {row, sig}

function rowSig(t) {
  return JSON.stringify([t.state, t.reason, t.k, t.n, t.round, t.variant_code, t.variant, t.metrics?.D_min ?? null,
    Boolean(t.ratings), t.has_series, t.has_recording, t.participant_code]);
}

function buildRow(t) {
  const replaced = t.state === "aborted" || t.state === "interrupted";
  const pick = el("button", { type: "button", class: "pick", "aria-label": `Select trial ${t.k} of ${t.n} (${t.state})`,
    onclick: () => { state.pinned = t.id; renderSchedule(); } }, replaced ? `(${t.k} of ${t.n})` : `${t.k} of ${t.n}`);
  const fileLink = (path, name, label) => el("a", { href: path, onclick: (e) => { e.preventDefault(); download(path, name); } }, label);
  const stem = trialFileStem(t);
  const files = [
    t.has_series ? fileLink(`/api/trials/${t.id}/series.npz`, `${stem}.npz`, "series") : null,
    t.has_recording ? fileLink(`/api/trials/${t.id}/recording.rrd`, `${stem}.rrd`, "rerun") : null,
  ].filter(Boolean);
  const data = files.length ? el("span", { class: "files" }, ...files.flatMap((a, i) => (i ? [" · ", a] : [a]))) : "—";
  return el("tr", { "data-trial": t.id, "data-state": t.state },
    el("td", {}, pick, el("span", { class: "round" }, `round ${t.round}`)),
    el("td", { class: "mono" }, variantLabel(t)),
    el("td", {}, el("span", { class: `chip ${t.state}` }, t.state), t.reason ? el("div", { class: "reason" }, t.reason) : null),
    el("td", { class: "num" }, t.metrics ? fmt(t.metrics.D_min) : "—"),
    el("td", {}, t.ratings ? "✓" : "—"),
    el("td", {}, data));
}

/** A download's file name as a person reads the trial: participant and "k of n". */
export function trialFileStem(t) {
  return `${t.participant_code}-trial-${t.k}-of-${t.n}${t.requeued_from ? `-rerun-${t.id}` : ""}`;
}

export function renderSchedule() {
  const tbody = $("schedule-table").querySelector("tbody");
  const cur = currentTrial();
  const want = state.trials.map((t) => {
    const sig = rowSig(t);
    let entry = rows.get(t.id);
    if (!entry || entry.sig !== sig) {
      const row = buildRow(t);
      if (entry && entry.row.parentNode === tbody) {
        const hadFocus = entry.row.contains(document.activeElement);
        entry.row.replaceWith(row);
        if (hadFocus) row.querySelector("button.pick").focus({ preventScroll: true });
      }
      entry = { row, sig };
      rows.set(t.id, entry);
    }
    // Which row is current changes with a pick: marked in place, the row (and focus) stays.
    const isCurrent = Boolean(cur && cur.id === t.id);
    entry.row.classList.toggle("current", isCurrent);
    if (isCurrent) entry.row.setAttribute("aria-current", "true"); else entry.row.removeAttribute("aria-current");
    return entry.row;
  });
  const keep = new Set(want);
  for (const child of [...tbody.children]) if (!keep.has(child)) child.remove();
  // Insert only what is out of place: moving the row that holds the focus would drop it.
  want.forEach((row, i) => { if (tbody.children[i] !== row) tbody.insertBefore(row, tbody.children[i] || null); });
  for (const id of [...rows.keys()]) if (!state.trials.some((t) => t.id === id)) rows.delete(id);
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

/** Why ``t`` cannot be armed now as the server sees it (null: it can), so Arm is not
 * offered for a pinned later trial the server would refuse. */
export function armBlocker(t) {
  if (!t || t.state !== "scheduled") return null;
  const p = state.participants.find((x) => x.id === t.participant_id);
  if (p && p.withdrawn) return `${p.code} has withdrawn from the study.`;
  const unrated = state.trials.find((x) => x.state === "finished");
  if (unrated) return `Trial ${unrated.k} of ${unrated.n} awaits the participant's rating (or mark it invalid).`;
  const next = state.trials.filter((x) => x.state === "scheduled").sort((a, b) => a.index - b.index)[0];
  if (next && next.id !== t.id) return `Trial ${next.k} of ${next.n} comes first in this participant's schedule.`;
  return null;
}

/** The trials' states at a glance: a refusal shown under another picture is stale. */
function trialsSig() {
  return state.trials.map((t) => `${t.id}:${t.state}`).join(",");
}

/** A refusal in the trial's status line, kept only while nothing has changed since. */
export function showTrialError(message) {
  showStatus($("trial-status"), message, "error");
  state.trialErrorSig = "next"; // the picture it was refused under: taken at the next render
}

export function renderCurrent(t) {
  announce(t);
  if (state.trialErrorSig === "next") state.trialErrorSig = trialsSig();
  else if (state.trialErrorSig && state.trialErrorSig !== trialsSig()) {
    state.trialErrorSig = null;
    if ($("trial-status").classList.contains("error")) showStatus($("trial-status"), "");
  }
  const est = state.estop;
  $("trial-counter").textContent = t ? `Trial ${t.k} of ${t.n}` : "No trial";
  const chip = $("trial-state");
  chip.hidden = !t;
  if (t) { chip.className = `chip ${t.state}`; chip.textContent = t.state; }
  $("trial-variant").textContent = t ? `variant ${variantLabel(t)}` : "";
  const st = t ? t.state : null;
  const live = state.tick && state.tick.trial && t && state.tick.trial.id === t.id ? state.tick.trial.state : null;
  const blocker = armBlocker(t);
  $("btn-arm").disabled = state.busy || !t || st !== "scheduled" || est || Boolean(blocker);
  $("arm-hint").textContent = blocker || "";
  $("btn-arm").textContent = st === "armed" ? "Armed" : "Arm";
  $("btn-disarm").hidden = st !== "armed";
  $("btn-disarm").disabled = state.busy || live === "countdown" || live === "running";
  $("btn-start").disabled = state.busy || !t || st !== "armed" || live === "countdown" || est;
  $("btn-abort").disabled = state.busy || !t || !(st === "armed" || st === "running");
  // An aborted (or invalid, re-queued) trial whose replacement waits at the end: run it next.
  const rep = t && t.replaced_by ? state.trials.find((x) => x.id === t.replaced_by) : null;
  const next = state.trials.filter((x) => x.state === "scheduled").sort((a, b) => a.index - b.index)[0];
  $("btn-repeat").hidden = !(rep && rep.state === "scheduled" && next && next.id !== rep.id);
  $("btn-repeat").disabled = state.busy;
  $("btn-invalid").disabled = state.busy || !t || !(st === "finished" || st === "rated");
  $("invalid-reason").disabled = $("btn-invalid").disabled;
  $("invalid-requeue").disabled = $("btn-invalid").disabled;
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
