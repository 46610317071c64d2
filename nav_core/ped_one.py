"""The pedestrian model for exactly one pedestrian, in Python floats.

A line-by-line transcription of ``nav_core.pedestrian._accel`` for N = 1 (the paper's
experiment).  With one pedestrian numpy's per-call overhead (~0.5 µs for each of ~150
calls) is nearly all of the cost and would make the pedestrian as expensive as the
navigator; plain floats take a tenth of that.  It loops over wall segments only,
never over pedestrians, and tests/nav_core/test_pedestrian.py checks it against the
vectorized path on random states.  Change both together.
"""

from __future__ import annotations

import math

_hypot = math.hypot
_exp = math.exp


def _gate(x: float) -> float:
    return 0.0 if x < 0.0 else 1.0 if x > 1.0 else x


def _evasion(dx, dy, dist, wx, wy, hx, hy, clearance, horizon, reach, side, seen, m):
    ww = wx * wx + wy * wy
    t_star = -(dx * wx + dy * wy) / max(ww, 1e-9)
    mx = dx + wx * t_star
    my = dy + wy * t_star
    miss = _hypot(mx, my)
    act = (_gate(1.0 + (horizon - t_star) / m.ramp_t) * _gate(1.0 + (reach - dist) / m.ramp_r)
           * seen * (1.0 if t_star > 0.0 else 0.0))
    gap = max(clearance - miss, 0.0)
    speed = min(m.evade_speed_max, m.evade_gain * gap / max(t_star - m.t_margin, m.t_min)) * act
    bias = m.side_bias * side * _gate((t_star - m.t_commit) / m.ramp_t)
    bx = -mx - bias * hy
    by = -my + bias * hx
    scale = speed / max(_hypot(bx, by), 1e-9)
    return bx * scale, by * scale, act * min(gap / clearance, 1.0)


def accel_one(px, py, vx, vy, gx, gy, v0, tau, reach, horizon, clearance, side,
              rx, ry, rvx, rvy, walls, m) -> tuple[float, float]:
    """Acceleration (ax, ay) [m/s²] of one pedestrian; ``walls`` a list of segments
    ``((x0, y0), (x1, y1))``; the traits as floats; ``m`` the PedModel."""
    lam = m.anisotropy
    half = 0.5 * (1.0 - lam)
    cos_fov = math.cos(math.radians(m.fov_deg))
    tgx = gx - px
    tgy = gy - py
    dist_goal = _hypot(tgx, tgy)
    inv = 1.0 / max(dist_goal, 1e-9)
    ex = tgx * inv
    ey = tgy * inv
    hx = vx + 0.2 * ex
    hy = vy + 0.2 * ey
    inv = 1.0 / max(_hypot(hx, hy), 1e-9)
    hx *= inv
    hy *= inv

    dx = rx - px
    dy = ry - py
    dist_r = _hypot(dx, dy)
    inv = 1.0 / max(dist_r, 1e-9)
    cos_r = (hx * dx + hy * dy) * inv
    f = m.a_robot * _exp((m.radius + m.robot_radius - dist_r) / m.b_robot) \
        * (lam + half * (1.0 + cos_r)) * inv
    ax = -f * dx
    ay = -f * dy
    if m.anticipation:
        seen = max(_gate((cos_r - cos_fov) / 0.3), _gate(m.hearing_range + 0.5 - dist_r))
        evx, evy, threat = _evasion(dx, dy, dist_r, rvx - vx, rvy - vy, hx, hy, clearance,
                                    horizon, reach, side, seen, m)

    geometry = []
    for (x0, y0), (x1, y1) in walls:
        abx = x1 - x0
        aby = y1 - y0
        len2 = max(abx * abx + aby * aby, 1e-12)
        apx = px - x0
        apy = py - y0
        s = _gate((apx * abx + apy * aby) / len2)
        wdx = apx - s * abx
        wdy = apy - s * aby
        d_w = _hypot(wdx, wdy)
        inv = 1.0 / max(d_w, 1e-9)
        geometry.append((d_w, wdx * inv, wdy * inv))
    vdx = v0 * ex
    vdy = v0 * ey
    if m.anticipation:
        cap = min(1.0, m.evade_speed_max / max(_hypot(evx, evy), 1e-12))
        evx *= cap
        evy *= cap
        if geometry:
            span = max(m.wall_comfort - m.radius, 1e-6)
            sx = sy = 0.0
            for d_w, nx, ny in geometry:
                toward = min(evx * nx + evy * ny, 0.0) * _gate((m.wall_comfort - d_w) / span)
                sx += toward * nx
                sy += toward * ny
            evx -= sx
            evy -= sy
        slow = v0 * (1.0 - m.slowdown * threat)
        vdx = slow * ex + evx
        vdy = slow * ey + evy
        cap = min(1.0, m.speed_cap * v0 / max(_hypot(vdx, vdy), 1e-12))
        vdx *= cap
        vdy *= cap
    walking = 1.0 if dist_goal >= m.goal_tolerance else 0.0
    ax += (walking * vdx - vx) / tau
    ay += (walking * vdy - vy) / tau
    if geometry:
        sx = sy = 0.0
        for d_w, nx, ny in geometry:
            fw = m.a_wall * _exp((m.radius - d_w) / m.b_wall)
            sx += fw * nx
            sy += fw * ny
        ax += sx
        ay += sy
    return ax, ay
