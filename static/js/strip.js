// Rolling strip charts (last ~20 s of a signal) on a canvas.

export class StripChart {
  /**
   * @param canvas  <canvas> element
   * @param opts    {label, unit, color, min, max (initial y range), window [s], clampMax}
   */
  constructor(canvas, opts) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.o = { window: 20, color: "#0b5cad", min: 0, max: 1, ...opts };
    this.t = [];
    this.v = [];
  }

  clear() { this.t = []; this.v = []; }

  /** Add a sample; a time that goes backwards (new trial, t reset to 0) clears the chart. */
  push(t, value) {
    if (this.t.length && t < this.t[this.t.length - 1] - 1e-9) this.clear();
    let v = value;
    if (v !== null && v !== undefined && this.o.clampMax !== undefined && v > this.o.clampMax) v = this.o.clampMax;
    this.t.push(t);
    this.v.push(v === undefined || v === null || !Number.isFinite(v) ? null : v);
    const cut = t - this.o.window;
    let i = 0;
    while (i < this.t.length && this.t[i] < cut) i++;
    if (i) { this.t.splice(0, i); this.v.splice(0, i); }
  }

  latest() { return this.v.length ? this.v[this.v.length - 1] : null; }

  draw() {
    const c = this.canvas, ctx = this.ctx;
    const dpr = window.devicePixelRatio || 1;
    const w = c.clientWidth, h = c.clientHeight;
    if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
      c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    const o = this.o;
    let lo = o.min, hi = o.max;
    for (const v of this.v) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (hi - lo < 1e-9) hi = lo + 1;
    const padL = 44, padR = 8, padT = 18, padB = 6;
    const t1 = this.t.length ? this.t[this.t.length - 1] : 0;
    const t0 = t1 - o.window;
    const X = (t) => padL + ((t - t0) / o.window) * (w - padL - padR);
    const Y = (v) => padT + (1 - (v - lo) / (hi - lo)) * (h - padT - padB);

    ctx.font = "11px system-ui, sans-serif";
    ctx.fillStyle = "#5b6470"; ctx.textAlign = "right";
    ctx.fillText(trim(hi), padL - 4, padT + 4);
    ctx.fillText(trim(lo), padL - 4, h - padB);
    ctx.strokeStyle = "#e1e5ea"; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.moveTo(padL, padT); ctx.lineTo(w - padR, padT); ctx.moveTo(padL, h - padB); ctx.lineTo(w - padR, h - padB);
    if (lo < 0 && hi > 0) { ctx.moveTo(padL, Y(0)); ctx.lineTo(w - padR, Y(0)); }
    ctx.stroke();

    ctx.strokeStyle = o.color; ctx.lineWidth = 2; ctx.beginPath();
    let pen = false;
    for (let i = 0; i < this.t.length; i++) {
      const v = this.v[i];
      if (v === null) { pen = false; continue; }
      const x = X(this.t[i]), y = Y(v);
      if (pen) ctx.lineTo(x, y); else ctx.moveTo(x, y);
      pen = true;
    }
    ctx.stroke();

    ctx.textAlign = "left"; ctx.fillStyle = "#1b1f24"; ctx.font = "600 12px system-ui, sans-serif";
    const last = this.latest();
    ctx.fillText(`${o.label}  ${last === null ? "—" : last.toFixed(2)} ${o.unit || ""}`, padL + 4, 13);
  }
}

function trim(x) {
  return Math.abs(x) >= 100 ? x.toFixed(0) : Math.abs(x) >= 10 ? x.toFixed(1) : x.toFixed(2);
}
