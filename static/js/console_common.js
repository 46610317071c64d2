// Shared by the parts of the experimenter console: the page state (study, participants,
// the selected participant's trials, the latest telemetry tick, E-STOP, busy flag), `$`,
// which trial the panel shows (`currentTrial`), how a variant is labelled, and error
// reporting (`apiErr`; a 401 returns to the login form, `showLogin`).

import { ApiError, setToken, showStatus } from "./api.js";

export const $ = (id) => document.getElementById(id);

export const state = {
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
  liveSimulated: null,  // the robot's own flag from telemetry (ZenohLink: pedsafe emulate there)
  teleop: null,      // the Teleop connection, once logged in (E-STOP releases it)
};

export function showLogin(message) {
  setToken(null);
  $("app").hidden = true;
  $("logout").hidden = true;
  $("login-panel").hidden = false;
  if (message) showStatus($("login-status"), message, "error");
  $("password").focus();
}

export function apiErr(err, node) {
  if (err instanceof ApiError && err.status === 401) { showLogin("Session expired: log in again."); return; }
  const target = node || $("global-status");
  showStatus(target, err.message, "error");
  // A failed request's line on the page goes at the next refresh that works (console.js).
  if (!node) target.dataset.transient = "1";
}

export function variantLabel(t) {
  return t.variant ? `${t.variant_code} · ${t.variant}` : t.variant_code;
}

export function currentTrial() {
  const ts = state.trials;
  const active = ts.find((t) => t.state === "armed" || t.state === "running");
  if (active) return active;
  const pinned = ts.find((t) => t.id === state.pinned);
  if (pinned) return pinned;
  return ts.find((t) => t.state === "finished") || ts.find((t) => t.state === "scheduled") || ts.at(-1) || null;
}
