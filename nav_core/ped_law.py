"""The simulated pedestrian's law of motion on arrays with a leading batch axis.

Why it exists: a lockstep batch of trials (nav_core.lockstep) steps every trial's
pedestrians in one call instead of a Python loop per trial, so the law of
nav_core.pedestrian (the equations are in its docstring) is written here once for shapes
(L, N): L trials of N pedestrians, each trial with its own robot (L, 1) and walls
(L, K, 2, 2). The one-crowd entry points call it with L = 1.

Results do not depend on the batch: every operation is elementwise or reduces within one
trial. They are also the same, bit for bit, as the two paths the simulator used before
batching, so a trial's numbers did not change: with N = 1 as nav_core.ped_one's floats
(``py_hypot`` is CPython's ``math.hypot`` on arrays, sums over walls run left to right
from 0) and with N > 1 as the crowd path (numpy's ``hypot``, row reductions, each
pedestrian's neighbour terms summed in index order as ``np.bincount`` summed them).
tests/nav_core/test_ped_law.py checks both equalities.
"""

from __future__ import annotations

import math

import numpy as np

from nav_core.ped_model import PedModel

__all__ = ["accel_batch", "neighbour_pairs", "py_hypot", "wall_geometry"]

_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp-Dekker splitting of a double into halves
_DENSE_MAX = 64  # below this many pedestrians the all-pairs test is the cheaper search


def _two_prod(x, y):
    """x·y as hi + lo exactly (Dekker's mul12, as CPython's ``dl_mul``)."""
    t = x * _SPLIT
    xh = t - (t - x)
    xl = x - xh
    t = y * _SPLIT
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


def py_hypot(x, y):
    """``math.hypot(x, y)`` elementwise, bit for bit.

    CPython's algorithm (Modules/mathmodule.c ``vector_norm``: power-of-two scaling,
    exact squares, compensated sum, one corrected square root) differs from the C
    library's ``hypot`` behind ``np.hypot`` in the last bit for ~0.3 % of inputs, and the
    single-pedestrian model was written with ``math.hypot``. Small arrays (a batch's
    pedestrians) call ``math.hypot`` itself, which costs less than the ~50 array
    operations of the same algorithm on arrays (``_vector_norm``) used for large ones.
    """
    x, y = np.broadcast_arrays(x, y)
    if x.size <= _MAP_MAX:
        out = np.fromiter(map(math.hypot, x.ravel().tolist(), y.ravel().tolist()), float,
                          x.size)
        return out.reshape(x.shape)
    return _vector_norm(x, y)


_MAP_MAX = 512  # above this many elements the array form of the algorithm is cheaper


def _vector_norm(x, y):
    """CPython's ``vector_norm`` for two coordinates, on arrays (see ``py_hypot``)."""
    with np.errstate(over="ignore", invalid="ignore"):  # non-finite entries are redone below
        out = _scaled_norm(x, y)
    bad = ~np.isfinite(out)
    if bad.any():  # infinities, NaNs and subnormal maxima, which the scaling cannot take
        out = np.array(out, float, ndmin=1)
        out[bad] = [math.hypot(a, b) for a, b in zip(x[bad].tolist(), y[bad].tolist())]
    return out


def _scaled_norm(x, y):
    ax = np.abs(x)
    ay = np.abs(y)
    mx = np.maximum(ax, ay)
    scale = np.ldexp(1.0, -np.frexp(mx)[1])
    csum, f1, f2 = 1.0, 0.0, 0.0
    for v in (ax, ay):
        s = v * scale
        hi, lo = _two_prod(s, s)
        t = csum + hi
        f2 = f2 + (hi - (t - csum))
        csum = t
        f1 = f1 + lo
    h = np.sqrt(csum - 1.0 + (f1 + f2))
    hi, lo = _two_prod(-h, h)
    t = csum + hi
    f2 = f2 + (hi - (t - csum))
    f1 = f1 + lo
    corr = t - 1.0 + (f1 + f2)
    # h >= 0.5 whenever mx > 0 (the scaled maximum lies in [0.5, 1)); h = 0 when mx = 0.
    return (h + corr / np.maximum(2.0 * h, 1.0)) / scale


def _gate(x):
    return np.minimum(np.maximum(x, 0.0), 1.0)


def _sum_last(terms):
    """Sum over the last axis left to right from 0.0, as a float loop does."""
    acc = 0.0
    for k in range(terms.shape[-1]):
        acc = acc + terms[..., k]
    return acc if terms.shape[-1] else np.zeros(terms.shape[:-1])


def _reduce_last(terms):
    """numpy's row sum over the last axis (pairwise), as the crowd path summed walls."""
    return np.add.reduce(terms, axis=-1)


def wall_geometry(px: np.ndarray, py: np.ndarray, walls: np.ndarray, hypot=np.hypot):
    """Distance [m] from each position to each wall segment and the unit normal (x and
    y parts) from the segment's closest point to the position.

    ``px``, ``py`` (N,) with ``walls`` (K, 2, 2) give (N, K) arrays; (L, N) with
    ``walls`` (L, K, 2, 2) give (L, N, K).
    """
    ax = walls[..., 0, 0]
    ay = walls[..., 0, 1]
    abx = walls[..., 1, 0] - ax
    aby = walls[..., 1, 1] - ay
    if walls.ndim == 4:  # (L, K) -> (L, 1, K) against (L, N, 1)
        ax, ay, abx, aby = ax[:, None], ay[:, None], abx[:, None], aby[:, None]
    len2 = np.maximum(abx * abx + aby * aby, 1e-12)
    apx = px[..., None] - ax
    apy = py[..., None] - ay
    s = _gate((apx * abx + apy * aby) / len2)
    dx = apx - s * abx
    dy = apy - s * aby
    dist = hypot(dx, dy)
    inv = 1.0 / np.maximum(dist, 1e-9)
    return dist, dx * inv, dy * inv


def neighbour_pairs(px: np.ndarray, py: np.ndarray, reach: float):
    """Ordered pairs (i, j), i ≠ j, closer than ``reach`` [m], with ``d = p_j − p_i``
    (x, y parts) and ``|d|²``; all five (P,) arrays, for one crowd (``px``, ``py`` (N,)).

    Small crowds test all pairs; larger ones sweep along x (sort, then binary-search the
    band |x_j − x_i| < reach), which costs O(N·k) for k neighbours in a band instead of
    O(N²) — corridors are long and narrow.
    """
    n = len(px)
    r2 = reach * reach
    if n <= _DENSE_MAX:
        dx = px[None, :] - px[:, None]
        dy = py[None, :] - py[:, None]
        d2 = dx * dx + dy * dy
        np.fill_diagonal(d2, np.inf)
        i, j = np.nonzero(d2 < r2)
        return i, j, dx[i, j], dy[i, j], d2[i, j]
    order = np.argsort(px, kind="stable")
    xs = px[order]
    lo = np.searchsorted(xs, xs - reach, "left")
    hi = np.searchsorted(xs, xs + reach, "right")
    counts = hi - lo
    a = np.repeat(np.arange(n), counts)
    b = lo[a] + (np.arange(len(a)) - np.repeat(np.cumsum(counts) - counts, counts))
    i, j = order[a], order[b]
    dx = px[j] - px[i]
    dy = py[j] - py[i]
    d2 = dx * dx + dy * dy
    keep = (d2 < r2) & (i != j)
    return i[keep], j[keep], dx[keep], dy[keep], d2[keep]


def _evasion(dx, dy, dist, wx, wy, hx, hy, clearance, horizon, reach, side, seen,
             m: PedModel, hypot):
    """Anticipatory evasion velocity (x, y parts) and the threat level act·gap/c.

    ``d`` other − self [m], ``w`` its velocity relative to self [m/s], ``h`` self's
    heading, ``seen`` ∈ [0, 1] the perception gate; all arrays of one shape.
    """
    ww = wx * wx + wy * wy
    # ww -> 0 makes t* 0 or huge; either way the gates below switch the reaction off.
    t_star = -(dx * wx + dy * wy) / np.maximum(ww, 1e-9)
    mx = dx + wx * t_star
    my = dy + wy * t_star
    miss = hypot(mx, my)
    act = (_gate(1.0 + (horizon - t_star) / m.ramp_t) * _gate(1.0 + (reach - dist) / m.ramp_r)
           * seen * (t_star > 0.0))
    gap = np.maximum(clearance - miss, 0.0)
    speed = np.minimum(m.evade_speed_max,
                       m.evade_gain * gap / np.maximum(t_star - m.t_margin, m.t_min)) * act
    # The preference only breaks early symmetry: nearer than t_commit people follow the
    # encounter as it developed, which also resolves two opposite preferences meeting.
    bias = m.side_bias * side * _gate((t_star - m.t_commit) / m.ramp_t)
    # Away from the predicted miss, nudged toward the preferred side (right = (hy, -hx)).
    bx = -mx - bias * hy
    by = -my + bias * hx
    scale = speed / np.maximum(hypot(bx, by), 1e-9)
    return bx * scale, by * scale, act * np.minimum(gap / clearance, 1.0)


def _pair_terms(px, py, vx, vy, hx, hy, tr, m: PedModel, lam, half, cos_fov):
    """Each pedestrian's summed neighbour repulsion and evasion (x, y parts, (L, N)).

    All pairs of each trial at once ((L, N, N), i along axis 1, j along axis 2); the
    terms of pairs farther apart than ``ped_range`` are exact zeros, and each row is
    summed over j in index order, the order ``np.bincount`` summed the listed pairs in.
    """
    n = px.shape[1]
    pdx = px[:, None, :] - px[:, :, None]
    pdy = py[:, None, :] - py[:, :, None]
    d2 = pdx * pdx + pdy * pdy
    near = (d2 < m.ped_range * m.ped_range) & ~np.eye(n, dtype=bool)
    dist = np.sqrt(d2)
    inv = 1.0 / dist
    hxi = hx[:, :, None]
    hyi = hy[:, :, None]
    cos_p = (hxi * pdx + hyi * pdy) * inv
    mag = (m.a_ped * np.exp((2.0 * m.radius - dist) / m.b_ped)
           * (lam + half * (1.0 + cos_p))
           + m.k_body * np.maximum(2.0 * m.radius - dist, 0.0)) * inv
    fx = _sum_last(np.where(near, mag * pdx, 0.0))
    fy = _sum_last(np.where(near, mag * pdy, 0.0))
    if not m.anticipation:
        return fx, fy, None, None
    pex, pey, _ = _evasion(pdx, pdy, dist, vx[:, None, :] - vx[:, :, None],
                           vy[:, None, :] - vy[:, :, None], hxi, hyi, m.ped_clearance,
                           tr.reaction_time[:, :, None], m.ped_range, tr.side[:, :, None],
                           _gate((cos_p - cos_fov) / 0.3), m, np.hypot)
    return fx, fy, _sum_last(np.where(near, pex, 0.0)), _sum_last(np.where(near, pey, 0.0))


def _sparse_pair_terms(px, py, vx, vy, hx, hy, tr, m: PedModel, lam, half, cos_fov):
    """``_pair_terms`` for one crowd (L = 1) over ``neighbour_pairs``."""
    n = px.shape[1]
    zero = np.zeros((1, n))
    i, j, pdx, pdy, d2 = neighbour_pairs(px[0], py[0], m.ped_range)
    if not len(i):
        return zero, zero, (zero if m.anticipation else None), (zero if m.anticipation else None)
    hx, hy, vx, vy = hx[0], hy[0], vx[0], vy[0]
    dist = np.sqrt(d2)
    inv = 1.0 / dist
    cos_p = (hx[i] * pdx + hy[i] * pdy) * inv
    mag = (m.a_ped * np.exp((2.0 * m.radius - dist) / m.b_ped)
           * (lam + half * (1.0 + cos_p))
           + m.k_body * np.maximum(2.0 * m.radius - dist, 0.0)) * inv
    fx = np.bincount(i, mag * pdx, minlength=n)[None]
    fy = np.bincount(i, mag * pdy, minlength=n)[None]
    if not m.anticipation:
        return fx, fy, None, None
    pex, pey, _ = _evasion(pdx, pdy, dist, vx[j] - vx[i], vy[j] - vy[i], hx[i], hy[i],
                           m.ped_clearance, tr.reaction_time[0][i], m.ped_range,
                           tr.side[0][i], _gate((cos_p - cos_fov) / 0.3), m, np.hypot)
    return (fx, fy, np.bincount(i, pex, minlength=n)[None],
            np.bincount(i, pey, minlength=n)[None])


def accel_batch(px, py, vx, vy, gx, gy, tr, rx, ry, rvx, rvy, walls: np.ndarray,
                m: PedModel, hypot=None):
    """Deterministic acceleration components [m/s²], each (L, N), of L trials' pedestrians.

    ``px`` … ``gy`` (L, N) positions, velocities and goals; ``tr`` a ``TraitArrays``
    whose fields are (L, N); ``rx``, ``ry``, ``rvx``, ``rvy`` (L, 1) each trial's robot
    position [m] and velocity [m/s]; ``walls`` (L, K, 2, 2). ``hypot`` defaults to
    ``py_hypot`` for N = 1 and ``np.hypot`` otherwise (see the module docstring).
    """
    n = px.shape[1]
    one = n == 1
    if hypot is None:
        hypot = py_hypot if one else np.hypot
    v0 = tr.desired_speed
    lam = m.anisotropy
    half = 0.5 * (1.0 - lam)
    cos_fov = math.cos(math.radians(m.fov_deg))
    tgx = gx - px
    tgy = gy - py
    dist_goal = hypot(tgx, tgy)
    inv = 1.0 / np.maximum(dist_goal, 1e-9)
    ex = tgx * inv
    ey = tgy * inv
    # Heading: the walking direction, falling back on the goal direction when standing.
    hx = vx + 0.2 * ex
    hy = vy + 0.2 * ey
    inv = 1.0 / np.maximum(hypot(hx, hy), 1e-9)
    hx = hx * inv
    hy = hy * inv

    # The robot: short-range repulsion, then anticipation.
    dx = rx - px
    dy = ry - py
    dist_r = hypot(dx, dy)
    inv = 1.0 / np.maximum(dist_r, 1e-9)
    cos_r = (hx * dx + hy * dy) * inv
    f = m.a_robot * np.exp((m.radius + m.robot_radius - dist_r) / m.b_robot) \
        * (lam + half * (1.0 + cos_r)) * inv
    ax = -f * dx
    ay = -f * dy
    if m.anticipation:
        seen = np.maximum(_gate((cos_r - cos_fov) / 0.3), _gate(m.hearing_range + 0.5 - dist_r))
        evx, evy, threat = _evasion(dx, dy, dist_r, rvx - vx, rvy - vy, hx, hy,
                                    tr.clearance, tr.reaction_time, tr.reaction_range, tr.side,
                                    seen, m, hypot)

    if n > 1:
        # One crowd: the listed pairs (fewer operations); a batch: all pairs of each trial.
        pairs = _pair_terms if len(px) > 1 and n <= _DENSE_MAX else _sparse_pair_terms
        with np.errstate(divide="ignore", invalid="ignore"):  # i = j and far pairs: masked
            fx, fy, pex, pey = pairs(px, py, vx, vy, hx, hy, tr, m, lam, half, cos_fov)
        ax = ax - fx
        ay = ay - fy
        if m.anticipation:
            evx = evx + m.ped_share * pex
            evy = evy + m.ped_share * pey

    rowsum = _sum_last if one else _reduce_last
    n_walls = walls.shape[-3]
    if n_walls:
        d_w, nwx, nwy = wall_geometry(px, py, walls, hypot)
    vdx = v0 * ex
    vdy = v0 * ey
    if m.anticipation:
        cap = np.minimum(1.0, m.evade_speed_max / np.maximum(hypot(evx, evy), 1e-12))
        evx = evx * cap
        evy = evy * cap
        if n_walls:
            g = _gate((m.wall_comfort - d_w) / max(m.wall_comfort - m.radius, 1e-6))
            toward = np.minimum(evx[..., None] * nwx + evy[..., None] * nwy, 0.0) * g
            evx = evx - rowsum(toward * nwx)
            evy = evy - rowsum(toward * nwy)
        slow = v0 * (1.0 - m.slowdown * threat)
        vdx = slow * ex + evx
        vdy = slow * ey + evy
        cap = np.minimum(1.0, m.speed_cap * v0 / np.maximum(hypot(vdx, vdy), 1e-12))
        vdx = vdx * cap
        vdy = vdy * cap
    walking = dist_goal >= m.goal_tolerance
    ax = ax + (walking * vdx - vx) / tr.relaxation_time
    ay = ay + (walking * vdy - vy) / tr.relaxation_time
    if n_walls:
        fw = m.a_wall * np.exp((m.radius - d_w) / m.b_wall)
        ax = ax + rowsum(fw * nwx)
        ay = ay + rowsum(fw * nwy)
    return ax, ay
