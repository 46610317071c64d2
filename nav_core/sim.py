"""Simulated passing trials: the robot under a navigator, pedestrians under their model.

One tick (``dt`` = 20 ms, 50 Hz), everything sampled at the same instant t:

1. ``navigate`` (nav_core.navigator) turns the robot state and the pedestrians'
   positions/velocities into forces and the saturated command ``(v_cmd, ω_cmd)``
   (eq. 4 with the base's velocity and acceleration limits, DESIGN.md "Limits");
2. the base realises the command exactly: the pose follows the unicycle arc
   (``step_pose``) and the robot's velocity becomes the command;
3. the pedestrians advance one step of ``nav_core.pedestrian`` seeing the robot's
   position and velocity at t.

A trial stops when the robot is inside the goal zone and every pedestrian has been
passed (along the start→goal axis) or walks beyond the goal, or at the scenario's
time limit.  A collision is flagged whenever a centre distance drops below
``robot_radius + radius`` of the pedestrian model (0.35 + 0.25 m); nothing stops the
trial then, so the metrics still see the whole encounter.

Randomness: ``seed`` feeds a ``SeedSequence`` with independent streams for the
traits (if not given), the pedestrians' noise and, if the scenario is given by name,
its jitter — so a trial is a pure function of its arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nav_core.dynamics import step_pose
from nav_core.navigator import navigate
from nav_core.params import Params, Variant, params_for
from nav_core.pedestrian import (DEFAULT_MODEL, PedModel, TraitArrays, draw_traits, stack_traits,
                                 step_arrays)
from nav_core.scenarios import Scenario, make_scenario
from nav_core.state import RobotState


@dataclass(frozen=True, eq=False)
class World:
    """The simulated world at time ``t`` [s]: the robot, the pedestrians ``ped_pos``,
    ``ped_vel``, ``ped_goal`` (N, 2) with their ``traits``, the ``walls`` (K, 2, 2), the
    robot's ``goal`` (2,), whether the pedestrians walk (``peds_active``; each also waits
    for its ``ped_start_time`` (N,) [s]) and their model."""

    t: float
    robot: RobotState
    ped_pos: np.ndarray
    ped_vel: np.ndarray
    ped_goal: np.ndarray
    traits: TraitArrays
    walls: np.ndarray
    goal: np.ndarray
    peds_active: bool = True
    model: PedModel = DEFAULT_MODEL
    ped_start_time: np.ndarray | None = None


def trial_streams(seed) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """Independent generators (traits, pedestrian noise, scenario jitter) for ``seed``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    traits, noise, scenario = np.random.SeedSequence(int(seed)).spawn(3)
    return (np.random.default_rng(traits), np.random.default_rng(noise),
            np.random.default_rng(scenario))


def scenario_traits(scenario: Scenario, traits, rng: np.random.Generator) -> TraitArrays:
    """Traits for the scenario's pedestrians: ``traits`` (one, a sequence or arrays) or,
    if None, drawn from ``rng``; the scenario's ``ped_speed`` overrides desired speeds."""
    n = scenario.n_peds
    arrays = stack_traits(draw_traits(rng, n) if traits is None else traits, n)
    if scenario.ped_speed is not None:
        arrays = arrays.replace(desired_speed=scenario.ped_speed)
    return arrays


def make_world(scenario: Scenario, traits=None, rng=None, model: PedModel = DEFAULT_MODEL,
               peds_active: bool = True) -> World:
    """The world at the start of ``scenario``: robot at rest at its start pose,
    pedestrians at rest at theirs.  ``rng`` (Generator or int) draws missing traits."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(0 if rng is None else rng)
    return World(t=0.0, robot=scenario.robot_state, ped_pos=scenario.ped_start.copy(),
                 ped_vel=np.zeros_like(scenario.ped_start), ped_goal=scenario.ped_goal.copy(),
                 traits=scenario_traits(scenario, traits, rng), walls=scenario.walls,
                 goal=scenario.robot_goal.copy(), peds_active=bool(peds_active), model=model,
                 ped_start_time=scenario.ped_start_time)


def _walk(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt, rng, model, waiting):
    """Pedestrian step in which those flagged ``waiting`` (N,) stand still."""
    new_pos, new_vel = step_arrays(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt,
                                   rng, model)
    if waiting is not None and waiting.any():
        new_pos = np.where(waiting[:, None], pos, new_pos)
        new_vel = np.where(waiting[:, None], 0.0, new_vel)
    return new_pos, new_vel


def world_step(world: World, v: float, omega: float, dt: float,
               rng: np.random.Generator | None = None) -> World:
    """Advance ``world`` by ``dt`` [s] with the robot moving at the realised ``v`` [m/s],
    ``omega`` [rad/s] (the caller applies the base's limits).  Inactive pedestrians
    stand still.  ``rng`` adds the pedestrians' noise."""
    if not dt > 0:
        raise ValueError(f"dt: must be > 0, got {dt!r}")
    r = world.robot
    if world.peds_active:
        waiting = None if world.ped_start_time is None else world.t < world.ped_start_time
        pos, vel = _walk(world.ped_pos, world.ped_vel, world.ped_goal, world.traits,
                         (r.x, r.y), (r.v * math.cos(r.theta), r.v * math.sin(r.theta)),
                         world.walls, dt, rng, world.model, waiting)
    else:
        pos, vel = world.ped_pos, np.zeros_like(world.ped_vel)
    x, y, theta = step_pose(r.x, r.y, r.theta, float(v), float(omega), dt)
    return World(t=world.t + dt, robot=RobotState(x, y, theta, float(v), float(omega)),
                 ped_pos=pos, ped_vel=vel, ped_goal=world.ped_goal, traits=world.traits,
                 walls=world.walls, goal=world.goal, peds_active=world.peds_active,
                 model=world.model, ped_start_time=world.ped_start_time)


def observe(world: World) -> tuple[RobotState, np.ndarray, np.ndarray]:
    """What a perfect sensor sees: the robot and copies of the pedestrians' (N, 2)
    positions [m] and velocities [m/s]."""
    return world.robot, world.ped_pos.copy(), world.ped_vel.copy()


def centre_distances(world: World) -> np.ndarray:
    """(N,) robot-to-pedestrian centre distances [m]."""
    return np.hypot(world.ped_pos[:, 0] - world.robot.x, world.ped_pos[:, 1] - world.robot.y)


@dataclass(frozen=True, eq=False)
class TrialResult:
    """Time series of one trial (T samples at t = k·dt) and its outcome.

    ``walls`` (K, 2, 2) and ``goal`` (2,) of the scenario as run [m].
    Robot: ``t``, ``robot_x``, ``robot_y``, ``robot_theta``, ``robot_v``, ``robot_omega``,
    ``v_cmd``, ``omega_cmd`` (T,).  Pedestrians: ``ped_pos``, ``ped_vel`` (T, N, 2).
    Navigator at each tick (world frame, [N]): ``f_des`` (T, 2) eq. (6); ``f_soc`` (T, 2)
    summed over pedestrians and ``f_soc_ped`` (T, N, 2); ``f_bnd`` (T, 2) summed over walls;
    ``force`` (T, 2) total; ``s`` (T,) eq. (8); ``v_des`` (T, 2) [m/s]; ``pttc`` (T, N) [s].
    ``metrics``: nav_core.metrics.TrialMetrics; ``collided`` (and ``collision_time`` [s],
    NaN if none); ``reached_goal``; ``min_distance`` [m] over the samples.
    """

    scenario: str
    variant: Variant
    seed: int
    dt: float
    params: Params
    walls: np.ndarray
    goal: np.ndarray
    t: np.ndarray
    robot_x: np.ndarray
    robot_y: np.ndarray
    robot_theta: np.ndarray
    robot_v: np.ndarray
    robot_omega: np.ndarray
    v_cmd: np.ndarray
    omega_cmd: np.ndarray
    ped_pos: np.ndarray
    ped_vel: np.ndarray
    f_des: np.ndarray
    f_soc: np.ndarray
    f_soc_ped: np.ndarray
    f_bnd: np.ndarray
    force: np.ndarray
    s: np.ndarray
    v_des: np.ndarray
    pttc: np.ndarray
    metrics: object
    collided: bool
    collision_time: float
    reached_goal: bool
    min_distance: float

    @property
    def robot_xy(self) -> np.ndarray:
        """(T, 2) robot positions [m]."""
        return np.column_stack([self.robot_x, self.robot_y])

    def __len__(self) -> int:
        return len(self.t)


def run_trial(scenario: Scenario | str, variant: Variant | str, params: Params | None = None,
              traits=None, seed: int = 0, dt: float = 0.02,
              model: PedModel = DEFAULT_MODEL, metrics: bool = True) -> TrialResult:
    """Simulate one trial of ``scenario`` (a Scenario, or a name built from ``seed``) with
    navigator ``variant``.  ``params`` default to Table I (``params_for`` zeroes T_h for the
    plain variants); ``traits`` as in ``scenario_traits`` (None: drawn from ``seed``);
    ``dt`` [s] the control period.  ``metrics=False`` skips nav_core.metrics."""
    variant = Variant(variant)
    if params is not None and not isinstance(params, Params):
        raise ValueError(f"params: expected a Params, got {type(params).__name__}")
    params = params_for(variant, params)
    if not (isinstance(dt, (int, float)) and 0 < dt <= 0.5):
        raise ValueError(f"dt: must lie in (0, 0.5] s, got {dt!r}")
    trait_rng, noise_rng, scen_rng = trial_streams(seed)
    if isinstance(scenario, str):
        scenario = make_scenario(scenario, scen_rng)
    world = make_world(scenario, traits, trait_rng, model)
    walls, goal, ped_goal, tr = world.walls, world.goal, world.ped_goal, world.traits
    start_time = world.ped_start_time
    n = scenario.n_peds
    n_max = int(math.ceil(scenario.duration / dt)) + 1

    rec = np.empty((n_max, 8))  # x, y, theta, v, omega, v_cmd, omega_cmd, s
    vec = np.empty((n_max, 3, 2))  # f_des, force, v_des
    f_bnd_wall = np.empty((n_max, len(walls), 2))
    ped_pos = np.empty((n_max, n, 2))
    ped_vel = np.empty((n_max, n, 2))
    f_soc_ped = np.empty((n_max, n, 2))
    pttc = np.empty((n_max, n))

    start = scenario.robot_start[:2]
    axis = goal - start
    axis_len = float(np.hypot(*axis))
    axis = axis / axis_len if axis_len > 0 else np.array([1.0, 0.0])
    reached = False
    passed = np.zeros(n, bool)
    scanned = 0

    x, y, theta = (float(c) for c in scenario.robot_start)
    v = omega = 0.0
    pos, vel = world.ped_pos, world.ped_vel
    gx, gy = float(goal[0]), float(goal[1])
    for k in range(n_max):
        out = navigate(RobotState(x, y, theta, v, omega), pos, vel, walls, goal, params,
                       variant, dt)
        rec[k] = (x, y, theta, v, omega, out.v_cmd, out.omega_cmd, out.s)
        vec[k, 0] = out.f_des
        vec[k, 1] = out.force
        vec[k, 2] = out.v_des
        f_bnd_wall[k] = out.f_bnd
        ped_pos[k] = pos
        ped_vel[k] = vel
        f_soc_ped[k] = out.f_soc
        pttc[k] = out.pttc
        if math.hypot(x - gx, y - gy) <= scenario.goal_radius:
            # Passing is only asked in the goal zone, from the history not yet scanned:
            # level with or behind the robot along the axis at some sample.
            along = (ped_pos[scanned:k + 1] - rec[scanned:k + 1, None, :2]) @ axis
            passed |= (along <= 0.0).any(axis=0)
            scanned = k + 1
            if bool(np.all(passed | ((pos - start) @ axis >= axis_len))):
                reached = True
                break
        if k == n_max - 1:
            break
        waiting = None if start_time is None else k * dt < start_time
        pos, vel = _walk(pos, vel, ped_goal, tr, (x, y), (v * math.cos(theta), v * math.sin(theta)),
                         walls, dt, noise_rng, model, waiting)
        v, omega = out.v_cmd, out.omega_cmd
        x, y, theta = step_pose(x, y, theta, v, omega, dt)

    T = k + 1
    rec, vec = rec[:T], vec[:T]
    t = np.arange(T) * dt
    ped_pos, f_soc_ped = ped_pos[:T].copy(), f_soc_ped[:T].copy()
    dist = np.hypot(ped_pos[..., 0] - rec[:, :1], ped_pos[..., 1] - rec[:, 1:2])  # (T, N)
    hit = np.flatnonzero(dist.min(axis=1) < model.radius + model.robot_radius)
    collide_at = float(t[hit[0]]) if len(hit) else math.nan
    result = dict(
        scenario=scenario.name, variant=variant, seed=int(seed), dt=float(dt), params=params,
        walls=walls, goal=goal, t=t, robot_x=rec[:, 0].copy(), robot_y=rec[:, 1].copy(),
        robot_theta=rec[:, 2].copy(), robot_v=rec[:, 3].copy(), robot_omega=rec[:, 4].copy(),
        v_cmd=rec[:, 5].copy(), omega_cmd=rec[:, 6].copy(), s=rec[:, 7].copy(),
        f_des=vec[:, 0].copy(), f_soc=f_soc_ped.sum(axis=1), f_bnd=f_bnd_wall[:T].sum(axis=1),
        force=vec[:, 1].copy(), v_des=vec[:, 2].copy(), ped_pos=ped_pos,
        ped_vel=ped_vel[:T].copy(), f_soc_ped=f_soc_ped, pttc=pttc[:T].copy(),
        collided=not math.isnan(collide_at), collision_time=collide_at, reached_goal=reached,
        min_distance=float(dist.min()) if dist.size else math.inf, metrics=None)
    if metrics and T >= 2:
        from nav_core.metrics import trial_metrics
        result["metrics"] = trial_metrics(
            t, np.column_stack([result["robot_x"], result["robot_y"]]), result["robot_theta"],
            result["robot_v"], result["ped_pos"], result["ped_vel"], start=start, goal=goal,
            walls=walls if len(walls) else None)
    return TrialResult(**result)
