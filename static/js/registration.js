// Participant registration form: the choices, the client-side checks (the same rules
// as the server's ParticipantIn) with errors shown per field, and POST /api/participants,
// whose 422/409 answers are shown on the fields too.

import { api, ApiError, showStatus } from "./api.js";
import { $, apiErr, state } from "./console_common.js";
import { loadParticipants } from "./schedule.js";

// Mirrors app/web/schemas.py (ParticipantIn); the server re-checks and its 422s are shown per field.
export const GENDERS = [["female", "Female"], ["male", "Male"], ["diverse", "Diverse"], ["undisclosed", "Prefer not to say"]];
export const EXPERIENCE = [["none", "None"], ["some", "Some"], ["regular", "Regular"]];
const CODE_RE = /^[A-Za-z0-9_-]+$/;

export function setupRegistration() {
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
}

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
