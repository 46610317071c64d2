"""Objective safety metrics of one passing trial (paper §V-B; definitions in docs/model.md, "Objective metrics").

Between samples every relative position (robot minus pedestrian) and the robot's position are
taken to vary linearly, so distances, zone crossings and the passing moment are interpolated
rather than read off the samples: a 10 Hz recording gives the same D_min as a 50 Hz one for
straight, constant-speed motion.

Several pedestrians (ped_xy of shape (T, N, 2)): T_p, D_min and time_in_personal_zone use all of
them (the nearest counts); v_vic, D_lat and passing use pedestrian 0, the primary participant.

Unseen pedestrians: a NaN in ped_xy means "not seen at that tick". Interior gaps of a track are
bridged by linear interpolation in time (a participant does not vanish because a camera
dropped a frame); before the first and after the last sighting the pedestrian is ignored.
PTTC is evaluated only at ticks where position and velocity were both observed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from nav_core.curvature import max_curvature
from nav_core.forces import pttc  # +inf for NaN rows too (NaN > 0 is False)


@dataclass(frozen=True)
class TrialMetrics:
    """Metrics of one trial; SI units. Field names follow the paper's Fig. objboxes."""

    T_p: float  # min positive PTTC t_c (eq. tcj) over the trial [s]; inf if never approaching
    v_vic: float  # mean speed from entering `vicinity` of ped 0 until passing [m/s]; nan if never within
    D_min: float  # min centre-to-centre distance, interpolated between samples [m]
    D_lat: float  # distance to ped 0 at the passing moment [m]; nan if no pass
    rho_max: float  # max curvature of Taubin fits over 20 cm arc-length windows [1/m]
    path_length: float  # robot path length [m]
    duration: float  # t[-1] - t[0] [s]
    min_wall_clearance: float  # min distance robot centre -> wall segment [m]; nan if no walls
    time_in_personal_zone: float  # time with nearest-pedestrian distance < personal_zone [s]
    passed: bool  # whether ped 0 got from ahead of the robot to level with or behind it
    t_pass: float  # passing time, in the units/origin of `t` [s]; nan if none

    def as_dict(self) -> dict:
        """JSON-friendly dict: floats (inf/nan kept as float) and ``passed`` as bool."""
        return {k: (bool(v) if k == "passed" else float(v)) for k, v in asdict(self).items()}


# ---------------------------------------------------------------- geometry helpers


def _segment_min_norm(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """min over λ ∈ [0, 1] of |r0 + λ(r1 - r0)| for (..., 2) arrays (closed form)."""
    dr = r1 - r0
    dd = np.sum(dr * dr, axis=-1)
    lam = np.clip(-np.sum(r0 * dr, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(r0 + lam[..., None] * dr, axis=-1)


def _inside_disc(r0: np.ndarray, r1: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Sub-interval [lo, hi] ⊂ [0, 1] of λ where |r0 + λ(r1 - r0)| < radius.

    (..., 2) inputs; returns (lo, hi) of shape (...); an empty interval is (+inf, -inf).
    Solves a λ² + b λ + c < 0 with the cancellation-free root pair q/a, c/q.
    """
    dr = r1 - r0
    a = np.sum(dr * dr, axis=-1)
    b = 2.0 * np.sum(r0 * dr, axis=-1)
    c = np.sum(r0 * r0, axis=-1) - radius * radius
    disc = b * b - 4.0 * a * c
    moving = a > 0
    crossing = moving & (disc > 0)
    sq = np.sqrt(np.where(crossing, disc, 0.0))
    q = np.where(crossing, -0.5 * (b + np.copysign(sq, b)), 1.0)
    r_a = q / np.where(moving, a, 1.0)
    r_b = c / q
    lo = np.where(crossing, np.minimum(r_a, r_b), np.inf)
    hi = np.where(crossing, np.maximum(r_a, r_b), -np.inf)
    still_inside = ~moving & (c < 0)  # no relative motion: inside for the whole interval or not
    lo = np.where(still_inside, 0.0, np.clip(lo, 0.0, 1.0))
    hi = np.where(still_inside, 1.0, np.clip(hi, 0.0, 1.0))
    empty = ~(hi > lo)  # also catches NaN inputs
    return np.where(empty, np.inf, lo), np.where(empty, -np.inf, hi)


def _union_length(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Length of the union of intervals [lo_n, hi_n] along the last axis (empty: lo > hi)."""
    order = np.argsort(lo, axis=-1)
    lo = np.take_along_axis(lo, order, axis=-1)
    hi = np.take_along_axis(hi, order, axis=-1)
    reach = np.maximum.accumulate(hi, axis=-1)
    before = np.concatenate([np.full(reach.shape[:-1] + (1,), -np.inf), reach[..., :-1]], axis=-1)
    with np.errstate(invalid="ignore"):  # inf - inf for empty intervals
        gain = hi - np.maximum(lo, before)
    return np.sum(np.where(gain > 0, gain, 0.0), axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments [a, b], broadcasting (..., 2)."""
    ab = b - a
    ll = np.sum(ab * ab, axis=-1)
    lam = np.clip(np.sum((p - a) * ab, axis=-1) / np.where(ll > 0, ll, 1.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + lam[..., None] * ab), axis=-1)


def _segment_segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Distance between segments [p0, p1] and [q0, q1] in the plane, broadcasting (..., 2)."""
    ends = np.minimum.reduce([
        _point_segment_distance(p0, q0, q1), _point_segment_distance(p1, q0, q1),
        _point_segment_distance(q0, p0, p1), _point_segment_distance(q1, p0, p1)])
    o1, o2 = _cross(p1 - p0, q0 - p0), _cross(p1 - p0, q1 - p0)
    o3, o4 = _cross(q1 - q0, p0 - q0), _cross(q1 - q0, p1 - q0)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)  # touching cases give 0 through `ends`
    return np.where(proper, 0.0, ends)


def _wall_clearance(xy: np.ndarray, seg: np.ndarray) -> float:
    """Min distance between the path ``xy`` (T, 2) (its T−1 segments) and the walls ``seg``
    (K, 2, 2) [m].

    The exact segment–segment distance is evaluated only for the (step, wall) pairs that can
    hold the minimum: a step's distance lies within its length below its start's distance
    to the wall, so a pair whose lower bound exceeds the smallest start distance cannot. Each
    pair's distance is computed on its own, so the minimum is that of all pairs, bit for bit.
    """
    p0, p1 = xy[:-1, None, :], xy[1:, None, :]
    q0, q1 = seg[None, :, 0, :], seg[None, :, 1, :]
    start = _point_segment_distance(p0, q0, q1)  # (T-1, K): an upper bound of each pair's
    step = np.linalg.norm(xy[1:] - xy[:-1], axis=-1)[:, None]
    i, k = np.nonzero(~(start - step > np.min(start)))  # NaN keeps a pair
    return float(_segment_segment_distance(p0[i, 0], p1[i, 0], q0[0, k], q1[0, k]).min())


def _fill_gaps(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Bridge interior NaN gaps of tracks p (T, N, 2) linearly in t; outer gaps stay NaN."""
    n_t = t.shape[0]
    seen = np.all(np.isfinite(p), axis=-1)  # (T, N)
    idx = np.arange(n_t)[:, None]
    prev = np.maximum.accumulate(np.where(seen, idx, -1), axis=0)
    nxt = np.minimum.accumulate(np.where(seen, idx, n_t)[::-1], axis=0)[::-1]
    inside = (prev >= 0) & (nxt < n_t)
    i0, i1 = np.where(inside, prev, 0), np.where(inside, nxt, 0)
    span = t[i1] - t[i0]
    w = np.where(span > 0, (t[:, None] - t[i0]) / np.where(span > 0, span, 1.0), 0.0)
    cols = np.arange(p.shape[1])[None, :]
    out = p[i0, cols] + w[..., None] * (p[i1, cols] - p[i0, cols])
    return np.where(inside[..., None], out, np.nan)


def _mean_over(t: np.ndarray, y: np.ndarray, a: float, b: float) -> float:
    """Time average of the piecewise-linear signal y(t) over [a, b] (value at a if a == b)."""
    if b <= a:
        return float(np.interp(a, t, y))
    ts = np.concatenate([[a], t[(t > a) & (t < b)], [b]])
    return float(np.trapezoid(np.interp(ts, t, y), ts) / (b - a))


# ---------------------------------------------------------------- validation


def _vector(a, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        want = "(T,)" if n is None else f"({n},)"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    return arr


def _positive(x, name: str) -> float:
    x = float(x)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name}: must be a positive finite number, got {x}")
    return x


def _tracks(a, name: str, n_t: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 2:
        arr = arr[:, None, :]
    if arr.ndim != 3 or arr.shape[0] != n_t or arr.shape[2] != 2:
        raise ValueError(f"{name}: expected shape ({n_t}, 2) or ({n_t}, N, 2), got {np.shape(a)}")
    return arr


# ---------------------------------------------------------------- the metrics


def trial_metrics(t, robot_xy, robot_theta, robot_v, ped_xy, ped_vel, *, start, goal,
                  walls=None, vicinity: float = 5.0, personal_zone: float = 1.2,
                  curvature_window: float = 0.2, compiled: bool = False) -> TrialMetrics:
    """Compute the paper's objective metrics (§V-B) and a few extra ones for one trial.

    t (T,) strictly increasing time [s], T >= 2; robot_xy (T, 2) [m]; robot_theta (T,) [rad];
    robot_v (T,) forward speed [m/s]; ped_xy, ped_vel (T, 2) or (T, N, 2) [m], [m/s] in the same
    world frame (NaN = not seen); start, goal (2,) [m]: the robot's start->goal axis defines
    "ahead"; walls (K, 2, 2) segments [m] or None; vicinity [m] (paper: 5 m); personal_zone [m];
    curvature_window [m] (paper: 20 cm); ``compiled`` screens ρ_max's windows compiled
    (nav_core.curvature.max_curvature; the same numbers).

    - T_p: min over ticks and pedestrians of t_c = |d|²/(d·v_rel), d = p_robot - p_ped,
      v_rel = u_ped - v·(cos θ, sin θ) (eq. tcj), counting only approaching pairs.
    - passing: s = (p_ped0 - p_robot)·e_axis goes from > 0 to <= 0 (first time; interpolated);
      D_lat is the interpolated distance then.
    - v_vic: time-weighted mean of |v| from the first moment ped 0 is within `vicinity` until
      passing (until the end of the trial if ped 0 never passes); nan if it never gets within
      `vicinity` before passing.
    - rho_max: see nav_core.curvature.max_curvature.
    - min_wall_clearance: min distance between the piecewise-linear robot path and the walls.
    - time_in_personal_zone: measure of the times where some pedestrian is closer than
      `personal_zone`, with interpolated crossings.

    Raises ValueError naming the offending argument.
    """
    t = _vector(t, "t")
    n_t = t.shape[0]
    if n_t < 2:
        raise ValueError(f"t: need at least 2 samples, got {n_t}")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t: must be strictly increasing")
    rxy = np.asarray(robot_xy, dtype=float)
    if rxy.shape != (n_t, 2):
        raise ValueError(f"robot_xy: expected shape ({n_t}, 2), got {rxy.shape}")
    if not np.all(np.isfinite(rxy)):
        raise ValueError("robot_xy: contains non-finite values")
    theta = _vector(robot_theta, "robot_theta", n_t)
    speed = _vector(robot_v, "robot_v", n_t)
    pxy = _tracks(ped_xy, "ped_xy", n_t)
    pvel = _tracks(ped_vel, "ped_vel", n_t)
    if pvel.shape != pxy.shape:
        raise ValueError(f"ped_vel: expected the shape of ped_xy {np.shape(ped_xy)}, "
                         f"got {np.shape(ped_vel)}")
    start = _vector(start, "start", 2)
    goal = _vector(goal, "goal", 2)
    axis_len = float(np.linalg.norm(goal - start))
    if axis_len == 0:
        raise ValueError("goal: must differ from start (it defines the passing axis)")
    e_axis = (goal - start) / axis_len
    vicinity = _positive(vicinity, "vicinity")
    personal_zone = _positive(personal_zone, "personal_zone")
    curvature_window = _positive(curvature_window, "curvature_window")
    if walls is not None:
        seg = np.asarray(walls, dtype=float)
        if seg.size == 0:
            seg = np.zeros((0, 2, 2))
        if seg.ndim == 2 and seg.shape == (2, 2):
            seg = seg[None]
        if seg.ndim != 3 or seg.shape[1:] != (2, 2):
            raise ValueError(f"walls: expected shape (K, 2, 2), got {seg.shape}")
        if not np.all(np.isfinite(seg)):
            raise ValueError("walls: contains non-finite values")
    else:
        seg = np.zeros((0, 2, 2))

    # T_p: only where the pedestrian was actually observed (position and velocity).
    v_robot = speed[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=-1)  # (T, 2)
    d_obs = rxy[:, None, :] - pxy
    tc = pttc(d_obs, pvel - v_robot[:, None, :])  # NaN rows -> inf
    T_p = float(tc.min()) if tc.size else math.inf

    # Distances on bridged tracks; relative position r = robot - ped, linear per interval.
    r = rxy[:, None, :] - _fill_gaps(t, pxy)  # (T, N, 2), NaN outside a track
    r0, r1 = r[:-1], r[1:]
    dt = np.diff(t)
    seen = np.all(np.isfinite(r), axis=-1)  # (T, N)
    seg_min = _segment_min_norm(r0, r1)  # (T-1, N); NaN if an end is unseen
    dists = np.concatenate([seg_min[np.isfinite(seg_min)], np.linalg.norm(r[seen], axis=-1)])
    D_min = float(dists.min()) if dists.size else math.nan

    lo, hi = _inside_disc(r0, r1, personal_zone)
    time_in_zone = float(np.sum(_union_length(lo, hi) * dt)) if r.shape[1] else 0.0

    # Passing and v_vic: the primary pedestrian (index 0) only.
    passed, t_pass, D_lat, v_vic = False, math.nan, math.nan, math.nan
    if r.shape[1]:
        q = r[:, 0, :]  # robot - ped0
        s = -(q @ e_axis)  # along-track position of ped0 relative to the robot [m]
        cross = (s[:-1] > 0) & (s[1:] <= 0)  # False where NaN
        if np.any(cross):
            k = int(np.argmax(cross))
            lam = s[k] / (s[k] - s[k + 1])
            passed = True
            t_pass = float(t[k] + lam * dt[k])
            D_lat = float(np.linalg.norm(q[k] + lam * (q[k + 1] - q[k])))
        t_end = t_pass if passed else float(t[-1])
        first = np.flatnonzero(seen[:, 0])
        t_enter = math.nan
        if first.size and np.linalg.norm(q[first[0]]) <= vicinity:
            t_enter = float(t[first[0]])
        elif first.size:
            v_lo, _ = _inside_disc(q[:-1], q[1:], vicinity)
            hit = np.flatnonzero(np.isfinite(v_lo))
            if hit.size:
                k = int(hit[0])
                t_enter = float(t[k] + v_lo[k] * dt[k])
        if math.isfinite(t_enter) and t_enter <= t_end:
            v_vic = _mean_over(t, np.abs(speed), t_enter, t_end)

    min_wall_clearance = _wall_clearance(rxy, seg) if seg.shape[0] else math.nan

    return TrialMetrics(
        T_p=T_p,
        v_vic=float(v_vic),
        D_min=D_min,
        D_lat=float(D_lat),
        rho_max=max_curvature(rxy, curvature_window, compiled=compiled),
        path_length=float(np.sum(np.linalg.norm(np.diff(rxy, axis=0), axis=1))),
        duration=float(t[-1] - t[0]),
        min_wall_clearance=min_wall_clearance,
        time_in_personal_zone=time_in_zone,
        passed=passed,
        t_pass=float(t_pass),
    )
