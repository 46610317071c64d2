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

Traits per participant: nav_core.ped_traits, the constants: nav_core.ped_model (both
re-exported here).  The law is written once in nav_core.ped_law for a lockstep batch of
trials (shapes (L, N)); this module is its entry point for one crowd and for the batch
(``step_lockstep``).  A single pedestrian stepped alone goes through nav_core.ped_one, a
float transcription of the same equations (numpy's per-call overhead dominates at N = 1).

Limits: no body force between a pedestrian and the robot (the simulator flags the
collision instead); the field of view is a soft cone without occlusion; anticipation
is pairwise (no planning through a crowd); white noise only; two pedestrians meeting
exactly head-on with opposite side preferences and no noise mirror each other.
"""

from __future__ import annotations

import math
import os

import numpy as np

from nav_core import ped_kernel
from nav_core.ped_law import accel_batch, neighbour_pairs, py_hypot, wall_geometry
from nav_core.ped_model import DEFAULT_MODEL, PLAIN_HELBING, PedModel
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
           "step_lockstep", "wall_geometry"]


def _accel(px, py, vx, vy, gx, gy, tr: TraitArrays, rx: float, ry: float, rvx: float,
           rvy: float, walls: np.ndarray, m: PedModel):
    """Acceleration components, each (N,), of one crowd (nav_core.ped_law with L = 1 and
    numpy's ``hypot``, the crowd path's arithmetic whatever N)."""
    row = TraitArrays(*(np.asarray(a)[None] for a in (
        tr.desired_speed, tr.relaxation_time, tr.reaction_range, tr.reaction_time, tr.clearance,
        tr.side)))
    col = np.array([[rx], [ry], [rvx], [rvy]], float)
    ax, ay = accel_batch(px[None], py[None], vx[None], vy[None], gx[None], gy[None], row,
                         col[0:1], col[1:2], col[2:3], col[3:4], walls[None], m, np.hypot)
    return ax[0], ay[0]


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
        xi = rng.normal(0.0, model.noise, size=(2, 1)).tolist() \
            if rng is not None and model.noise > 0 else None
        return _step_one(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt, xi, model)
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


def _step_one(pos, vel, goals, tr: TraitArrays, robot_pos, robot_vel, walls, dt, xi, model):
    """``step_arrays`` for N = 1 on floats (nav_core.ped_one); ``xi`` the noise drawn,
    ``[[ξx], [ξy]]``, or None."""
    (ax, ay), (vx, vy) = _accel_one_of(pos, vel, goals, tr, robot_pos, robot_vel, walls, model)
    if xi is not None:
        (xi_x,), (xi_y,) = xi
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


def step_lockstep(pos: np.ndarray, vel: np.ndarray, goals: np.ndarray, traits: TraitArrays,
                  robot_pos: np.ndarray, robot_vel: np.ndarray, walls: np.ndarray, dt: float,
                  noise: np.ndarray | None, model: PedModel,
                  waiting: np.ndarray | None = None,
                  compiled: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One step of L trials' pedestrians at once: what ``step_arrays`` gives each trial
    alone, bit for bit, from one array operation.

    ``pos``, ``vel``, ``goals`` (L, N, 2); ``traits`` with (L, N) fields; ``robot_pos``,
    ``robot_vel`` (L, 2); ``walls`` (L, K, 2, 2); ``noise`` (L, 2, N) the acceleration
    noise already drawn (each trial's ``rng.normal(0, model.noise, (2, N))``) or None;
    ``waiting`` (L, N) pedestrians that stand still this step. Crowds above the dense
    pair search's size step trial by trial (their neighbour search is per crowd).
    ``compiled`` (default: unless the environment sets ``PEDSAFE_NO_JIT``) runs the same
    step compiled (nav_core.ped_kernel) where it reproduces this one bit for bit; one
    trial of one pedestrian steps on Python floats (nav_core.ped_one), which costs less
    than any array call and needs no compiler.
    """
    n = pos.shape[1]
    if compiled is None:
        compiled = not os.environ.get("PEDSAFE_NO_JIT")
    if n == 0:
        return pos, vel
    if n > 64 and len(pos) > 1:
        parts = [step_lockstep(pos[b:b + 1], vel[b:b + 1], goals[b:b + 1],
                               TraitArrays(*(getattr(traits, f)[b:b + 1] for f in _TRAIT_FIELDS)),
                               robot_pos[b:b + 1], robot_vel[b:b + 1], walls[b:b + 1], dt,
                               None if noise is None else noise[b:b + 1], model,
                               None if waiting is None else waiting[b:b + 1], compiled)
                 for b in range(len(pos))]
        return np.concatenate([p for p, _ in parts]), np.concatenate([v for _, v in parts])
    if len(pos) == 1 and n == 1:  # one pedestrian alone: floats beat any array call
        p, v = _step_one(pos[0], vel[0], goals[0],
                         TraitArrays(*(getattr(traits, f)[0] for f in _TRAIT_FIELDS)),
                         robot_pos[0], robot_vel[0], walls[0], dt,
                         None if noise is None else noise[0].tolist(), model)
        if waiting is not None and waiting[0, 0]:
            p, v = pos[0], np.zeros_like(vel[0])
        return p[None], v[None]
    if compiled and ped_kernel.available(n, walls.shape[1]):
        return ped_kernel.step(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt, noise,
                               model, waiting)
    hypot = py_hypot if n == 1 else np.hypot
    px, py, vx, vy = pos[..., 0], pos[..., 1], vel[..., 0], vel[..., 1]
    ax, ay = accel_batch(px, py, vx, vy, goals[..., 0], goals[..., 1], traits,
                         robot_pos[:, 0:1], robot_pos[:, 1:2], robot_vel[:, 0:1],
                         robot_vel[:, 1:2], walls, model, hypot)
    if noise is not None:
        ax = ax + noise[:, 0]
        ay = ay + noise[:, 1]
    vx = vx + ax * dt
    vy = vy + ay * dt
    cap = np.minimum(1.0, model.speed_cap * traits.desired_speed
                     / np.maximum(hypot(vx, vy), 1e-12))
    new_vel = np.empty(pos.shape)
    new_vel[..., 0] = vx * cap
    new_vel[..., 1] = vy * cap
    new_pos = pos + new_vel * dt
    if waiting is not None and waiting.any():
        new_pos = np.where(waiting[..., None], pos, new_pos)
        new_vel = np.where(waiting[..., None], 0.0, new_vel)
    return new_pos, new_vel


_TRAIT_FIELDS = ("desired_speed", "relaxation_time", "reaction_range", "reaction_time",
                 "clearance", "side")

