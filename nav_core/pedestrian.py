"""The simulated pedestrian: a person told to treat the robot "as a bicycle on a sidewalk".

Model
-----
Each pedestrian ``i`` is a point mass (per-unit-mass forces, i.e. accelerations
[m/s²]) integrated with semi-implicit Euler::

    dv_i/dt = (v_des,i − v_i)/τ_i + Σ_j f_ij + Σ_k f_ik + f_ir + ξ_i

* **Driving term** (Helbing & Molnár 1995, eq. 2): relaxation with time ``τ_i``
  toward the desired velocity ``v_des,i``.  Without a robot threat
  ``v_des = v0_i e_goal``; at the goal (``goal_tolerance``) ``v_des = 0``.
* **Other pedestrians** (Helbing & Molnár 1995 with the circular specification of
  Helbing et al. 2000): ``f_ij = A e^{(2r − d_ij)/B} w(φ_ij) n_ij``, ``A = 2.1 m/s²``,
  ``B = 0.3 m``, ``n_ij`` unit vector from j to i, and the anisotropy
  ``w(φ) = λ + (1 − λ)(1 + cos φ)/2`` (λ = 0.35; φ the angle between i's heading and
  the direction to j) so people react more to what is in front of them.
* **Walls** (segments): ``f_ik = A_w e^{(r − d_ik)/B_w} n_ik`` with the perpendicular
  distance to the segment, ``A_w = 10 m/s²``, ``B_w = 0.2 m``.
* **The robot, short range**: the same Helbing law as a pedestrian (``A = 2.1``,
  ``B = 0.3``, body radii added).  A walker with only this term is the "plain
  Helbing pedestrian" of DESIGN.md: it barely notices the robot beyond ~1.5 m and
  passes it far closer than people do (``PedModel(anticipation=False)``).
* **The robot, anticipatory** (the "bicycle" reaction; in the spirit of the
  time-to-collision models of Karamouzas, Skinner & Guy 2014, *Phys. Rev. Lett.*
  113, 238701, and of Helbing & Molnár's own look-ahead): with ``d = p_r − p_i`` and
  ``w = v_r − v_i`` the pedestrian predicts the time to closest approach
  ``t* = −d·w/|w|²`` and the miss vector ``m = d + w t*`` (robot relative to the
  pedestrian at that moment).  If the robot is seen (field of view ±``fov_deg``, or
  heard: closer than ``hearing_range``, e.g. overtaking from behind),
  within ``reaction_range`` and ``0 < t* ≲ reaction_time`` (both soft-gated over
  ``ramp_t``/``ramp_r``), and ``|m|`` is less than the pedestrian's comfortable
  clearance ``c``, a lateral evasion velocity is added to ``v_des``::

      u = min(u_max, k (c − |m|) / max(t* − t_margin, t_min))    along  ê = unit(−m + b s n_side)

  i.e. they step aside fast enough (gain ``k`` > 1 covers the relaxation lag) to reach the clearance ``t_margin`` before
  closest approach, away from the predicted miss, with a bias ``b`` toward their
  preferred side ``s`` (``n_side`` the heading's right or left normal) that decides
  head-on encounters.  The evasion's component toward a wall closer than
  ``wall_comfort`` is removed, and the walking speed drops by up to ``slowdown``
  while the threat lasts (people slow a little when they cannot yet see how to pass).
* **Noise** ``ξ_i``: white Gaussian acceleration, σ = ``noise`` per axis, only when
  an ``rng`` is given.  Speeds are capped at ``speed_cap · v0_i``.

Per-participant traits (``PedestrianTraits``, drawn by ``draw_traits``; ranges in
``TRAIT_RANGES``): desired speed v0 ~ N(1.30, 0.12) clipped to [1.1, 1.5] m/s;
relaxation time τ ~ U(0.4, 0.6) s; reaction range ~ U(8, 14) m; reaction time
(look-ahead horizon) ~ U(3, 5) s; comfortable clearance (centre to centre) ~
U(0.9, 1.3) m; side preference right with probability 0.75, else left.

Limits: no body contact forces (a collision is only flagged by the simulator);
pedestrians anticipate only the robot, not each other (they use the Helbing term
among themselves); the field of view is a soft cone, no occlusion.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
import numpy as np

#: Documented ranges [lo, hi] of each drawn trait (``side`` is -1 right / +1 left).
TRAIT_RANGES: dict[str, tuple[float, float]] = {
    "desired_speed": (1.1, 1.5),
    "relaxation_time": (0.4, 0.6),
    "reaction_range": (8.0, 14.0),
    "reaction_time": (3.0, 5.0),
    "clearance": (0.9, 1.3),
    "side": (-1.0, 1.0),
}
P_RIGHT = 0.75  # share of right-keeping participants


@dataclass(frozen=True)
class PedestrianTraits:
    """One participant: ``desired_speed`` v0 [m/s], ``relaxation_time`` τ [s],
    ``reaction_range`` [m], ``reaction_time`` look-ahead horizon [s], ``clearance``
    comfortable centre-to-centre passing distance [m], ``side`` -1 = keeps right,
    +1 = keeps left."""

    desired_speed: float = 1.3
    relaxation_time: float = 0.5
    reaction_range: float = 11.0
    reaction_time: float = 4.0
    clearance: float = 1.1
    side: int = -1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "side":
                if value not in (-1, 1) or isinstance(value, bool):
                    raise ValueError(f"side: must be -1 (right) or +1 (left), got {value!r}")
                object.__setattr__(self, "side", int(value))
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                    or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{f.name}: must be a finite number > 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    def replace(self, **changes) -> "PedestrianTraits":
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, eq=False)
class TraitArrays:
    """Struct of arrays: the fields of ``PedestrianTraits``, each of shape (N,)."""

    desired_speed: np.ndarray
    relaxation_time: np.ndarray
    reaction_range: np.ndarray
    reaction_time: np.ndarray
    clearance: np.ndarray
    side: np.ndarray

    def __len__(self) -> int:
        return len(self.desired_speed)

    def replace(self, **changes) -> "TraitArrays":
        return dataclasses.replace(self, **{k: np.asarray(v, float) for k, v in changes.items()})

    def row(self, i: int) -> PedestrianTraits:
        return PedestrianTraits(**{f.name: (int(getattr(self, f.name)[i]) if f.name == "side"
                                            else float(getattr(self, f.name)[i]))
                                   for f in fields(self)})


_NAMES = tuple(f.name for f in fields(PedestrianTraits))


def stack_traits(traits, n: int) -> TraitArrays:
    """Broadcast ``traits`` to N pedestrians.

    ``traits``: one ``PedestrianTraits`` (applies to all), a sequence of N of them, or
    a ``TraitArrays`` of length N.  Raises ValueError on a length mismatch.
    """
    if isinstance(traits, TraitArrays):
        if len(traits) != n:
            raise ValueError(f"traits: expected {n} pedestrians, got {len(traits)}")
        return traits
    if isinstance(traits, PedestrianTraits):
        traits = [traits] * n
    traits = list(traits)
    if len(traits) != n:
        raise ValueError(f"traits: expected {n} pedestrians, got {len(traits)}")
    if not all(isinstance(t, PedestrianTraits) for t in traits):
        raise ValueError("traits: expected PedestrianTraits items")
    return TraitArrays(**{k: np.array([getattr(t, k) for t in traits], float).reshape(n)
                          for k in _NAMES})


def draw_traits(rng: np.random.Generator, n: int | None = None):
    """Draw one participant's traits (or a list of ``n``) from ``rng``; see ``TRAIT_RANGES``."""
    if n is not None:
        return [draw_traits(rng) for _ in range(int(n))]
    lo, hi = TRAIT_RANGES["desired_speed"]
    speed = float(np.clip(rng.normal(1.30, 0.12), lo, hi))

    def uniform(name: str) -> float:
        return float(rng.uniform(*TRAIT_RANGES[name]))

    return PedestrianTraits(
        desired_speed=speed,
        relaxation_time=uniform("relaxation_time"),
        reaction_range=uniform("reaction_range"),
        reaction_time=uniform("reaction_time"),
        clearance=uniform("clearance"),
        side=-1 if rng.random() < P_RIGHT else 1,
    )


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
    evade_gain: float = 2.0       # k: u = k·gap/t_avail, > 1 to outpace the relaxation lag
    t_margin: float = 1.0         # reach the clearance this long before closest approach [s]
    t_min: float = 0.5            # urgency floor [s]
    side_bias: float = 0.15       # b [m]
    slowdown: float = 0.15        # max fractional speed reduction under threat
    fov_deg: float = 100.0        # half-angle of the field of view [deg]
    hearing_range: float = 2.0    # a robot this close is noticed even from behind [m]
    ramp_t: float = 1.0           # soft gate width beyond reaction_time [s]
    ramp_r: float = 2.0           # soft gate width beyond reaction_range [m]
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
                raise ValueError(f"{name}: must be > 0")
        if self.anisotropy > 1:
            raise ValueError(f"anisotropy: must lie in [0, 1], got {self.anisotropy!r}")


DEFAULT_MODEL = PedModel()
PLAIN_HELBING = PedModel(anticipation=False)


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
    s = np.minimum(np.maximum((apx * abx + apy * aby) / len2, 0.0), 1.0)
    dx = apx - s * abx
    dy = apy - s * aby
    dist = np.hypot(dx, dy)
    inv = 1.0 / np.maximum(dist, 1e-9)
    return dist, dx * inv, dy * inv


def _accel(px, py, vx, vy, gx, gy, tr: TraitArrays, rx: float, ry: float, rvx: float,
           rvy: float, walls: np.ndarray, m: PedModel):
    """Acceleration components (each (N,)); the arithmetic runs on x/y parts separately
    because at N = 1 numpy's per-call overhead, not the flops, sets the cost."""
    v0 = tr.desired_speed
    lam = m.anisotropy
    half = 0.5 * (1.0 - lam)
    tgx = gx - px
    tgy = gy - py
    dist_goal = np.hypot(tgx, tgy)
    inv = 1.0 / np.maximum(dist_goal, 1e-9)
    ex = tgx * inv
    ey = tgy * inv
    # Heading: walking direction, falling back on the goal direction when standing.
    hx = vx + 0.2 * ex
    hy = vy + 0.2 * ey
    inv = 1.0 / np.maximum(np.hypot(hx, hy), 1e-9)
    hx = hx * inv
    hy = hy * inv

    dx = rx - px
    dy = ry - py
    dist_r = np.hypot(dx, dy)
    inv = 1.0 / np.maximum(dist_r, 1e-9)
    cos_r = (hx * dx + hy * dy) * inv
    f = m.a_robot * np.exp((m.radius + m.robot_radius - dist_r) / m.b_robot) \
        * (lam + half * (1.0 + cos_r)) * inv
    ax = -f * dx
    ay = -f * dy

    if len(walls):
        d_w, nwx, nwy = wall_geometry(px, py, walls)
    vdx = v0 * ex
    vdy = v0 * ey
    if m.anticipation:
        wx = rvx - vx
        wy = rvy - vy
        ww = wx * wx + wy * wy
        # ww -> 0 makes t* 0 or huge; either way the gates below switch the reaction off.
        t_star = -(dx * wx + dy * wy) / np.maximum(ww, 1e-9)
        mx = dx + wx * t_star
        my = dy + wy * t_star
        miss = np.hypot(mx, my)
        cos_fov = math.cos(math.radians(m.fov_deg))
        act = (np.minimum(np.maximum(1.0 + (tr.reaction_time - t_star) / m.ramp_t, 0.0), 1.0)
               * np.minimum(np.maximum(1.0 + (tr.reaction_range - dist_r) / m.ramp_r, 0.0), 1.0)
               * np.maximum(np.minimum(np.maximum((cos_r - cos_fov) / 0.3, 0.0), 1.0),
                            np.minimum(np.maximum(m.hearing_range - dist_r + 0.5, 0.0), 1.0))
               * (t_star > 0.0))
        gap = np.maximum(tr.clearance - miss, 0.0)
        speed = np.minimum(m.evade_speed_max,
                           m.evade_gain * gap / np.maximum(t_star - m.t_margin, m.t_min)) * act
        bias = m.side_bias * tr.side
        # Away from the predicted miss, nudged toward the preferred side (right = (hy, -hx)).
        bx = -mx - bias * hy
        by = -my + bias * hx
        inv = speed / np.maximum(np.hypot(bx, by), 1e-9)
        evx = bx * inv
        evy = by * inv
        if len(walls):
            g = np.minimum(np.maximum((m.wall_comfort - d_w)
                                      / max(m.wall_comfort - m.radius, 1e-6), 0.0), 1.0)
            toward = np.minimum(evx[:, None] * nwx + evy[:, None] * nwy, 0.0) * g
            evx = evx - (toward * nwx).sum(axis=1)
            evy = evy - (toward * nwy).sum(axis=1)
        slow = v0 * (1.0 - m.slowdown * act * np.minimum(gap / tr.clearance, 1.0))
        vdx = slow * ex + evx
        vdy = slow * ey + evy
        cap = np.minimum(1.0, m.speed_cap * v0 / np.maximum(np.hypot(vdx, vdy), 1e-12))
        vdx = vdx * cap
        vdy = vdy * cap
    walking = dist_goal >= m.goal_tolerance
    inv_tau = walking / tr.relaxation_time
    ax += (vdx - vx) * inv_tau + (walking - 1.0) * vx / tr.relaxation_time
    ay += (vdy - vy) * inv_tau + (walking - 1.0) * vy / tr.relaxation_time

    if len(px) > 1:
        dxij = px[:, None] - px[None, :]
        dyij = py[:, None] - py[None, :]
        dist = np.hypot(dxij, dyij)
        np.fill_diagonal(dist, np.inf)
        inv = 1.0 / dist
        cos_p = -(hx[:, None] * dxij + hy[:, None] * dyij) * inv
        mag = m.a_ped * np.exp((2.0 * m.radius - dist) / m.b_ped) \
            * (lam + half * (1.0 + cos_p)) * inv
        ax += (mag * dxij).sum(axis=1)
        ay += (mag * dyij).sum(axis=1)
    if len(walls):
        fw = m.a_wall * np.exp((m.radius - d_w) / m.b_wall)
        ax += (fw * nwx).sum(axis=1)
        ay += (fw * nwy).sum(axis=1)
    return ax, ay


def pedestrian_accel(pos, vel, goals, traits, robot_pos, robot_vel, walls,
                     model: PedModel = DEFAULT_MODEL) -> np.ndarray:
    """Deterministic acceleration (N, 2) [m/s²] of every pedestrian (no noise)."""
    pos, vel, goals, traits, walls = _checked(pos, vel, goals, traits, walls)
    rp = np.asarray(robot_pos, float).reshape(2)
    rv = np.asarray(robot_vel, float).reshape(2)
    ax, ay = _accel(pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], goals[:, 0], goals[:, 1],
                    traits, rp[0], rp[1], rv[0], rv[1], walls, model)
    return np.column_stack([ax, ay])


def _checked(pos, vel, goals, traits, walls):
    pos = np.asarray(pos, float).reshape(-1, 2)
    vel = np.asarray(vel, float).reshape(-1, 2)
    goals = np.asarray(goals, float).reshape(-1, 2)
    if vel.shape != pos.shape or goals.shape != pos.shape:
        raise ValueError(f"vel/goals: expected shape {pos.shape}, got {vel.shape}/{goals.shape}")
    walls = np.asarray(walls, float).reshape(-1, 2, 2)
    return pos, vel, goals, stack_traits(traits, len(pos)), walls


def step_arrays(pos: np.ndarray, vel: np.ndarray, goals: np.ndarray, traits: TraitArrays,
                robot_pos, robot_vel, walls: np.ndarray, dt: float,
                rng: np.random.Generator | None, model: PedModel):
    """``pedestrian_step`` without input checks, for the simulator's inner loop."""
    n = len(pos)
    if n == 0:
        return pos, vel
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


def pedestrian_step(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt: float,
                    rng: np.random.Generator | None = None,
                    model: PedModel = DEFAULT_MODEL) -> tuple[np.ndarray, np.ndarray]:
    """Advance all pedestrians by ``dt`` [s] (semi-implicit Euler).

    ``pos``, ``vel``, ``goals`` (N, 2) [m], [m/s], [m]; ``traits`` a ``TraitArrays`` of
    length N, a ``PedestrianTraits`` (all alike) or a sequence of N; ``robot_pos``,
    ``robot_vel`` (2,); ``walls`` (K, 2, 2) segments; ``rng`` adds the acceleration
    noise (None: deterministic).  Returns new ``(pos, vel)``, both (N, 2).
    """
    if not (isinstance(dt, (int, float)) and dt > 0):
        raise ValueError(f"dt: must be > 0, got {dt!r}")
    pos, vel, goals, traits, walls = _checked(pos, vel, goals, traits, walls)
    return step_arrays(pos, vel, goals, traits, np.asarray(robot_pos, float).reshape(2),
                       np.asarray(robot_vel, float).reshape(2), walls, float(dt), rng, model)
