"""The lockstep batch's pedestrian step compiled (numba), for the simulator's inner loop.

Why it exists: nav_core.ped_law steps a batch's pedestrians with ~150 numpy calls per
tick whatever the batch's size, and at the batch sizes a sweep runs (tens of trials, one
pedestrian each) those calls' overhead, not the arithmetic, was half of a tick. This is
the same law as loops over trials and pedestrians, compiled once (``cache=True``: later
processes load it from ``__pycache__``) and only when a batch first needs it, so
importing nav_core does not import numba.

It gives the numbers of nav_core.ped_law bit for bit (tests/nav_core/test_lockstep.py):
each expression is written in the same order, ``math.exp`` / ``math.hypot`` here are the
C library's as numpy's are, the one-pedestrian path uses CPython's ``math.hypot``
algorithm (``_py_hypot``), and each sum runs in the order numpy summed it. Where that
order is numpy's pairwise sum over many terms (more than 8 walls) or a sorted neighbour
list (crowds above 64), ``available`` says no and the array version runs instead.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import numpy as np

from nav_core.jit import have_numba
from nav_core.ped_model import PedModel

__all__ = ["available", "stacked_traits", "step", "step_stacked"]

_MAX_PEDS = 64  # the array version's dense all-pairs search, summed in index order
_MAX_WALLS = 8  # numpy's row sum runs left to right up to 8 terms; beyond, pairwise


def available(n_peds: int, n_walls: int) -> bool:
    """Whether the compiled step reproduces the array version for this batch shape (and
    numba is installed)."""
    return n_peds <= _MAX_PEDS and n_walls <= _MAX_WALLS and have_numba()


@lru_cache(maxsize=32)
def _constants(m: PedModel) -> np.ndarray:
    return np.array([m.radius, m.robot_radius, m.a_ped, m.b_ped, m.a_wall, m.b_wall, m.a_robot,
                     m.b_robot, m.anisotropy, m.evade_speed_max, m.evade_gain, m.t_margin,
                     m.t_min, m.side_bias, m.t_commit, m.slowdown, math.cos(math.radians(m.fov_deg)),
                     m.hearing_range, m.ramp_t, m.ramp_r, m.ped_clearance, m.ped_range, m.ped_share,
                     m.k_body, m.wall_comfort, m.noise, m.speed_cap, m.goal_tolerance,
                     1.0 if m.anticipation else 0.0])


_COMPILE_LOCK = threading.Lock()  # _jit_helpers rebinds globals: one compile at a time


@lru_cache(maxsize=1)
def _compiled():
    from numba import njit  # here, not at import: numba takes a second to import

    with _COMPILE_LOCK:  # lru_cache alone lets two threads in at once
        _jit_helpers()
        return njit(cache=True)(_step_impl)


def step(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt: float, noise, model: PedModel,
         waiting) -> tuple[np.ndarray, np.ndarray]:
    """``nav_core.pedestrian.step_lockstep``'s step (same arguments), compiled."""
    return step_stacked(pos, vel, goals, stacked_traits(traits),
                        np.concatenate([robot_pos, robot_vel], axis=1), walls, dt, noise, model,
                        waiting)


def stacked_traits(traits) -> np.ndarray:
    """The traits as the kernel reads them: (6, L, N) floats (a batch keeps them across
    ticks)."""
    return np.stack([traits.desired_speed, traits.relaxation_time, traits.reaction_range,
                     traits.reaction_time, traits.clearance, traits.side]).astype(float)


def step_stacked(pos, vel, goals, tr, robot, walls, dt: float, noise, model: PedModel,
                 waiting) -> tuple[np.ndarray, np.ndarray]:
    """``step`` with the traits stacked (``stacked_traits``) and the robots' (L, 4) rows
    x, y, v_x, v_y."""
    l_, n = pos.shape[:2]
    use_noise = noise is not None
    use_wait = waiting is not None
    return _compiled()(np.ascontiguousarray(pos, float), np.ascontiguousarray(vel, float),
                       np.ascontiguousarray(goals, float), tr, np.ascontiguousarray(robot, float),
                       np.ascontiguousarray(walls, float), float(dt),
                       np.ascontiguousarray(noise, float) if use_noise else np.zeros((l_, 2, n)),
                       use_noise, waiting if use_wait else np.zeros((l_, n), np.bool_), use_wait,
                       _constants(model))


def _step_impl(pos, vel, goals, tr, robot, walls, dt, noise, use_noise, waiting, use_wait, c):
    radius, robot_radius, a_ped, b_ped, a_wall, b_wall = c[0], c[1], c[2], c[3], c[4], c[5]
    a_robot, b_robot, lam = c[6], c[7], c[8]
    u_max, gain, t_margin, t_min, side_bias, t_commit = c[9], c[10], c[11], c[12], c[13], c[14]
    slowdown, cos_fov, hearing, ramp_t, ramp_r = c[15], c[16], c[17], c[18], c[19]
    ped_clear, ped_range, ped_share, k_body, comfort = c[20], c[21], c[22], c[23], c[24]
    speed_cap, goal_tol, anticipation = c[26], c[27], c[28] > 0.5
    half = 0.5 * (1.0 - lam)
    r2 = ped_range * ped_range
    span = max(comfort - radius, 1e-6)
    n_b, n = pos.shape[0], pos.shape[1]
    n_w = walls.shape[1]
    one = n == 1
    new_pos = np.empty_like(pos)
    new_vel = np.empty_like(vel)
    hx_all = np.empty(n)
    hy_all = np.empty(n)
    d_w = np.empty(n_w)
    nwx = np.empty(n_w)
    nwy = np.empty(n_w)
    tw = np.empty(n_w)
    for b in range(n_b):
        rx, ry, rvx, rvy = robot[b, 0], robot[b, 1], robot[b, 2], robot[b, 3]
        for i in range(n):  # headings first: a neighbour's pair term reads its own
            px, py, vx, vy = pos[b, i, 0], pos[b, i, 1], vel[b, i, 0], vel[b, i, 1]
            tgx = goals[b, i, 0] - px
            tgy = goals[b, i, 1] - py
            inv = 1.0 / max(_hyp(tgx, tgy, one), 1e-9)
            hx = vx + 0.2 * (tgx * inv)
            hy = vy + 0.2 * (tgy * inv)
            inv = 1.0 / max(_hyp(hx, hy, one), 1e-9)
            hx_all[i] = hx * inv
            hy_all[i] = hy * inv
        for i in range(n):
            px, py, vx, vy = pos[b, i, 0], pos[b, i, 1], vel[b, i, 0], vel[b, i, 1]
            v0, tau, reach, horizon, clearance, side = (tr[0, b, i], tr[1, b, i], tr[2, b, i],
                                                        tr[3, b, i], tr[4, b, i], tr[5, b, i])
            tgx = goals[b, i, 0] - px
            tgy = goals[b, i, 1] - py
            dist_goal = _hyp(tgx, tgy, one)
            inv = 1.0 / max(dist_goal, 1e-9)
            ex = tgx * inv
            ey = tgy * inv
            hx = hx_all[i]
            hy = hy_all[i]
            dx = rx - px
            dy = ry - py
            dist_r = _hyp(dx, dy, one)
            inv = 1.0 / max(dist_r, 1e-9)
            cos_r = (hx * dx + hy * dy) * inv
            f = a_robot * math.exp((radius + robot_radius - dist_r) / b_robot) \
                * (lam + half * (1.0 + cos_r)) * inv
            ax = -f * dx
            ay = -f * dy
            evx = evy = threat = 0.0
            if anticipation:
                seen = max(_gate((cos_r - cos_fov) / 0.3), _gate(hearing + 0.5 - dist_r))
                evx, evy, threat = _evasion(dx, dy, dist_r, rvx - vx, rvy - vy, hx, hy, clearance,
                                            horizon, reach, side, seen, u_max, gain, t_margin,
                                            t_min, side_bias, t_commit, ramp_t, ramp_r, one)
            if n > 1:
                fx = fy = sx = sy = 0.0
                for j in range(n):
                    pdx = pos[b, j, 0] - px
                    pdy = pos[b, j, 1] - py
                    d2 = pdx * pdx + pdy * pdy
                    if j == i or not d2 < r2:
                        continue
                    dist = math.sqrt(d2)
                    inv = 1.0 / dist
                    cos_p = (hx * pdx + hy * pdy) * inv
                    mag = (a_ped * math.exp((2.0 * radius - dist) / b_ped)
                           * (lam + half * (1.0 + cos_p))
                           + k_body * max(2.0 * radius - dist, 0.0)) * inv
                    fx = fx + mag * pdx
                    fy = fy + mag * pdy
                    if anticipation:
                        pex, pey, _ = _evasion(pdx, pdy, dist, vel[b, j, 0] - vx, vel[b, j, 1] - vy,
                                               hx, hy, ped_clear, horizon, ped_range, side,
                                               _gate((cos_p - cos_fov) / 0.3), u_max, gain,
                                               t_margin, t_min, side_bias, t_commit, ramp_t,
                                               ramp_r, False)
                        sx = sx + pex
                        sy = sy + pey
                ax = ax - fx
                ay = ay - fy
                if anticipation:
                    evx = evx + ped_share * sx
                    evy = evy + ped_share * sy
            for k in range(n_w):
                x0, y0 = walls[b, k, 0, 0], walls[b, k, 0, 1]
                abx = walls[b, k, 1, 0] - x0
                aby = walls[b, k, 1, 1] - y0
                len2 = max(abx * abx + aby * aby, 1e-12)
                apx = px - x0
                apy = py - y0
                s = _gate((apx * abx + apy * aby) / len2)
                wdx = apx - s * abx
                wdy = apy - s * aby
                d_w[k] = _hyp(wdx, wdy, one)
                inv = 1.0 / max(d_w[k], 1e-9)
                nwx[k] = wdx * inv
                nwy[k] = wdy * inv
            vdx = v0 * ex
            vdy = v0 * ey
            if anticipation:
                cap = min(1.0, u_max / max(_hyp(evx, evy, one), 1e-12))
                evx = evx * cap
                evy = evy * cap
                if n_w:
                    for k in range(n_w):
                        tw[k] = min(evx * nwx[k] + evy * nwy[k], 0.0) * _gate((comfort - d_w[k]) / span)
                    evx = evx - _wall_sum(tw, nwx, one)
                    evy = evy - _wall_sum(tw, nwy, one)
                slow = v0 * (1.0 - slowdown * threat)
                vdx = slow * ex + evx
                vdy = slow * ey + evy
                cap = min(1.0, speed_cap * v0 / max(_hyp(vdx, vdy, one), 1e-12))
                vdx = vdx * cap
                vdy = vdy * cap
            walking = 1.0 if dist_goal >= goal_tol else 0.0
            ax = ax + (walking * vdx - vx) / tau
            ay = ay + (walking * vdy - vy) / tau
            if n_w:
                for k in range(n_w):
                    tw[k] = a_wall * math.exp((radius - d_w[k]) / b_wall)
                ax = ax + _wall_sum(tw, nwx, one)
                ay = ay + _wall_sum(tw, nwy, one)
            if use_noise:
                ax = ax + noise[b, 0, i]
                ay = ay + noise[b, 1, i]
            nvx = vx + ax * dt
            nvy = vy + ay * dt
            cap = min(1.0, speed_cap * v0 / max(_hyp(nvx, nvy, one), 1e-12))
            nvx = nvx * cap
            nvy = nvy * cap
            if use_wait and waiting[b, i]:
                new_pos[b, i, 0], new_pos[b, i, 1] = px, py
                new_vel[b, i, 0], new_vel[b, i, 1] = 0.0, 0.0
            else:
                new_pos[b, i, 0], new_pos[b, i, 1] = px + nvx * dt, py + nvy * dt
                new_vel[b, i, 0], new_vel[b, i, 1] = nvx, nvy
    return new_pos, new_vel


def _gate(x):
    return min(max(x, 0.0), 1.0)


def _evasion(dx, dy, dist, wx, wy, hx, hy, clearance, horizon, reach, side, seen, u_max, gain,
             t_margin, t_min, side_bias, t_commit, ramp_t, ramp_r, one):
    ww = wx * wx + wy * wy
    t_star = -(dx * wx + dy * wy) / max(ww, 1e-9)
    mx = dx + wx * t_star
    my = dy + wy * t_star
    miss = _hyp(mx, my, one)
    act = (_gate(1.0 + (horizon - t_star) / ramp_t) * _gate(1.0 + (reach - dist) / ramp_r)
           * seen * (1.0 if t_star > 0.0 else 0.0))
    gap = max(clearance - miss, 0.0)
    speed = min(u_max, gain * gap / max(t_star - t_margin, t_min)) * act
    bias = side_bias * side * _gate((t_star - t_commit) / ramp_t)
    bx = -mx - bias * hy
    by = -my + bias * hx
    scale = speed / max(_hyp(bx, by, one), 1e-9)
    return bx * scale, by * scale, act * min(gap / clearance, 1.0)


def _wall_sum(t, n, one):
    """Σ_k t_k n_k in the order the array version sums: left to right, from 0 for one
    pedestrian (a float loop), else from the first term (numpy's row sum, which runs
    left to right up to 8 terms)."""
    acc = 0.0 if one else t[0] * n[0]
    for k in range(0 if one else 1, len(t)):
        acc = acc + t[k] * n[k]
    return acc


def _hyp(x, y, one):
    return _py_hypot(x, y) if one else math.hypot(x, y)


def _py_hypot(x, y):
    """CPython's ``math.hypot`` for finite, normal inputs (nav_core.ped_law.py_hypot)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    if mx == 0.0 or not mx < math.inf or mx < 2.2250738585072014e-308:
        return math.hypot(x, y) if mx != 0.0 else 0.0  # the C library's: never reached in a trial
    scale = math.ldexp(1.0, -math.frexp(mx)[1])
    csum = 1.0
    f1 = 0.0
    f2 = 0.0
    for v in (ax, ay):
        s = v * scale
        hi, lo = _two_prod(s, s)
        t = csum + hi
        f2 = f2 + (hi - (t - csum))
        csum = t
        f1 = f1 + lo
    h = math.sqrt(csum - 1.0 + (f1 + f2))
    hi, lo = _two_prod(-h, h)
    t = csum + hi
    f2 = f2 + (hi - (t - csum))
    f1 = f1 + lo
    return (h + (t - 1.0 + (f1 + f2)) / (2.0 * h)) / scale


def _two_prod(x, y):
    t = x * 134217729.0
    xh = t - (t - x)
    xl = x - xh
    t = y * 134217729.0
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


def _jit_helpers():
    """The helpers compiled as the step compiles (numba inlines calls to jitted functions)."""
    from numba import njit

    g = globals()
    for name in ("_gate", "_evasion", "_wall_sum", "_hyp", "_py_hypot", "_two_prod"):
        if not hasattr(g[name], "py_func"):  # not jitted yet (a second caller finds them done)
            g[name] = njit(cache=True)(g[name])
