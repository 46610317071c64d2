// The trial buttons: arm, disarm, start (with the audible 3-2-1 countdown that follows
// the server's), abort, and marking a finished trial invalid with a reason.

import { ownAbortBegin } from "./aborts.js";
import { api, showStatus } from "./api.js";
import { countdown } from "./beep.js";
import { $, apiErr, currentTrial, state } from "./console_common.js";
import { loadTrials, renderCurrent, showTrialError } from "./schedule.js";

export async function trialAction(action, body) {
  const t = currentTrial();
  if (!t) return;
  state.busy = true; renderCurrent(t);
  if (action === "abort") ownAbortBegin(t.id);
  try {
    const out = await api("POST", `/api/trials/${t.id}/${action}`, body);
    showStatus($("trial-status"), action === "repeat-now" ? `Trial ${out.k} of ${out.n} (the re-run) is next.`
      : `Trial ${out.k} of ${out.n}: ${out.state}.`, "ok");
    if (action !== "invalid") state.pinned = null;
  } catch (err) {
    if (err.status === 401) apiErr(err); else showTrialError(err.message);
  } finally {
    state.busy = false;
    await loadTrials().catch(() => {});
  }
}

export async function onStart() {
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
    if (err.name === "AbortError") { /* the E-STOP ended the countdown */ } else if (err.status === 401) apiErr(err);
    else showTrialError(err.message);
  } finally {
    overlay.hidden = true;
    state.countdownAbort = null;
    state.busy = false;
    state.pinned = null;
    await loadTrials().catch(() => {});
  }
}

export async function onInvalid(ev) {
  ev.preventDefault();
  const reason = $("invalid-reason").value.trim();
  if (!reason) {
    showStatus($("trial-status"), "reason: say why the trial is invalid (e.g. sensor recording problem).", "error");
    $("invalid-reason").setAttribute("aria-invalid", "true");
    $("invalid-reason").focus();
    return;
  }
  $("invalid-reason").removeAttribute("aria-invalid");
  await trialAction("invalid", { reason, requeue: $("invalid-requeue").checked });
  $("invalid-reason").value = "";
  $("invalid-requeue").checked = false;
}
