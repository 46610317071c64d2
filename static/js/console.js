// Experimenter console: login, study settings, registration, schedule, trial controls,
// live telemetry, E-STOP (button + space bar, latched), teleop and the 3D view slot.
// This file is the page's wiring (start-up, login, periodic refresh, teleop, 3D view);
// each part lives in its own module, imported below.

import { setupAborts } from "./aborts.js";
import { api, ApiError, el, getToken, setToken, showStatus } from "./api.js";
import { $, apiErr, showLogin, state } from "./console_common.js";
import { bindEstop } from "./estop.js";
import { EXPERIENCE, GENDERS, setupRegistration } from "./registration.js";
import { loadParticipants, loadTrials, participantLabel, selectParticipant, withdrawParticipant } from "./schedule.js";
import { loadStudy, renderStudy, setupStudyForm } from "./study_settings.js";
import { frame, setupTelemetry } from "./telemetry.js";
import { Teleop } from "./teleop.js";
import { onInvalid, onStart, trialAction } from "./trial_controls.js";

// ------------------------------------------------------------------ start-up and login

document.addEventListener("DOMContentLoaded", init);

async function init() {
  for (const [v, label] of GENDERS) $("reg-gender").append(el("option", { value: v }, label));
  for (const [v, label] of EXPERIENCE) $("reg-experience").append(el("option", { value: v }, label));
  $("login-form").addEventListener("submit", onLogin);
  $("logout").addEventListener("click", onLogout);
  bindEstop();
  setupAborts(() => loadTrials().catch(() => {}));
  if (getToken()) {
    try { await enter(); return; } catch (err) { if (!(err instanceof ApiError) || err.status !== 401) throw err; }
  }
  showLogin();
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
  if (state.teleop) state.teleop.disconnect();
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
  setupRegistration();
  $("participant-select").addEventListener("change", () => selectParticipant(Number($("participant-select").value)));
  $("btn-arm").addEventListener("click", () => trialAction("arm"));
  $("btn-disarm").addEventListener("click", () => trialAction("disarm"));
  $("btn-start").addEventListener("click", onStart);
  $("btn-abort").addEventListener("click", () => trialAction("abort"));
  $("btn-repeat").addEventListener("click", () => trialAction("repeat-now"));
  $("invalid-form").addEventListener("submit", onInvalid);
  $("put-back").addEventListener("click", onPutBack);
  $("withdraw").addEventListener("click", withdrawParticipant);
  await loadParticipants();
  loadView();
  setInterval(refresh, 1500);
  requestAnimationFrame(frame);
}

async function refresh() {
  if ($("app").hidden || state.busy) return;
  try {
    await loadTrials();
    const g = $("global-status");
    if (g.dataset.transient) { delete g.dataset.transient; showStatus(g, ""); }
    const p = state.participants.find((x) => x.id === state.pid);
    const done = state.trials.filter((t) => ["finished", "rated", "invalid"].includes(t.state)).length;
    if (p && p.done !== done) {
      p.done = done;
      const opt = $("participant-select").querySelector(`option[value="${p.id}"]`);
      if (opt) opt.textContent = participantLabel(p);
    }
    if (state.study && !state.study.frozen && state.trials.some((t) => t.state !== "scheduled")) {
      await loadStudy(); renderStudy();
    }
  } catch (err) { apiErr(err); }
}

// ------------------------------------------------------------------ teleop

function setupTeleop() {
  const speed = $("teleop-speed");
  speed.addEventListener("input", () => { $("teleop-speed-val").textContent = Number(speed.value).toFixed(2); });
  const teleop = new Teleop({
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
  state.teleop = teleop;
  teleop.connect();
}

// The emulator's reset: the robot back on the start mark without driving it there.
async function onPutBack() {
  $("put-back").disabled = true;
  try {
    await api("POST", "/api/teleop/put-back");
    showStatus($("put-back-status"), "The robot is back on the start mark.", "ok");
  } catch (err) { apiErr(err, $("put-back-status")); } finally { $("put-back").disabled = false; }
}

// ------------------------------------------------------------------ 3D view

async function loadView() {
  let url = null;
  // edit_url carries the experimenter's token: without it the view is read-only.
  try { const v = await api("GET", "/api/view"); url = v?.edit_url || v?.url || null; } catch { /* no viewer configured */ }
  if (url) {
    $("view-frame").src = url;
    $("view-panel").hidden = false;
  }
}
