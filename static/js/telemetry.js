// Live telemetry over /ws/telemetry: the top view, the strip charts (v, ω, PTTC,
// distance), the health readout (link, sensor ages, loop timing) and the update rate;
// a tick also syncs the E-STOP latch and refreshes the schedule when a trial changes phase.

import { noteTick } from "./aborts.js";
import { el, fmt, getToken, wsUrl } from "./api.js";
import { $, showLogin, state } from "./console_common.js";
import { setEstop } from "./estop.js";
import { loadTrials } from "./schedule.js";
import { loadStudy } from "./study_settings.js";
import { StripChart } from "./strip.js";
import { paintLegend, TopView } from "./topview.js";

let topview, strips;

export function setupTelemetry() {
  topview = new TopView($("topview"));
  paintLegend(document);
  strips = {
    v: new StripChart($("strip-v"), { label: "speed v", unit: "m/s", color: "#0b5cad", min: 0, max: 1 }),
    w: new StripChart($("strip-w"), { label: "ω", unit: "rad/s", color: "#7b3fb5", min: -0.5, max: 0.5 }),
    pttc: new StripChart($("strip-pttc"), { label: "PTTC (min)", unit: "s", color: "#d55e00", min: 0, max: 5, clampMax: 10 }),
    dist: new StripChart($("strip-dist"), { label: "distance", unit: "m", color: "#1a7f37", min: 0, max: 5 }),
  };
  connectTelemetry();
}

function connectTelemetry() {
  const ws = new WebSocket(wsUrl(`/ws/telemetry?token=${encodeURIComponent(getToken())}&hz=25`));
  state.ws = ws;
  ws.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch { return; }
    if (msg.type !== "tick") return;
    onTick(msg);
  };
  ws.onclose = (ev) => {
    state.tick = null;
    $("tele-rate").textContent = "offline";
    $("tele-rate").className = "chip bad";
    if (ev.code === 4401) { showLogin("Session expired: log in again."); return; }
    if (!$("app").hidden) setTimeout(connectTelemetry, 1500);
  };
}

function onTick(msg) {
  state.tick = msg;
  noteTick(msg);
  const now = performance.now();
  state.wsTimes.push(now);
  while (state.wsTimes.length && state.wsTimes[0] < now - 2000) state.wsTimes.shift();
  const t = msg.t ?? 0;
  const r = msg.robot || {};
  strips.v.push(t, r.v);
  strips.w.push(t, r.omega);
  const pt = (msg.pttc || []).filter((x) => x !== null && x > 0);
  strips.pttc.push(t, pt.length ? Math.min(...pt) : null);
  strips.dist.push(t, msg.dist);
  const robotEstop = Boolean(msg.health && msg.health.estop);
  const latched = Boolean(msg.estop) || robotEstop;
  if (latched !== state.estop) setEstop(latched, robotEstop && !msg.estop);
  if (msg.simulated !== state.liveSimulated) {  // pedsafe emulate came or went (the zenoh link)
    state.liveSimulated = msg.simulated;
    if (msg.simulated) $("sim-badge").hidden = false;
    else loadStudy().catch(() => {});  // the study's own flag decides then (a demo's stays on)
  }
  // A trial changing phase (armed → countdown → running → ended) refreshes the schedule.
  const key = msg.trial ? `${msg.trial.id}:${msg.trial.state}` : "";
  if (key !== state.lastTrialKey) {
    state.lastTrialKey = key;
    if (!state.busy) loadTrials().catch(() => {});
  }
  $("put-back-row").hidden = !msg.put_back;
  renderHealth(msg);
}

function ms(x) { return x === null || x === undefined ? "—" : `${x.toFixed(1)} ms`; }
function age(x) { return x === null || x === undefined ? "—" : `${(x * 1000).toFixed(0)} ms`; }

function renderHealth(msg) {
  const h = msg.health || {};
  const l = msg.loop || {};
  const r = msg.robot || {}, c = msg.cmd || {};
  $("h-robot").textContent = `v ${fmt(r.v)} m/s · ω ${fmt(r.omega)} rad/s · command v ${fmt(c.v)} m/s, ω ${fmt(c.omega)} rad/s` +
    (msg.dist === null || msg.dist === undefined ? "" : ` · distance ${fmt(msg.dist)} m`);
  $("h-robot").dataset.v = r.v ?? "";
  const lt = msg.trial ? state.trials.find((x) => x.id === msg.trial.id) : null;
  const which = lt ? `${lt.participant_code} trial ${lt.k} of ${lt.n}` : "trial of another participant";
  $("h-mode").textContent = `${msg.mode}${msg.trial ? ` · ${which} ${msg.trial.state}` : ""}`;
  $("h-link").replaceChildren(el("span", { class: `chip ${h.ok ? "ok" : "bad"}` }, h.ok ? "healthy" : "not healthy"),
    ` ${h.link_up ? "link up" : "link down"}${h.battery_voltage ? ` · battery ${h.battery_voltage.toFixed(1)} V` : ""}`);
  $("h-odom").textContent = age(h.odom_age);
  $("h-perc").textContent = age(h.perception_age);
  $("h-period").textContent = `${ms(l.period_p50_ms)} / ${ms(l.period_p99_ms)}${l.nominal_period_ms ? ` (nominal ${l.nominal_period_ms.toFixed(1)} ms)` : ""}`;
  $("h-compute").textContent = `${ms(l.compute_p50_ms)} / ${ms(l.compute_p99_ms)}`;
  $("h-jitter").textContent = `${ms(l.jitter_p99_ms)}${l.overruns ? ` · ${l.overruns} overruns` : ""}`;
  const lat = msg.latency;
  $("h-latency").textContent = !lat ? "— (simulated: sensed at the tick)"
    : lat.latency_n ? `${ms(lat.sample_to_cmd_p50_ms)} / ${ms(lat.sample_to_cmd_p99_ms)} (last ${lat.latency_n} commands)`
    : "— (no command yet)";
  const rt = realtimeStatus(msg.realtime);
  $("h-realtime").replaceChildren(...(rt.chip ? [el("span", { class: `chip ${rt.chip === "on" ? "ok" : "bad"}` },
    rt.chip), " "] : []), rt.text);
  $("h-reasons").textContent = (h.reasons || []).join("; ") || "none";
  const st = storageStatus(msg.storage);
  $("h-storage").replaceChildren(...(st.chip ? [el("span", { class: `chip ${st.chip === "ok" ? "ok" : "bad"}` },
    st.chip), " "] : []), st.text);
}

// The lab's storage as {chip, text}: a refused commit names the trials whose results wait
// for it (retried until they are saved), and a data folder short of space says so before arm.
export function storageStatus(s) {
  if (!s) return { chip: null, text: "—" };
  const free = s.free_bytes === null || s.free_bytes === undefined ? "" : `${(s.free_bytes / 2 ** 20).toFixed(0)} MB free`;
  if (!s.ok) {
    const waiting = s.pending.map((p) => p.trial_id === null ? p.what : `trial ${p.trial_id} ${p.what}`).join(", ");
    const unsaved = s.unsaved_series.length ? ` · series in memory only: trial ${s.unsaved_series.join(", ")}` : "";
    return { chip: "failing", text: `${s.error} · not saved yet: ${waiting || "—"} (retrying)${unsaved}${free ? ` · ${free}` : ""}` };
  }
  if (s.free_bytes !== null && s.free_bytes < s.min_free_bytes) {
    return { chip: "low", text: `${free}: arming needs ${(s.min_free_bytes / 2 ** 20).toFixed(0)} MB` };
  }
  return { chip: "ok", text: free };
}

// The link's real-time report (robot.toml [realtime], serve --realtime) as {chip, text}:
// chip null for a link without a real-time path; anything but "on" means part of the sensor-to-command path runs at ordinary
// priority, and its latency tail is the machine's scheduler's.
export function realtimeStatus(rt) {
  if (!rt) return { chip: null, text: "— (this link has no real-time path)" };
  if (!rt.priority) return { chip: "off", text: "priority 0 (robot.toml [realtime] or serve --realtime)" };
  const n = rt.threads.length;
  const on = `SCHED_FIFO ${rt.priority} on ${n} thread${n === 1 ? "" : "s"}`;
  if (rt.refused) return { chip: n ? "partial" : "off", text: `${n ? on + "; " : ""}refused: ${rt.refused}` };
  if (!n) return { chip: "off", text: `SCHED_FIFO ${rt.priority} asked; no thread on it yet` };
  return { chip: "on", text: on };
}

export function frame() {
  topview.draw(state.tick);
  for (const s of Object.values(strips)) s.draw();
  const w = state.wsTimes;
  const hz = w.length > 1 ? (w.length - 1) / ((w[w.length - 1] - w[0]) / 1000) : 0;
  if (state.tick) {
    $("tele-rate").textContent = `live ${hz.toFixed(0)} Hz · ${state.tick.mode}`;
    $("tele-rate").className = `chip ${hz >= 10 ? "ok" : "bad"}`;
  }
  requestAnimationFrame(frame);
}
