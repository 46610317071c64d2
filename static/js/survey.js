// Participant survey (tablet first). Shows only "Trial k of n" and the four items;
// never the variant. One submission per trial; then waits for the next finished trial.

import { api, ApiError, el, showStatus } from "./api.js";

const $ = (id) => document.getElementById(id);
const POLL_MS = 2000;
const CONFIRM_MS = 3500;

export const ITEMS = [
  { key: "comfort", question: "How comfortable did you feel while passing the robot?", low: "Very uncomfortable", high: "Very comfortable" },
  { key: "smoothness", question: "How smooth was the robot's movement?", low: "Very jerky", high: "Very smooth" },
  { key: "distance", question: "How appropriate was the distance the robot kept from you?", low: "Very inappropriate", high: "Very appropriate" },
  { key: "speed", question: "How comfortable were you with the robot's speed?", low: "Very uncomfortable", high: "Very comfortable" },
];

const params = new URLSearchParams(location.search);
const token = params.get("token");
let current = null; // {id, k, n} of the trial being rated
let pollTimer = null;
let submitting = false;

document.addEventListener("DOMContentLoaded", () => {
  buildForm();
  $("survey-form").addEventListener("submit", onSubmit);
  if (!token) {
    $("trial-title").textContent = "Survey";
    message("This page needs the personal link from the experimenter.");
    return;
  }
  poll();
});

function buildForm() {
  const box = $("items");
  for (const item of ITEMS) {
    const fs = el("fieldset", { class: "likert", id: `item-${item.key}`, "aria-describedby": `anchors-${item.key}` },
      el("legend", {}, item.question));
    const opts = el("div", { class: "options" });
    for (let v = 1; v <= 5; v++) {
      const anchor = v === 1 ? item.low : v === 5 ? item.high : null;
      opts.append(el("label", { class: "option" },
        el("input", { type: "radio", name: item.key, value: v, required: true, "aria-label": `${v}${anchor ? ` — ${anchor}` : ""}` }),
        el("span", { "aria-hidden": "true" }, String(v), anchor ? el("small", {}, anchor) : null)));
    }
    fs.append(opts, el("div", { class: "visually-hidden", id: `anchors-${item.key}` },
      el("span", {}, `1 = ${item.low}`), el("span", {}, `5 = ${item.high}`)));
    box.append(fs);
  }
  // Answering a question clears its "please answer" mark.
  box.addEventListener("change", (e) => {
    const fs = e.target.closest("fieldset");
    if (fs) fs.removeAttribute("aria-invalid");
    if (!box.querySelector("fieldset[aria-invalid=true]")) showStatus($("form-status"), "");
  });
}

function message(text, html) {
  $("survey-form").hidden = true;
  const m = $("message");
  m.replaceChildren(...(html || [text]));
  m.hidden = false;
}

function schedule() {
  clearTimeout(pollTimer);
  pollTimer = setTimeout(poll, POLL_MS);
}

async function poll() {
  if (submitting) return;
  try {
    const cur = await api("GET", "/api/survey/current", undefined, { token });
    if (cur.status === "rate") {
      if (!current || current.id !== cur.trial.id) showTrial(cur.trial);
    } else {
      current = null;
      $("trial-title").textContent = cur.total ? `${cur.rated} of ${cur.total} trials rated` : "Survey";
      if (cur.status === "done") {
        message(null, [el("span", { class: "tick", "aria-hidden": "true" }, "✓"), "All trials are rated. Thank you for taking part!"]);
        return; // nothing more will come
      }
      message(null, [el("strong", {}, "Please wait."), el("br"), "The questions for your next trial appear here when it is finished."]);
    }
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) {
      $("trial-title").textContent = "Survey";
      message("This link is not valid. Please ask the experimenter.");
      return;
    }
    message(`Connection problem (${err.message}). Retrying…`);
  }
  schedule();
}

function showTrial(trial) {
  current = trial;
  const form = $("survey-form");
  form.reset();
  for (const fs of form.querySelectorAll("fieldset")) fs.removeAttribute("aria-invalid");
  showStatus($("form-status"), "");
  $("trial-title").textContent = `Trial ${trial.k} of ${trial.n}`;
  $("message").hidden = true;
  form.hidden = false;
  // Focus goes to the title (read out by a screen reader), not to an answer: a focus ring
  // on option 1 looked like a pre-chosen answer on the participant's tablet.
  $("trial-title").focus({ preventScroll: true });
  window.scrollTo(0, 0);
}

async function onSubmit(ev) {
  ev.preventDefault();
  if (!current || submitting) return;
  const form = $("survey-form");
  const body = {};
  const missing = [];
  for (const item of ITEMS) {
    const checked = form.querySelector(`input[name=${item.key}]:checked`);
    const fs = $(`item-${item.key}`);
    if (checked) { body[item.key] = Number(checked.value); fs.removeAttribute("aria-invalid"); }
    else { missing.push(item); fs.setAttribute("aria-invalid", "true"); }
  }
  if (missing.length) {
    showStatus($("form-status"), `Please answer every question (${missing.length} left).`, "error");
    $(`item-${missing[0].key}`).querySelector("input").focus();
    return;
  }
  submitting = true;
  const trial = current;
  form.querySelector("button[type=submit]").disabled = true;
  try {
    await api("POST", `/api/trials/${trial.id}/survey`, body, { token });
    current = null;
    message(null, [el("span", { class: "tick", "aria-hidden": "true" }, "✓"),
      `Thank you — your answers for trial ${trial.k} of ${trial.n} are saved.`]);
    setTimeout(() => { submitting = false; poll(); }, CONFIRM_MS);
  } catch (err) {
    submitting = false;
    if (err instanceof ApiError && err.status === 409) {
      current = null;
      message("These answers were already recorded for this trial.");
      schedule();
    } else {
      showStatus($("form-status"), `Could not save your answers: ${err.message}. Please try again.`, "error");
    }
  } finally {
    form.querySelector("button[type=submit]").disabled = false;
  }
}
