// Study settings form: variants, repeats, timeout, blinding and each variant's
// parameters, loaded from and saved to /api/study; locked (except blinding) once the
// first trial has run.

import { api, el, showStatus } from "./api.js";
import { $, apiErr, state } from "./console_common.js";
import { loadParticipants } from "./schedule.js";

const ALL_VARIANTS = ["SFM", "TSFM", "PSFM", "PTSFM"];

export async function loadStudy() {
  state.study = await api("GET", "/api/study");
  $("sim-badge").hidden = !state.study.simulated;
  return state.study;
}

export function setupStudyForm() {
  renderStudy();
  $("study-form").addEventListener("submit", onSaveStudy);
}

export function renderStudy() {
  const s = state.study;
  const box = $("study-variants");
  // The paper's four, then the study's own navigators (settings "navigators", by name).
  const all = [...ALL_VARIANTS, ...Object.keys(s.navigators || {})];
  box.replaceChildren(...all.map((v) => el("label", { class: "check", title: (s.navigators || {})[v] || null },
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
    const spec = (s.navigators || {})[v];
    if (spec) {  // a navigator of the study's own: it carries its parameters itself
      params.append(el("details", {}, el("summary", {}, `Navigator · ${v}`),
        el("p", { class: "hint" }, "Your own navigator ", el("code", {}, spec), " (no parameters here).")));
      continue;
    }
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
  // Unblinding cannot be undone for what the experimenter has seen: ask first (the server
  // writes it to the audit log with the time).
  if (s.blinded && !body.blinded && !window.confirm("Unblind the study? Every trial's variant is shown from now on, "
      + "and the unblinding is written to the audit log with the time.")) {
    $("study-blinded").checked = true;
    showStatus($("study-status"), "Still blinded: unblinding was cancelled.", "info");
    return;
  }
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
