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
 * Arrow length [m] for a force [N]: starts at the robot's edge and grows with
 * log10(1 + |F| / 10 N), because forces span 1 N .. 10^4 N.
 */
export function forceLength(mag) {
  return mag <= 0 ? 0 : 0.35 + 0.6 * Math.log10(1 + mag / 10);
}

export class TopView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.bounds = null; // world box kept stable between ticks
    this.trail = [];
  }

  /** World box that contains the walls, robot and pedestrians, grown only (no jitter). */
  _fit(tick) {
    const xs = [], ys = [];
    for (const w of tick.walls || []) for (const p of w) { xs.push(p[0]); ys.push(p[1]); }
    if (tick.robot) { xs.push(tick.robot.x); ys.push(tick.robot.y); }
    for (const p of tick.peds || []) { xs.push(p[0]); ys.push(p[1]); }
    if (!xs.length) { xs.push(-2, 2); ys.push(-2, 2); }
    const m = 1.0;
    const box = { x0: Math.min(...xs) - m, x1: Math.max(...xs) + m, y0: Math.min(...ys) - m, y1: Math.max(...ys) + m };
    const b = this.bounds;
    if (!b || box.x0 < b.x0 || box.x1 > b.x1 || box.y0 < b.y0 || box.y1 > b.y1) {
      this.bounds = b ? { x0: Math.min(b.x0, box.x0), x1: Math.max(b.x1, box.x1), y0: Math.min(b.y0, box.y0), y1: Math.max(b.y1, box.y1) } : box;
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
