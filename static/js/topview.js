// 2D top view of the world (REP 103: x forward = screen right, y left = screen up).
// Walls, the oriented robot, pedestrians with velocity arrows, and the force breakdown.

export const FORCE_COLORS = {
  des: "#1a7f37",   // desired (goal-seeking) force
  soc: "#d55e00",   // social force(s) from pedestrians
  bnd: "#7b3fb5",   // boundary (wall) forces
  total: "#111111", // resultant
};
export const FORCE_LABELS = { des: "desired", soc: "social", bnd: "boundary", total: "total" };

const ROBOT_LEN = 0.62; // Scout Mini footprint [m], drawn only
const ROBOT_WID = 0.58;
const PED_RADIUS = 0.25;

/** Sum a force that may be [fx, fy] or a list of them ((N, 2)). */
export function forceVector(f) {
  if (!Array.isArray(f) || f.length === 0) return null;
  if (typeof f[0] === "number") return [Number(f[0]) || 0, Number(f[1]) || 0];
  let x = 0, y = 0;
  for (const v of f) { if (Array.isArray(v)) { x += Number(v[0]) || 0; y += Number(v[1]) || 0; } }
  return [x, y];
}

/**
 * Arrow length [m] for a force [N]: starts beyond the robot's body and grows with
 * log10(1 + |F| / 10 N), because forces span 1 N .. 10^4 N.
 */
export function forceLength(mag) {
  return mag <= 0 ? 0 : 0.5 + 0.6 * Math.log10(1 + mag / 10);
}

export class TopView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.bounds = null; // world box kept stable between ticks
    this.trail = [];
  }

  /**
   * World box around what matters — the robot, pedestrians within 15 m, the goal once
   * within 5 m — not the whole corridor (tens of metres long), so forces stay legible. Re-fitted only when something leaves the box or the box is
   * far too large, so the view does not jitter from tick to tick.
   */
  _fit(tick) {
    const xs = [], ys = [];
    if (tick.robot) { xs.push(tick.robot.x); ys.push(tick.robot.y); }
    for (const p of tick.peds || []) {
      if (!tick.robot || Math.hypot(p[0] - tick.robot.x, p[1] - tick.robot.y) < 15) { xs.push(p[0]); ys.push(p[1]); }
    }
    const g = tick.goal;
    if (Array.isArray(g) && g.length === 2 && g[0] !== null && (!tick.robot || Math.hypot(g[0] - tick.robot.x, g[1] - tick.robot.y) < 5)) {
      xs.push(g[0]); ys.push(g[1]);
    }
    if (!xs.length) for (const w of tick.walls || []) for (const p of w) { xs.push(p[0]); ys.push(p[1]); }
    if (!xs.length) { xs.push(-2, 2); ys.push(-2, 2); }
    const m = 1.5, minSpan = 8;
    let x0 = Math.min(...xs) - m, x1 = Math.max(...xs) + m, y0 = Math.min(...ys) - m, y1 = Math.max(...ys) + m;
    if (x1 - x0 < minSpan) { const c = (x0 + x1) / 2; x0 = c - minSpan / 2; x1 = c + minSpan / 2; }
    if (y1 - y0 < minSpan / 2) { const c = (y0 + y1) / 2; y0 = c - minSpan / 4; y1 = c + minSpan / 4; }
    const b = this.bounds;
    const outside = !b || x0 < b.x0 || x1 > b.x1 || y0 < b.y0 || y1 > b.y1;
    const tooBig = b && (x1 - x0) * (y1 - y0) < 0.4 * (b.x1 - b.x0) * (b.y1 - b.y0);
    if (outside || tooBig) {
      const pad = 1.0; // slack so small motions do not re-fit
      this.bounds = { x0: x0 - pad, x1: x1 + pad, y0: y0 - pad, y1: y1 + pad };
    }
  }

  reset() { this.bounds = null; this.trail = []; }

  draw(tick) {
    const c = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const w = c.clientWidth, h = c.clientHeight;
    if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
      c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
    }
    const ctx = this.ctx;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    if (!tick) {
      ctx.fillStyle = "#5b6470"; ctx.font = "15px system-ui, sans-serif"; ctx.textAlign = "center";
      ctx.fillText("Waiting for telemetry…", w / 2, h / 2);
      return;
    }
    this._fit(tick);
    const b = this.bounds;
    const s = Math.min(w / (b.x1 - b.x0), h / (b.y1 - b.y0));
    const ox = (w - s * (b.x1 - b.x0)) / 2, oy = (h - s * (b.y1 - b.y0)) / 2;
    const X = (x) => ox + (x - b.x0) * s;
    const Y = (y) => h - oy - (y - b.y0) * s;

    // 1 m grid
    ctx.strokeStyle = "#e8ebef"; ctx.lineWidth = 1;
    ctx.beginPath();
    for (let gx = Math.ceil(b.x0); gx <= b.x1; gx++) { ctx.moveTo(X(gx), Y(b.y0)); ctx.lineTo(X(gx), Y(b.y1)); }
    for (let gy = Math.ceil(b.y0); gy <= b.y1; gy++) { ctx.moveTo(X(b.x0), Y(gy)); ctx.lineTo(X(b.x1), Y(gy)); }
    ctx.stroke();
    // scale bar
    ctx.strokeStyle = "#5b6470"; ctx.lineWidth = 2; ctx.beginPath();
    ctx.moveTo(10, h - 12); ctx.lineTo(10 + s, h - 12); ctx.stroke();
    ctx.fillStyle = "#5b6470"; ctx.font = "12px system-ui, sans-serif"; ctx.textAlign = "left";
    ctx.fillText("1 m", 14 + s, h - 8);

    // walls
    ctx.strokeStyle = "#2d333b"; ctx.lineWidth = 4; ctx.lineCap = "round";
    for (const wseg of tick.walls || []) {
      ctx.beginPath(); ctx.moveTo(X(wseg[0][0]), Y(wseg[0][1])); ctx.lineTo(X(wseg[1][0]), Y(wseg[1][1])); ctx.stroke();
    }

    // goal zone
    if (Array.isArray(tick.goal) && tick.goal.length === 2 && tick.goal[0] !== null) {
      ctx.save();
      ctx.setLineDash([6, 4]);
      ctx.strokeStyle = "#1a7f37"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.arc(X(tick.goal[0]), Y(tick.goal[1]), Math.max(6, 0.5 * s), 0, 2 * Math.PI); ctx.stroke();
      ctx.restore();
      ctx.fillStyle = "#1a7f37"; ctx.font = "12px system-ui, sans-serif"; ctx.textAlign = "center";
      ctx.fillText("goal", X(tick.goal[0]), Y(tick.goal[1]) - Math.max(8, 0.5 * s) - 4);
    }

    // goal outside the view: say where it is
    if (tick.robot && Array.isArray(tick.goal) && tick.goal[0] !== null) {
      const gx = tick.goal[0], gy = tick.goal[1];
      if (gx < b.x0 || gx > b.x1 || gy < b.y0 || gy > b.y1) {
        const d = Math.hypot(gx - tick.robot.x, gy - tick.robot.y);
        ctx.fillStyle = "#1a7f37"; ctx.font = "600 12px system-ui, sans-serif";
        const right = gx > b.x1;
        ctx.textAlign = right ? "right" : "left";
        ctx.fillText(right ? `goal ${d.toFixed(1)} m →` : `← goal ${d.toFixed(1)} m`, right ? w - 8 : 8, 16);
      }
    }

    // robot trail
    const r = tick.robot;
    if (r) {
      const last = this.trail[this.trail.length - 1];
      if (!last || Math.hypot(last[0] - r.x, last[1] - r.y) > 0.03) this.trail.push([r.x, r.y]);
      if (this.trail.length > 1500) this.trail.shift();
      if (last && Math.hypot(last[0] - r.x, last[1] - r.y) > 3) this.trail = [[r.x, r.y]]; // teleported (reset)
      ctx.strokeStyle = "rgba(11,92,173,0.35)"; ctx.lineWidth = 2; ctx.beginPath();
      this.trail.forEach((p, i) => (i ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
      ctx.stroke();
    }

    // pedestrians + velocity arrows (1 s of motion)
    for (const p of tick.peds || []) {
      ctx.fillStyle = "#e69f00"; ctx.strokeStyle = "#7a5200"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.arc(X(p[0]), Y(p[1]), PED_RADIUS * s, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
      if (p.length >= 4) arrow(ctx, X(p[0]), Y(p[1]), X(p[0] + p[2]), Y(p[1] + p[3]), "#7a5200", 2.5);
    }

    if (r) {
      // robot body, oriented
      ctx.save();
      ctx.translate(X(r.x), Y(r.y));
      ctx.rotate(-r.theta);
      ctx.fillStyle = "#0b5cad"; ctx.strokeStyle = "#062f5a"; ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.rect(-ROBOT_LEN / 2 * s, -ROBOT_WID / 2 * s, ROBOT_LEN * s, ROBOT_WID * s);
      ctx.fill(); ctx.stroke();
      ctx.fillStyle = "#ffffff"; // heading wedge
      ctx.beginPath();
      ctx.moveTo(ROBOT_LEN / 2 * s, 0);
      ctx.lineTo(0, -ROBOT_WID / 3 * s);
      ctx.lineTo(0, ROBOT_WID / 3 * s);
      ctx.closePath(); ctx.fill();
      ctx.restore();

      // forces from the robot centre
      const f = tick.forces;
      if (f) {
        for (const key of ["des", "soc", "bnd", "total"]) {
          const v = forceVector(f[key]);
          if (!v) continue;
          const mag = Math.hypot(v[0], v[1]);
          if (mag < 1e-6) continue;
          const L = forceLength(mag);
          const ex = r.x + (v[0] / mag) * L, ey = r.y + (v[1] / mag) * L;
          arrow(ctx, X(r.x), Y(r.y), X(ex), Y(ey), FORCE_COLORS[key], key === "total" ? 3.5 : 2.5);
        }
      }
    }
  }
}

function arrow(ctx, x0, y0, x1, y1, color, width) {
  const dx = x1 - x0, dy = y1 - y0;
  const len = Math.hypot(dx, dy);
  if (len < 1) return;
  const ux = dx / len, uy = dy / len;
  const head = Math.min(10, len * 0.4);
  ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = width; ctx.lineCap = "round";
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1 - ux * head * 0.8, y1 - uy * head * 0.8); ctx.stroke();
  ctx.beginPath();
  ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - ux * head - uy * head * 0.5, y1 - uy * head + ux * head * 0.5);
  ctx.lineTo(x1 - ux * head + uy * head * 0.5, y1 - uy * head - ux * head * 0.5);
  ctx.closePath(); ctx.fill();
}
