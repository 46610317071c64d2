"""Simulated passing trials: the robot under a navigator, pedestrians under their model.

One tick (``dt`` = 20 ms, 50 Hz), everything sampled at the same instant t:

1. ``navigate`` (nav_core.navigator) turns the robot state and the pedestrians'
   positions/velocities into forces and the saturated command ``(v_cmd, ω_cmd)``
   (eq. 4 with the base's velocity and acceleration limits, docs/model.md "Saturation");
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

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from nav_core.dynamics import step_pose
from nav_core.metrics import TrialMetrics
from nav_core.navigators import Navigator, SocialForce, navigator_for, navigator_name, step_batch
from nav_core.params import Params, Variant
from nav_core.pedestrian import (
    DEFAULT_MODEL,
    PedModel,
    TraitArrays,
    draw_traits,
    merge_traits,
    stack_traits,
    step_arrays,
)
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
    if None, drawn from ``rng``; the scenario's ``ped_speed`` overrides desired speeds.
    A mapping, e.g. ``{"desired_speed": 1.0}``, sets those traits on the drawn ones and
    keeps the rest (merged after the scenario's ``ped_speed``: what you set wins)."""
    n = scenario.n_peds
    overrides = traits if isinstance(traits, Mapping) else None
    if overrides is not None:
        traits = None
    arrays = stack_traits(draw_traits(rng, n) if traits is None else traits, n)
    if scenario.ped_speed is not None:
        arrays = arrays.replace(desired_speed=scenario.ped_speed)
    return arrays if overrides is None else merge_traits(arrays, overrides, n)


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
    variant: Variant | str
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
    metrics: TrialMetrics | None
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


@dataclass(frozen=True)
class TrialSpec:
    """One trial of a lockstep batch: its ``scenario`` (a Scenario, or a name built from
    ``seed``), its pedestrians' ``traits`` (None: drawn from ``seed``; a mapping: drawn, then
    those traits set) and ``seed``."""

    scenario: Scenario | str
    traits: object = None
    seed: int = 0


def run_trial(scenario: Scenario | str, variant: Variant | str | Navigator, params: Params | None = None,
              traits=None, seed: int = 0, dt: float = 0.02,
              model: PedModel = DEFAULT_MODEL, metrics: bool = True) -> TrialResult:
    """Simulate one trial of ``scenario`` (a Scenario, or a name built from ``seed``) with
    navigator ``variant`` (a paper variant, a ``Navigator`` or a ``"package.module:Name"``
    spec, nav_core.navigators).  ``params`` default to Table I (``params_for`` zeroes T_h for the
    plain variants); ``traits`` as in ``scenario_traits`` (None: drawn from ``seed``);
    ``dt`` [s] the control period.  ``metrics=False`` skips nav_core.metrics."""
    (result,) = run_trials([TrialSpec(scenario, traits, seed)], variant, params, dt, model,
                           metrics)
    return result


def run_trials(specs, variant: Variant | str | Navigator, params: Params | None = None, dt: float = 0.02,
               model: PedModel = DEFAULT_MODEL, metrics: bool = True) -> list[TrialResult]:
    """Simulate several trials of one navigator in lockstep; each result equals what
    ``run_trial`` gives for its spec alone.

    ``specs``: TrialSpec (or (scenario, traits, seed) tuples) whose scenarios have the
    same number of pedestrians and walls. The navigator runs once per tick for the
    whole batch (``navigate_batch``); a finished trial stops stepping its pedestrians
    and consuming its noise stream, so batching changes no trial's random draws.
    A custom navigator (nav_core.navigators) runs through ``step_batch``; its trials carry
    its ``navigator_name`` as ``variant`` and ``params`` as given (Table I if None).
    """
    if params is not None and not isinstance(params, Params):
        raise ValueError(f"params: expected a Params, got {type(params).__name__}")
    navigator = navigator_for(variant, params)
    if isinstance(navigator, SocialForce):
        variant, params = navigator.variant, navigator.params
    else:
        variant, params = navigator_name(navigator), params or Params()
    if not (isinstance(dt, (int, float)) and 0 < dt <= 0.5):
        raise ValueError(f"dt: must lie in (0, 0.5] s, got {dt!r}")
    specs = [s if isinstance(s, TrialSpec) else TrialSpec(*s) for s in specs]
    if not specs:
        raise ValueError("specs: at least one trial is required")
    trials = [_TrialState(spec, dt, model) for spec in specs]
    shapes = {(t.n, len(t.walls)) for t in trials}
    if len(shapes) > 1:
        raise ValueError(f"specs: scenarios differ in pedestrian/wall counts {sorted(shapes)}")
    walls = np.stack([t.walls for t in trials])
    goal = np.stack([t.goal for t in trials])
    live = list(range(len(trials)))
    k = 0
    while live:
        state = np.array([trials[i].robot for i in live])  # (B, 5): x, y, θ, v, ω
        out = step_batch(navigator, *state.T, np.stack([trials[i].pos for i in live]),
                         np.stack([trials[i].vel for i in live]), walls[live], goal[live], dt)
        still = []
        for b, i in enumerate(live):
            if trials[i].record_and_step(k, b, out, dt, model):
                still.append(i)
        live = still
        k += 1
    results = [t.result(params, variant, dt, model) for t in trials]
    if metrics:
        results = [_with_metrics(r, t) for r, t in zip(results, trials)]
    return results


class _TrialState:
    """One trial's running state and preallocated records inside ``run_trials``."""

    def __init__(self, spec: TrialSpec, dt: float, model: PedModel) -> None:
        trait_rng, self.noise_rng, scen_rng = trial_streams(spec.seed)
        scenario = spec.scenario
        if isinstance(scenario, str):
            scenario = make_scenario(scenario, scen_rng)
        world = make_world(scenario, spec.traits, trait_rng, model)
        self.scenario, self.seed = scenario, int(spec.seed)
        self.walls, self.goal, self.ped_goal, self.traits = (world.walls, world.goal,
                                                             world.ped_goal, world.traits)
        self.start_time = world.ped_start_time
        self.n = n = scenario.n_peds
        self.n_max = n_max = int(math.ceil(scenario.duration / dt)) + 1
        self.rec = np.empty((n_max, 8))  # x, y, theta, v, omega, v_cmd, omega_cmd, s
        self.vec = np.empty((n_max, 3, 2))  # f_des, force, v_des
        self.f_bnd_wall = np.empty((n_max, len(self.walls), 2))
        self.ped_pos = np.empty((n_max, n, 2))
        self.ped_vel = np.empty((n_max, n, 2))
        self.f_soc_ped = np.empty((n_max, n, 2))
        self.pttc = np.empty((n_max, n))
        self.start = scenario.robot_start[:2]
        axis = self.goal - self.start
        self.axis_len = float(np.hypot(*axis))
        self.axis = axis / self.axis_len if self.axis_len > 0 else np.array([1.0, 0.0])
        self.reached = False
        self.passed = np.zeros(n, bool)
        self.scanned = 0
        self.robot = [float(c) for c in scenario.robot_start] + [0.0, 0.0]
        self.pos, self.vel = world.ped_pos, world.ped_vel
        self.length = 0

    def record_and_step(self, k: int, b: int, out, dt: float, model: PedModel) -> bool:
        """Record tick ``k`` (row ``b`` of the batch output); advance; False once done."""
        x, y, theta, v, omega = self.robot
        v_cmd, omega_cmd = float(out.v_cmd[b]), float(out.omega_cmd[b])
        self.rec[k] = (x, y, theta, v, omega, v_cmd, omega_cmd, out.s[b])
        self.vec[k, 0] = out.f_des[b]
        self.vec[k, 1] = out.force[b]
        self.vec[k, 2] = out.v_des[b]
        self.f_bnd_wall[k] = out.f_bnd[b]
        self.ped_pos[k] = self.pos
        self.ped_vel[k] = self.vel
        self.f_soc_ped[k] = out.f_soc[b]
        self.pttc[k] = out.pttc[b]
        self.length = k + 1
        gx, gy = self.goal
        if math.hypot(x - gx, y - gy) <= self.scenario.goal_radius:
            # Passing is only asked in the goal zone, from the history not yet scanned:
            # level with or behind the robot along the axis at some sample.
            along = (self.ped_pos[self.scanned:k + 1] - self.rec[self.scanned:k + 1, None, :2]) \
                @ self.axis
            self.passed |= (along <= 0.0).any(axis=0)
            self.scanned = k + 1
            if bool(np.all(self.passed | ((self.pos - self.start) @ self.axis >= self.axis_len))):
                self.reached = True
                return False
        if k == self.n_max - 1:
            return False
        waiting = None if self.start_time is None else k * dt < self.start_time
        self.pos, self.vel = _walk(self.pos, self.vel, self.ped_goal, self.traits, (x, y),
                                   (v * math.cos(theta), v * math.sin(theta)), self.walls, dt,
                                   self.noise_rng, model, waiting)
        x, y, theta = step_pose(x, y, theta, v_cmd, omega_cmd, dt)
        self.robot = [x, y, theta, v_cmd, omega_cmd]
        return True

    def result(self, params: Params, variant: Variant, dt: float,
               model: PedModel) -> TrialResult:
        T = self.length
        rec, vec = self.rec[:T], self.vec[:T]
        t = np.arange(T) * dt
        ped_pos, f_soc_ped = self.ped_pos[:T].copy(), self.f_soc_ped[:T].copy()
        dist = np.hypot(ped_pos[..., 0] - rec[:, :1], ped_pos[..., 1] - rec[:, 1:2])  # (T, N)
        hit = np.flatnonzero(dist.min(axis=1) < model.radius + model.robot_radius)
        collide_at = float(t[hit[0]]) if len(hit) else math.nan
        return TrialResult(
            scenario=self.scenario.name, variant=variant, seed=self.seed, dt=float(dt),
            params=params, walls=self.walls, goal=self.goal, t=t, robot_x=rec[:, 0].copy(),
            robot_y=rec[:, 1].copy(), robot_theta=rec[:, 2].copy(), robot_v=rec[:, 3].copy(),
            robot_omega=rec[:, 4].copy(), v_cmd=rec[:, 5].copy(), omega_cmd=rec[:, 6].copy(),
            s=rec[:, 7].copy(), f_des=vec[:, 0].copy(), f_soc=f_soc_ped.sum(axis=1),
            f_bnd=self.f_bnd_wall[:T].sum(axis=1), force=vec[:, 1].copy(),
            v_des=vec[:, 2].copy(), ped_pos=ped_pos, ped_vel=self.ped_vel[:T].copy(),
            f_soc_ped=f_soc_ped, pttc=self.pttc[:T].copy(),
            collided=not math.isnan(collide_at), collision_time=collide_at,
            reached_goal=self.reached,
            min_distance=float(dist.min()) if dist.size else math.inf, metrics=None)


def _with_metrics(result: TrialResult, trial: _TrialState) -> TrialResult:
    if len(result) < 2:
        return result
    from nav_core.metrics import trial_metrics

    metrics = trial_metrics(result.t, result.robot_xy, result.robot_theta, result.robot_v,
                            result.ped_pos, result.ped_vel, start=trial.start, goal=trial.goal,
                            walls=trial.walls)
    return dataclasses.replace(result, metrics=metrics)
