"""The simulated pedestrian: a person told to treat the robot "as a bicycle on a sidewalk".

Model
-----
Each pedestrian ``i`` is a point mass; every term is an acceleration [m/s²] (forces
per unit mass, as in Helbing & Molnár 1995), integrated with semi-implicit Euler::

    dv_i/dt = (v_des,i − v_i)/τ_i + Σ_j f_ij + Σ_k f_ik + f_ir + ξ_i

* **Driving term** (Helbing & Molnár 1995, eq. 2): relaxation with time ``τ_i`` toward
  the desired velocity; with nothing to avoid ``v_des = v0_i e_goal``, and
  ``v_des = 0`` within ``goal_tolerance`` of the goal.
* **Other pedestrians** (Helbing & Molnár 1995; circular specification as in Helbing,
  Farkas & Vicsek 2000): ``f_ij = A e^{(2r − d_ij)/B} w(φ_ij) n_ij`` with ``A = 2.1``,
  ``B = 0.3 m``, ``n_ij`` the unit vector from j to i and the anisotropy
  ``w(φ) = λ + (1 − λ)(1 + cos φ)/2`` (λ = 0.35, φ between i's heading and the direction
  to j), plus the body force ``k (2r − d_ij) n_ij`` of Helbing, Farkas & Vicsek 2000
  while bodies overlap (k = 1.2·10⁵ kg/s² over 80 kg: 1500 s⁻²), so dense crowds stay
  physical.  Pairs farther apart than ``ped_range`` are skipped (the term is < 1e-7 there).
* **Walls** (segments): ``f_ik = A_w e^{(r − d_ik)/B_w} n_ik``, ``d_ik`` the distance to
  the segment, ``A_w = 10``, ``B_w = 0.2 m``.
* **The robot, short range**: the same Helbing law (``A = 2.1``, ``B = 0.3 m``, both
  body radii added).  A walker with only this term is the "plain Helbing walker" of
  docs/model.md ("The simulated pedestrian"), ``PedModel(anticipation=False)``: it barely notices the robot beyond
  ~1.5 m and passes it far closer than people do.
* **Anticipation** (the "bicycle" reaction; in the spirit of the time-to-collision
  models of Karamouzas, Skinner & Guy 2014, Phys. Rev. Lett. 113, 238701): for another
  agent at ``d`` (from i) moving at ``w`` relative to i, the pedestrian predicts the time
  of closest approach ``t* = −d·w/|w|²`` and the miss vector ``m = d + w t*``.  If the
  agent is seen (field of view ±``fov_deg``; the robot also when closer than
  ``hearing_range``, e.g. overtaking from behind), within range, with
  ``0 < t* ≲ reaction_time`` (soft gates ``ramp_t``, ``ramp_r``) and ``|m|`` below the
  wanted clearance ``c``, an evasion velocity is added to ``v_des``::

      u = share · min(u_max, k (c − |m|) / max(t* − t_margin, t_min)),
      direction unit(−m + b s n_right)   (s = −1 keeps right, +1 keeps left)

  i.e. step aside fast enough (gain ``k`` covers the relaxation lag) to have the
  clearance ``t_margin`` before closest approach, away from the predicted miss, with a
  bias ``b`` toward the preferred side that decides head-on encounters.  The bias fades
  out as ``t*`` drops from ``t_commit + ramp_t`` to ``t_commit``: late in an encounter
  people follow what it has become (two opposite preferences meeting head-on would
  otherwise mirror each other into a collision).  For the robot
  ``c``, the range and the horizon are the participant's traits and ``share`` = 1 (they
  do not count on it to yield); for other pedestrians ``c = ped_clearance``, range
  ``ped_range`` and ``share = ped_share`` (both sides avoid).  The summed evasion is
  capped at ``u_max``, its component toward a wall closer than ``wall_comfort`` is
  removed, and while the robot threatens the walking speed drops by up to ``slowdown``.
* **Noise** ``ξ_i``: white Gaussian, σ = ``noise`` per axis, only when an ``rng`` is
  given.  Speeds are capped at ``speed_cap · v0_i``.

Measured (tests/nav_core/test_pedestrian.py; 100 drawn participants facing a robot
that drives straight down the centre of the 3.2 m hall at 1 or 2 m/s): passing
clearance min 0.81 m, median 0.96 m, max 1.04 m (the hall leaves ~1 m beside a robot on
its centre line); the plain Helbing walker: median 0.13–0.17 m, max 0.27 m.  The
anticipating walker starts stepping aside ~10 m out, the plain one at ~0.3 m.

Traits per participant: nav_core.ped_traits (re-exported here).  A single pedestrian
is stepped by nav_core.ped_one, a float transcription of the same equations (numpy's
per-call overhead dominates at N = 1).

Limits: no body force between a pedestrian and the robot (the simulator flags the
collision instead); the field of view is a soft cone without occlusion; anticipation
is pairwise (no planning through a crowd); white noise only; two pedestrians meeting
exactly head-on with opposite side preferences and no noise mirror each other.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from nav_core.ped_one import accel_one
from nav_core.ped_traits import (
    P_RIGHT,
    TRAIT_RANGES,
    PedestrianTraits,
    TraitArrays,
    check_overrides,
    draw_traits,
    merge_traits,
    stack_traits,
)

__all__ = ["DEFAULT_MODEL", "P_RIGHT", "PLAIN_HELBING", "PedModel", "PedestrianTraits",
           "TRAIT_RANGES", "TraitArrays", "check_overrides", "draw_traits", "merge_traits",
           "pedestrian_accel", "pedestrian_step", "neighbour_pairs", "stack_traits", "step_arrays",
           "wall_geometry"]


@dataclass(frozen=True)
class PedModel:
    """Constants shared by every simulated pedestrian (SI units; see module docstring)."""

    radius: float = 0.25          # body radius r [m]
    robot_radius: float = 0.35    # robot footprint radius [m]
    a_ped: float = 2.1            # A [m/s²], Helbing & Molnár 1995
    b_ped: float = 0.3            # B [m]
    a_wall: float = 10.0          # A_w [m/s²]
    b_wall: float = 0.2           # B_w [m]
    a_robot: float = 2.1          # short-range robot repulsion [m/s²]
    b_robot: float = 0.3          # [m]
    anisotropy: float = 0.35      # λ
    anticipation: bool = True     # False: plain Helbing walker
    evade_speed_max: float = 0.8  # u_max [m/s]
    evade_gain: float = 2.0       # k
    t_margin: float = 1.0         # [s]
    t_min: float = 0.5            # urgency floor [s]
    side_bias: float = 0.15       # b [m]
    t_commit: float = 1.5         # the side preference fades out below this t* [s]
    slowdown: float = 0.15        # max fractional speed reduction while the robot threatens
    fov_deg: float = 100.0        # half-angle of the field of view [deg]
    hearing_range: float = 2.0    # the robot is noticed this close even from behind [m]
    ramp_t: float = 1.0           # soft gate width beyond the horizon [s]
    ramp_r: float = 2.0           # soft gate width beyond the range [m]
    ped_clearance: float = 0.75   # wanted centre distance to another pedestrian [m]
    ped_range: float = 6.0        # pedestrians farther than this are ignored [m]
    ped_share: float = 0.5        # each of two pedestrians takes half the evasion
    k_body: float = 1500.0        # body compression between pedestrians [1/s²]
    wall_comfort: float = 0.6     # centre distance below which evasion toward a wall is cut [m]
    noise: float = 0.05           # σ of the acceleration noise [m/s²]
    speed_cap: float = 1.3        # max speed / v0
    goal_tolerance: float = 0.3   # [m]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "anticipation":
                if not isinstance(value, bool):
                    raise ValueError(f"anticipation: expected a bool, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name}: must be a finite number >= 0, got {value!r}")
        for name in ("radius", "b_ped", "b_wall", "b_robot", "t_min", "ramp_t", "ramp_r",
                     "speed_cap"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("anisotropy", "ped_share"):
            if getattr(self, name) > 1:
                raise ValueError(f"{name}: must lie in [0, 1], got {getattr(self, name)!r}")

    def replace(self, **changes) -> PedModel:
        """The named constants changed, every other one kept."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], base: PedModel | None = None) -> PedModel:
        """``base`` (default: ``DEFAULT_MODEL``'s values) with ``values`` merged in, e.g. the
        ``[model]`` table of ``--ped-params``; ValueError naming an unknown or invalid key."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown model constant(s): {', '.join(unknown)}")
        return dataclasses.replace(base or cls(), **values)


DEFAULT_MODEL = PedModel()
PLAIN_HELBING = PedModel(anticipation=False)

_rowsum = np.add.reduce  # ndarray.sum's Python wrapper costs more than the sum at N = 1


def _gate(x):
    return np.minimum(np.maximum(x, 0.0), 1.0)


def wall_geometry(px: np.ndarray, py: np.ndarray, walls: np.ndarray):
    """Distance (N, K) [m] from each position to each wall segment, and the unit normal
    (x and y parts, each (N, K)) pointing from the segment's closest point to the position."""
    ax = walls[:, 0, 0]
    ay = walls[:, 0, 1]
    abx = walls[:, 1, 0] - ax
    aby = walls[:, 1, 1] - ay
    len2 = np.maximum(abx * abx + aby * aby, 1e-12)
    apx = px[:, None] - ax
    apy = py[:, None] - ay
    s = _gate((apx * abx + apy * aby) / len2)
    dx = apx - s * abx
    dy = apy - s * aby
    dist = np.hypot(dx, dy)
    inv = 1.0 / np.maximum(dist, 1e-9)
    return dist, dx * inv, dy * inv


_DENSE_MAX = 64  # below this many pedestrians the all-pairs test is the cheaper search


def neighbour_pairs(px: np.ndarray, py: np.ndarray, reach: float):
    """Ordered pairs (i, j), i ≠ j, closer than ``reach`` [m], with ``d = p_j − p_i``
    (x, y parts) and ``|d|²``; all five (P,) arrays.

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


def _evasion(dx, dy, dist, wx, wy, hx, hy, clearance, horizon, reach, side,
             seen, m: PedModel):
    """Anticipatory evasion velocity (x, y parts) and the threat level act·gap/c.

    ``d`` other − self [m], ``w`` its velocity relative to self [m/s], ``h`` self's
    heading, ``seen`` ∈ [0, 1] the perception gate; all arrays of one shape.
    """
    ww = wx * wx + wy * wy
    # ww -> 0 makes t* 0 or huge; either way the gates below switch the reaction off.
    t_star = -(dx * wx + dy * wy) / np.maximum(ww, 1e-9)
    mx = dx + wx * t_star
    my = dy + wy * t_star
    miss = np.hypot(mx, my)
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
    scale = speed / np.maximum(np.hypot(bx, by), 1e-9)
    return bx * scale, by * scale, act * np.minimum(gap / clearance, 1.0)


def _accel(px, py, vx, vy, gx, gy, tr: TraitArrays, rx: float, ry: float, rvx: float,
           rvy: float, walls: np.ndarray, m: PedModel):
    """Acceleration components, each (N,).  The arithmetic runs on x/y parts separately
    because at N = 1 numpy's per-call overhead, not the flops, sets the cost."""
    n = len(px)
    v0 = tr.desired_speed
    lam = m.anisotropy
    half = 0.5 * (1.0 - lam)
    cos_fov = math.cos(math.radians(m.fov_deg))
    tgx = gx - px
    tgy = gy - py
    dist_goal = np.hypot(tgx, tgy)
    inv = 1.0 / np.maximum(dist_goal, 1e-9)
    ex = tgx * inv
    ey = tgy * inv
    # Heading: the walking direction, falling back on the goal direction when standing.
    hx = vx + 0.2 * ex
    hy = vy + 0.2 * ey
    inv = 1.0 / np.maximum(np.hypot(hx, hy), 1e-9)
    hx = hx * inv
    hy = hy * inv

    # The robot: short-range repulsion, then anticipation.
    dx = rx - px
    dy = ry - py
    dist_r = np.hypot(dx, dy)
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
                                    seen, m)

    if n > 1:
        i, j, pdx, pdy, d2 = neighbour_pairs(px, py, m.ped_range)
        if len(i):
            dist = np.sqrt(d2)
            inv = 1.0 / dist
            cos_p = (hx[i] * pdx + hy[i] * pdy) * inv
            mag = (m.a_ped * np.exp((2.0 * m.radius - dist) / m.b_ped)
                   * (lam + half * (1.0 + cos_p))
                   + m.k_body * np.maximum(2.0 * m.radius - dist, 0.0)) * inv
            ax -= np.bincount(i, mag * pdx, minlength=n)
            ay -= np.bincount(i, mag * pdy, minlength=n)
            if m.anticipation:
                pex, pey, _ = _evasion(pdx, pdy, dist, vx[j] - vx[i], vy[j] - vy[i],
                                       hx[i], hy[i], m.ped_clearance, tr.reaction_time[i],
                                       m.ped_range, tr.side[i], _gate((cos_p - cos_fov) / 0.3),
                                       m)
                evx = evx + m.ped_share * np.bincount(i, pex, minlength=n)
                evy = evy + m.ped_share * np.bincount(i, pey, minlength=n)

    if len(walls):
        d_w, nwx, nwy = wall_geometry(px, py, walls)
    vdx = v0 * ex
    vdy = v0 * ey
    if m.anticipation:
        cap = np.minimum(1.0, m.evade_speed_max / np.maximum(np.hypot(evx, evy), 1e-12))
        evx = evx * cap
        evy = evy * cap
        if len(walls):
            g = _gate((m.wall_comfort - d_w) / max(m.wall_comfort - m.radius, 1e-6))
            toward = np.minimum(evx[:, None] * nwx + evy[:, None] * nwy, 0.0) * g
            evx = evx - _rowsum(toward * nwx, axis=1)
            evy = evy - _rowsum(toward * nwy, axis=1)
        slow = v0 * (1.0 - m.slowdown * threat)
        vdx = slow * ex + evx
        vdy = slow * ey + evy
        cap = np.minimum(1.0, m.speed_cap * v0 / np.maximum(np.hypot(vdx, vdy), 1e-12))
        vdx = vdx * cap
        vdy = vdy * cap
    walking = dist_goal >= m.goal_tolerance
    ax += (walking * vdx - vx) / tr.relaxation_time
    ay += (walking * vdy - vy) / tr.relaxation_time
    if len(walls):
        fw = m.a_wall * np.exp((m.radius - d_w) / m.b_wall)
        ax += _rowsum(fw * nwx, axis=1)
        ay += _rowsum(fw * nwy, axis=1)
    return ax, ay


def _checked(pos, vel, goals, traits, walls):
    pos = np.asarray(pos, float).reshape(-1, 2)
    vel = np.asarray(vel, float).reshape(-1, 2)
    goals = np.asarray(goals, float).reshape(-1, 2)
    if vel.shape != pos.shape:
        raise ValueError(f"vel: expected shape {pos.shape}, got {vel.shape}")
    if goals.shape != pos.shape:
        raise ValueError(f"goals: expected shape {pos.shape}, got {goals.shape}")
    walls = np.asarray(walls, float).reshape(-1, 2, 2)
    return pos, vel, goals, stack_traits(traits, len(pos)), walls


def _robot(robot_pos, robot_vel):
    rp = np.asarray(robot_pos, float).reshape(-1)
    rv = np.asarray(robot_vel, float).reshape(-1)
    if rp.shape != (2,):
        raise ValueError(f"robot_pos: expected shape (2,), got {rp.shape}")
    if rv.shape != (2,):
        raise ValueError(f"robot_vel: expected shape (2,), got {rv.shape}")
    return (float(rp[0]), float(rp[1])), (float(rv[0]), float(rv[1]))


def pedestrian_accel(pos, vel, goals, traits, robot_pos, robot_vel, walls,
                     model: PedModel = DEFAULT_MODEL) -> np.ndarray:
    """Deterministic acceleration (N, 2) [m/s²] of every pedestrian (no noise); arguments
    as in ``pedestrian_step``."""
    pos, vel, goals, traits, walls = _checked(pos, vel, goals, traits, walls)
    (rx, ry), (rvx, rvy) = _robot(robot_pos, robot_vel)
    if len(pos) == 0:
        return np.zeros((0, 2))
    if len(pos) == 1:
        return np.array([_accel_one_of(pos, vel, goals, traits, (rx, ry), (rvx, rvy), walls,
                                       model)[0]])
    ax, ay = _accel(pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], goals[:, 0], goals[:, 1],
                    traits, rx, ry, rvx, rvy, walls, model)
    return np.column_stack([ax, ay])


def step_arrays(pos: np.ndarray, vel: np.ndarray, goals: np.ndarray, traits: TraitArrays,
                robot_pos, robot_vel, walls: np.ndarray, dt: float,
                rng: np.random.Generator | None, model: PedModel):
    """``pedestrian_step`` without input checks, for the simulator's inner loop."""
    n = len(pos)
    if n == 0:
        return pos, vel
    if n == 1:
        return _step_one(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt, rng, model)
    ax, ay = _accel(pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], goals[:, 0], goals[:, 1],
                    traits, robot_pos[0], robot_pos[1], robot_vel[0], robot_vel[1], walls, model)
    if rng is not None and model.noise > 0:
        xi = rng.normal(0.0, model.noise, size=(2, n))
        ax = ax + xi[0]
        ay = ay + xi[1]
    vx = vel[:, 0] + ax * dt
    vy = vel[:, 1] + ay * dt
    cap = np.minimum(1.0, model.speed_cap * traits.desired_speed
                     / np.maximum(np.hypot(vx, vy), 1e-12))
    new_vel = np.empty((n, 2))
    new_vel[:, 0] = vx * cap
    new_vel[:, 1] = vy * cap
    return pos + new_vel * dt, new_vel


def _accel_one_of(pos, vel, goals, tr: TraitArrays, robot_pos, robot_vel, walls, model):
    (px, py), = pos.tolist()
    (vx, vy), = vel.tolist()
    (gx, gy), = goals.tolist()
    return accel_one(px, py, vx, vy, gx, gy, tr.desired_speed.item(), tr.relaxation_time.item(),
                     tr.reaction_range.item(), tr.reaction_time.item(), tr.clearance.item(),
                     tr.side.item(), float(robot_pos[0]), float(robot_pos[1]),
                     float(robot_vel[0]), float(robot_vel[1]), walls.tolist(), model), (vx, vy)


def _step_one(pos, vel, goals, tr: TraitArrays, robot_pos, robot_vel, walls, dt, rng, model):
    """``step_arrays`` for N = 1 on floats (nav_core.ped_one); same noise stream."""
    (ax, ay), (vx, vy) = _accel_one_of(pos, vel, goals, tr, robot_pos, robot_vel, walls, model)
    if rng is not None and model.noise > 0:
        (xi_x,), (xi_y,) = rng.normal(0.0, model.noise, size=(2, 1)).tolist()
        ax += xi_x
        ay += xi_y
    vx += ax * dt
    vy += ay * dt
    cap = min(1.0, model.speed_cap * tr.desired_speed.item() / max(math.hypot(vx, vy), 1e-12))
    vx *= cap
    vy *= cap
    (px, py), = pos.tolist()
    return np.array([[px + vx * dt, py + vy * dt]]), np.array([[vx, vy]])


def pedestrian_step(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt: float,
                    rng: np.random.Generator | None = None,
                    model: PedModel = DEFAULT_MODEL) -> tuple[np.ndarray, np.ndarray]:
    """Advance all pedestrians by ``dt`` [s] (semi-implicit Euler).

    ``pos``, ``vel``, ``goals`` (N, 2) [m], [m/s], [m]; ``traits`` a ``TraitArrays`` of
    length N, one ``PedestrianTraits`` (all alike) or a sequence of N; ``robot_pos``,
    ``robot_vel`` (2,) [m], [m/s]; ``walls`` (K, 2, 2) segments [m]; ``rng`` adds the
    acceleration noise (None: deterministic).  Returns the new ``(pos, vel)``, (N, 2) each.
    """
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0 < dt < math.inf:
        raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
    pos, vel, goals, traits, walls = _checked(pos, vel, goals, traits, walls)
    robot_pos, robot_vel = _robot(robot_pos, robot_vel)
    return step_arrays(pos, vel, goals, traits, robot_pos, robot_vel, walls, float(dt), rng,
                       model)
