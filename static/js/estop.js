// E-STOP: the button (on the press itself: pointer down, a tap, or Enter/Space on it),
// Escape from anywhere, and the space bar where it has nothing else to do, latch a stop
// through POST /api/estop, which needs no token; it stays latched, also when the robot's
// own stop is engaged, until cleared.
//
// Why two keys: Space is the big key a hand finds without looking, but it also ticks a
// focused checkbox, picks a radio, opens a select and presses a button, and an E-STOP
// there would abort a running trial by accident (tabbing to the consent box). So Space
// latches only with the focus on no control, or on a control that moves the robot
// (`data-moves-robot`: Arm, Start, the teleop pad), whose own Space press is suppressed so
// Space never arms, starts or drives. Escape does nothing else on these pages and latches
// from anywhere, text fields included.
//
// Two routes at once: each press goes to the main server and to the E-STOP's own listener
// (GET /api/estop names its port; app/web/estop_listener.py), which has a socket and an
// event loop of its own, so a flood or a stuck handler on the main server cannot delay it.
// Both carry one press id, so the server records the press once; the first answer counts.

import { ownAborted, ownAbortBegin, ownAbortEnd } from "./aborts.js";
import { api, showStatus } from "./api.js";
import { $, apiErr, currentTrial, state } from "./console_common.js";
import { loadTrials, renderCurrent } from "./schedule.js";

const SPACE_TYPES = new Set(["checkbox", "radio", "range", "button", "submit", "reset", "file", "color"]);

/** Whether Space on ``target`` does something of its own (types, ticks, picks, presses). */
export function spaceOperates(target) {
  if (!target || !target.tagName || target === document.body) return false;
  if (target.isContentEditable) return true;
  const tag = target.tagName;
  if (tag === "TEXTAREA" || tag === "SELECT" || tag === "BUTTON" || tag === "SUMMARY") return true;
  if (tag === "A" && target.hasAttribute("href")) return true;
  if (tag === "INPUT") return true; // every input type: typed into, ticked, slid or pressed
  return SPACE_TYPES.has(target.getAttribute("role") || "");
}

function movesRobot(target) {
  return Boolean(target && target.closest && target.closest("[data-moves-robot]"));
}

function spaceLatches(target) {
  return movesRobot(target) || !spaceOperates(target);
}

let lastTrigger = 0;
let directUrl = null; // the listener's POST URL, once GET /api/estop has named its port

async function learnDirectRoute() {
  for (let attempt = 0; attempt < 30 && directUrl === null; attempt++) {
    try {
      const info = await api("GET", "/api/estop", undefined, { auth: false });
      if (info.direct_port) directUrl = `${location.protocol}//${location.hostname}:${info.direct_port}/api/estop`;
      return;
    } catch {
      await new Promise((r) => setTimeout(r, 2000)); // the server restarting: ask again
    }
  }
}

function pressId() {
  return `${Date.now().toString(36)}-${Math.random().toString(36).slice(2, 12)}`;
}

/** POST the press to the listener: no headers, no body (a CORS "simple" request, no preflight). */
async function directPress(id) {
  let resp;
  try {
    resp = await fetch(`${directUrl}?press=${id}`, { method: "POST", mode: "cors", cache: "no-store" });
  } catch (err) {
    throw new Error(`Cannot reach the E-STOP listener (${err.message})`);
  }
  if (!resp.ok) throw new Error(`E-STOP listener answered ${resp.status}`);
  return resp.json();
}

export function bindEstop() {
  learnDirectRoute();
  const button = $("estop");
  // On the press, not the release: a click waits for the finger to lift. The click that
  // follows a pointer's press is the same stop (detail ≥ 1); a keyboard's Enter or Space
  // on the button makes a click with detail 0, which stops.
  button.addEventListener("pointerdown", (e) => { if (e.button === 0) triggerEstop(); });
  button.addEventListener("click", (e) => { if (e.detail === 0 || performance.now() - lastTrigger > 5000) triggerEstop(); });
  $("estop-clear").addEventListener("click", clearEstop);
  window.addEventListener("keydown", (e) => {
    if (e.key === "Escape") {
      e.preventDefault();
      if (!e.repeat) triggerEstop();
      return;
    }
    if (e.code !== "Space" || !spaceLatches(e.target)) return;
    e.preventDefault(); // also keeps a focused Arm/Start from being pressed on key-up
    if (!e.repeat) triggerEstop();
  }, { capture: true });
  window.addEventListener("keyup", (e) => {
    if (e.code === "Space" && movesRobot(e.target)) e.preventDefault();
  }, { capture: true });
}

async function triggerEstop() {
  lastTrigger = performance.now();
  ownAbortBegin(null);
  // The request first: the page's own updates (latch display, countdown, teleop) come after
  // it is on its way, so none of them delays the stop.
  const id = pressId();
  const routes = [api("POST", `/api/estop?press=${id}`, undefined, { auth: false })];
  if (directUrl) {
    // A listener that does not answer may have moved (a restart picks a free port if its
    // own is taken): ask again where it is, for the next press.
    routes.push(directPress(id).catch((err) => { directUrl = null; learnDirectRoute(); throw err; }));
  }
  // The first answer; a failure only if both routes failed (the first route's error shown).
  const request = Promise.any(routes).catch((agg) => { throw agg.errors[0]; });
  if (state.teleop) state.teleop.releaseAll();
  if (state.countdownAbort) state.countdownAbort.abort();
  setEstop(true);
  delete $("global-status").dataset.transient; // the stop's line stays until the stop is cleared
  try {
    const out = await request;
    ownAborted(out.aborted_trial);
    if (!state.estop) return; // cleared meanwhile: its answer is old news
    const t = out.aborted_trial ? state.trials.find((x) => x.id === out.aborted_trial) : null;
    const which = t ? `trial ${t.k} of ${t.n} (${t.participant_code})` : "the trial in progress";
    // saved false: the stop holds, storage failed (a full disk); the server retries the rest.
    showStatus($("global-status"), out.saved === false ? out.detail
      : out.aborted_trial ? `E-STOP: ${which} aborted and re-queued.` : "E-STOP latched: the robot is stopped.", "error");
  } catch (err) {
    showStatus($("global-status"), `E-STOP request failed (${err.message}) — use the robot's physical stop!`, "error");
  } finally {
    ownAbortEnd(null);
  }
  if (!$("app").hidden) loadTrials().catch(() => {});
}

async function clearEstop() {
  try {
    await api("POST", "/api/estop/clear");
    setEstop(false);
    // The latch's own line goes; "released" shows in the E-STOP box itself.
    showStatus($("global-status"), "");
  } catch (err) { apiErr(err); }
}

export function setEstop(on, robotOwn = false) {
  state.estop = on;
  $("estop").setAttribute("aria-pressed", String(on));
  $("estop-state").classList.toggle("latched", on);
  $("estop-text").textContent = on ? (robotOwn ? "Robot E-STOP engaged" : "E-STOP LATCHED — robot stopped") : "E-STOP released";
  $("estop-clear").hidden = !on;
  if (!$("app").hidden) renderCurrent(currentTrial());
}
