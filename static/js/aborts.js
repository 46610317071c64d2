// Every abort the experimenter did not ask for (a control-loop stall, stale odometry or
// perception, a lost link, the base's own E-STOP, another console's E-STOP) is announced
// in a banner beside the E-STOP, with its reason and an alarm, until acknowledged. The
// status line alone moved on to "ready to arm" at the next refresh, so an abort went
// unnoticed.
//
// Two ways to notice one, as either can miss it: the telemetry stream (the active trial
// leaves the loop: its stored state is read once the server has committed it) and the
// schedule refresh (a row of the selected participant turns aborted/interrupted). Aborts
// this page asked for (its Abort button, its E-STOP) are not announced: the person who
// pressed it knows. Pending and seen trials are kept in sessionStorage, so a reload does
// not drop an unacknowledged abort nor announce an old one again.

import { api, el } from "./api.js";
import { beep } from "./beep.js";
import { $ } from "./console_common.js";

const PENDING_KEY = "pedsafe.aborts.pending";
const SEEN_KEY = "pedsafe.aborts.seen";
const ENDED = new Set(["aborted", "interrupted"]);
const ACTIVE = new Set(["armed", "running"]);

function load(key, fallback) {
  try { return JSON.parse(sessionStorage.getItem(key)) ?? fallback; } catch { return fallback; }
}

const pending = load(PENDING_KEY, []);            // [{id, text}]
const seen = new Set(load(SEEN_KEY, []));          // trial ids announced or known ended
const known = new Map();                           // trial id → state at the last refresh
const own = new Set();                             // trial ids this page aborted
let ownStops = 0;                                  // this page's E-STOP requests in flight
let lastActive = null;                             // the loop's trial id at the last tick

function save() {
  sessionStorage.setItem(PENDING_KEY, JSON.stringify(pending));
  sessionStorage.setItem(SEEN_KEY, JSON.stringify([...seen].slice(-500)));
}

let onChange = () => {};

/** ``changed()``: called after a "Repeat now" from the banner moved a trial (reload the schedule). */
export function setupAborts(changed) {
  if (changed) onChange = changed;
  $("abort-ack").addEventListener("click", acknowledge);
  render();
}

async function repeatNow(item, li) {
  const button = li.querySelector("button");
  button.disabled = true;
  try {
    const out = await api("POST", `/api/trials/${item.id}/repeat-now`);
    item.repeated = `Its re-run is next (trial ${out.k} of ${out.n}).`;
    save();
    render();
    onChange();
  } catch (err) {
    button.disabled = false;
    li.append(el("div", { class: "reason" }, err.message));
  }
}

/** An abort this page is about to ask for (Abort button: the trial id; E-STOP: null while in flight). */
export function ownAbortBegin(tid) {
  if (tid === null) ownStops += 1; else own.add(tid);
}

export function ownAbortEnd(tid) {
  if (tid === null) ownStops = Math.max(0, ownStops - 1);
}

export function ownAborted(tid) {
  if (tid !== null && tid !== undefined) own.add(tid);
}

/** The schedule of the selected participant was loaded: announce rows that turned aborted. */
export function noteTrials(pid, trials) {
  const firstLook = !trials.some((t) => known.has(t.id));
  for (const t of trials) {
    const before = known.get(t.id);
    // This page's E-STOP still on its way: whether the abort is its own is known on the answer.
    if (ownStops > 0 && ENDED.has(t.state) && before !== undefined && !ENDED.has(before)) continue;
    known.set(t.id, t.state);
    if (!ENDED.has(t.state)) continue;
    if (firstLook || before === undefined || ENDED.has(before)) { if (!pending.some((p) => p.id === t.id)) seen.add(t.id); continue; }
    announce(t);
  }
  save();
}

/** A telemetry tick: the loop's active trial going away is read back from the store. */
export function noteTick(msg) {
  const id = msg.trial ? msg.trial.id : null;
  if (id === lastActive) return;
  const gone = lastActive;
  lastActive = id;
  if (gone !== null) checkEnded(gone).catch(() => {});
}

async function checkEnded(tid) {
  // The loop reports the end at once; the store commits it a moment later (its worker).
  for (let i = 0; i < 40; i++) {
    const t = await api("GET", `/api/trials/${tid}`);
    if (!ACTIVE.has(t.state) && ownStops === 0) {
      known.set(t.id, t.state);
      if (ENDED.has(t.state)) announce(t);
      save();
      return;
    }
    await new Promise((r) => setTimeout(r, 250));
  }
}

function announce(t) {
  if (seen.has(t.id) || own.has(t.id)) return;
  seen.add(t.id);
  const what = t.state === "interrupted" ? "interrupted" : "aborted";
  pending.push({ id: t.id, text: `Trial ${t.k} of ${t.n} (${t.participant_code}) ${what}: ${t.reason || "no reason given"}. `
    + "It was re-queued at the end; check the robot before arming again." });
  save();
  render();
  alarm();
}

function alarm() {
  // Low and falling, unlike the countdown's rising beeps.
  beep(523, 0.22);
  setTimeout(() => beep(392, 0.22), 280);
  setTimeout(() => beep(311, 0.4), 560);
}

function acknowledge() {
  pending.length = 0;
  save();
  render();
}

function render() {
  $("abort-list").replaceChildren(...pending.map((p) => {
    const li = el("li", { "data-trial": p.id }, p.text, p.repeated ? ` ${p.repeated}` : " ");
    if (!p.repeated) li.append(el("button", { type: "button", class: "repeat-now", onclick: () => repeatNow(p, li) },
      "Repeat now"));
    return li;
  }));
  $("abort-banner").hidden = pending.length === 0;
}
