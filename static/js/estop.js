// E-STOP: the button and the space bar (ignored while typing) latch a stop through
// POST /api/estop, which needs no token; it stays latched, also when the robot's own
// stop is engaged, until cleared.

import { api, showStatus } from "./api.js";
import { $, apiErr, currentTrial, state } from "./console_common.js";
import { loadTrials, renderCurrent } from "./schedule.js";

function isTextEntry(target) {
  if (!target || !target.tagName) return false;
  if (target.tagName === "TEXTAREA" || target.tagName === "SELECT") return true;
  return target.tagName === "INPUT" && !["checkbox", "radio", "range", "button", "submit"].includes(target.type);
}

export function bindEstop() {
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
  if (state.teleop) state.teleop.releaseAll();
  try {
    const out = await api("POST", "/api/estop", undefined, { auth: false });
    // saved false: the stop holds, storage failed (a full disk); the server retries the rest.
    showStatus($("global-status"), out.saved === false ? out.detail
      : out.aborted_trial ? `E-STOP: trial ${out.aborted_trial} aborted and re-queued.` : "E-STOP latched: the robot is stopped.", "error");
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

export function setEstop(on, robotOwn = false) {
  state.estop = on;
  $("estop").setAttribute("aria-pressed", String(on));
  $("estop-state").classList.toggle("latched", on);
  $("estop-text").textContent = on ? (robotOwn ? "Robot E-STOP engaged" : "E-STOP LATCHED — robot stopped") : "E-STOP released";
  $("estop-clear").hidden = !on;
  renderCurrent(currentTrial());
}
