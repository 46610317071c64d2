// Teleop: on-screen pad + WASD, moving only while a deadman is held
// (on-screen hold button or the Shift key). Sends {"deadman", "v", "omega", "t"} at 20 Hz
// over /ws/teleop. Releases (zero command, deadman false) on key/pointer release,
// window blur, page hide and a closed socket. The server caps speed again.

import { wsUrl } from "./api.js";

const PERIOD_MS = 50; // 20 Hz
const KEYMAP = { KeyW: "fwd", ArrowUp: "fwd", KeyS: "back", ArrowDown: "back", KeyA: "left", ArrowLeft: "left", KeyD: "right", ArrowRight: "right" };

export class Teleop {
  /**
   * @param opts {token, pad (element with [data-dir] buttons), deadmanButton, statusNode,
   *              vMax () => m/s, omegaMax () => rad/s, onState(state)}
   */
  constructor(opts) {
    this.o = opts;
    this.dirs = new Set();
    this.padDirs = new Set();
    this.shift = false;
    this.heldButton = false;
    this.ws = null;
    this.timer = null;
    this.connected = false;
    this.closedByUs = false;
    this._bind();
  }

  get deadman() { return this.shift || this.heldButton; }

  command() {
    if (!this.deadman) return { v: 0, omega: 0 };
    const d = new Set([...this.dirs, ...this.padDirs]);
    const vMax = this.o.vMax(), wMax = this.o.omegaMax();
    let v = 0, omega = 0;
    if (d.has("fwd")) v += vMax;
    if (d.has("back")) v -= vMax;
    if (d.has("left")) omega += wMax;
    if (d.has("right")) omega -= wMax;
    return { v, omega };
  }

  connect() {
    this.closedByUs = false;
    if (this.ws && this.ws.readyState <= 1) return;
    const ws = new WebSocket(wsUrl(`/ws/teleop?token=${encodeURIComponent(this.o.token())}`));
    this.ws = ws;
    ws.onopen = () => { this.connected = true; this._state(); };
    ws.onclose = () => {
      this.connected = false;
      this.releaseAll();
      this._state();
      if (!this.closedByUs) setTimeout(() => this.connect(), 1500);
    };
    ws.onerror = () => {};
    ws.onmessage = (ev) => {
      try { this.lastReply = JSON.parse(ev.data); } catch { /* ignore */ }
      this._state();
    };
    if (!this.timer) this.timer = setInterval(() => this._send(), PERIOD_MS);
  }

  disconnect() {
    this.closedByUs = true;
    this.releaseAll();
    this._send();
    if (this.ws) this.ws.close();
    clearInterval(this.timer);
    this.timer = null;
  }

  releaseAll() {
    this.dirs.clear();
    this.padDirs.clear();
    this.shift = false;
    this.heldButton = false;
    this._render();
  }

  _send() {
    const ws = this.ws;
    if (!ws || ws.readyState !== 1) return;
    const c = this.command();
    // t: the send time [ms]; the server's deadman counts from it, so a message that
    // waited in a queue cannot keep the robot moving.
    ws.send(JSON.stringify({ deadman: this.deadman, v: c.v, omega: c.omega, t: performance.timeOrigin + performance.now() }));
  }

  _state() {
    this._render();
    if (this.o.onState) this.o.onState({ connected: this.connected, deadman: this.deadman, reply: this.lastReply });
  }

  _render() {
    const { pad, deadmanButton } = this.o;
    if (deadmanButton) {
      deadmanButton.classList.toggle("held", this.deadman);
      deadmanButton.setAttribute("aria-pressed", String(this.deadman));
      deadmanButton.textContent = this.deadman ? "Deadman held — driving enabled" : "Hold to drive (or Shift)";
    }
    if (pad) {
      const d = new Set([...this.dirs, ...this.padDirs]);
      for (const b of pad.querySelectorAll("[data-dir]")) b.classList.toggle("active", d.has(b.dataset.dir));
    }
    if (this.o.statusNode) {
      const c = this.command();
      this.o.statusNode.textContent = `${this.connected ? "Teleop link up" : "Teleop link down"} · ` +
        `${this.deadman ? "deadman held" : "deadman released"} · v ${c.v.toFixed(2)} m/s, ω ${c.omega.toFixed(2)} rad/s`;
    }
  }

  _bind() {
    const { pad, deadmanButton } = this.o;
    const isTyping = (e) => e.target && (e.target.tagName === "INPUT" && !["checkbox", "radio", "range", "button"].includes(e.target.type) || e.target.tagName === "TEXTAREA" || e.target.tagName === "SELECT");
    window.addEventListener("keydown", (e) => {
      if (isTyping(e)) return;
      if (e.key === "Shift") { this.shift = true; this._render(); return; }
      const dir = KEYMAP[e.code];
      if (dir) { e.preventDefault(); this.dirs.add(dir); this._render(); }
    });
    window.addEventListener("keyup", (e) => {
      if (e.key === "Shift") { this.shift = false; this._render(); return; }
      const dir = KEYMAP[e.code];
      if (dir) { this.dirs.delete(dir); this._render(); }
    });
    const release = () => { this.releaseAll(); this._send(); };
    window.addEventListener("blur", release);
    document.addEventListener("visibilitychange", () => { if (document.hidden) release(); });

    if (deadmanButton) {
      const down = (e) => { e.preventDefault(); this.heldButton = true; deadmanButton.setPointerCapture?.(e.pointerId); this._render(); };
      const up = () => { this.heldButton = false; this._render(); this._send(); };
      deadmanButton.addEventListener("pointerdown", down);
      deadmanButton.addEventListener("pointerup", up);
      deadmanButton.addEventListener("pointercancel", up);
      deadmanButton.addEventListener("lostpointercapture", up);
      // Keyboard users: Enter held on the focused button acts as the deadman.
      deadmanButton.addEventListener("keydown", (e) => { if (e.key === "Enter") { e.preventDefault(); this.heldButton = true; this._render(); } });
      deadmanButton.addEventListener("keyup", (e) => { if (e.key === "Enter") { this.heldButton = false; this._render(); this._send(); } });
      deadmanButton.addEventListener("contextmenu", (e) => e.preventDefault());
    }
    if (pad) {
      for (const b of pad.querySelectorAll("[data-dir]")) {
        const dir = b.dataset.dir;
        const down = (e) => { e.preventDefault(); this.padDirs.add(dir); b.setPointerCapture?.(e.pointerId); this._render(); };
        const up = () => { this.padDirs.delete(dir); this._render(); };
        b.addEventListener("pointerdown", down);
        b.addEventListener("pointerup", up);
        b.addEventListener("pointercancel", up);
        b.addEventListener("lostpointercapture", up);
        b.addEventListener("contextmenu", (e) => e.preventDefault());
      }
    }
  }
}
