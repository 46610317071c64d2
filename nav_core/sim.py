"""Simulated passing trials: the robot under a navigator, pedestrians under their model.

One tick (``dt`` = 20 ms, 50 Hz), everything sampled at the same instant t:

1. ``navigate`` (nav_core.navigator) turns the robot state and the pedestrians'
   positions/velocities into forces and the saturated command ``(v_cmd, ω_cmd)``
   (eq. 4 with the base's velocity and acceleration limits, docs/model.md "Saturation");
2. the base realises the command exactly: the pose follows the unicycle arc
   (``step_pose``) and the robot's velocity becomes the command;
3. the pedestrians advance one step of ``nav_core.pedestrian`` seeing the robot's
   position and velocity at t.

That is the default ``SimModel`` (nav_core.sensing). With another, step 1 sees what the
trial's ``Observer`` makes of the world (ideal: the exact relative geometry; perception:
robot_link.sim_sensing's tracks and walls), in the odom frame, from the odometry's pose
and velocity; step 2 is the ``BaseResponse``'s lag, limits and odometry drift. The goal
zone is then judged on the odometry's pose (what the robot knows), everything else on
the truth.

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

from nav_core.actuation import odom_step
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
from nav_core.sensing import EXACT, IdealObserver, Sensing, SimModel, Truth, match_tracks, world_to_odom
from nav_core.state import RobotState

# Where the padding rows of a lockstep batch sit [m]: pedestrians and walls this far away
# exert exactly zero force (e^{-1e9/β} underflows), so a trial seeing fewer tracks or walls
# than its batch-mates navigates as it would alone.
_FAR = 1e9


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
    ``sim`` the SimModel run. With an observer (any but the exact default) the navigator's
    vectors are in the odom frame, ``f_soc_ped`` / ``pttc`` are those of the track matched
    to each pedestrian (0 / +inf when unseen) and ``f_soc`` sums every track's; then
    ``odom_pose`` (T, 3) the odometry's x, y, θ; ``track_pos`` / ``track_vel`` (T, N, 2) the
    matched track in the world frame (NaN when unseen); ``track_age`` (T,) [s] the age of
    the newest sensor frame behind the tracks. None with the exact default.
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
    sim: SimModel = EXACT
    odom_pose: np.ndarray | None = None
    track_pos: np.ndarray | None = None
    track_vel: np.ndarray | None = None
    track_age: np.ndarray | None = None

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
              model: PedModel = DEFAULT_MODEL, metrics: bool = True, *,
              sim: SimModel = EXACT, observers=None) -> TrialResult:
    """Simulate one trial of ``scenario`` (a Scenario, or a name built from ``seed``) with
    navigator ``variant`` (a paper variant, a ``Navigator`` or a ``"package.module:Name"``
    spec, nav_core.navigators).  ``params`` default to Table I (``params_for`` zeroes T_h for the
    plain variants); ``traits`` as in ``scenario_traits`` (None: drawn from ``seed``);
    ``dt`` [s] the control period.  ``metrics=False`` skips nav_core.metrics.  ``sim`` and
    ``observers`` as in ``run_trials``."""
    (result,) = run_trials([TrialSpec(scenario, traits, seed)], variant, params, dt, model,
                           metrics, sim=sim, observers=observers)
    return result


def run_trials(specs, variant: Variant | str | Navigator, params: Params | None = None, dt: float = 0.02,
               model: PedModel = DEFAULT_MODEL, metrics: bool = True, *,
               sim: SimModel = EXACT, observers=None) -> list[TrialResult]:
    """Simulate several trials of one navigator in lockstep; each result equals what
    ``run_trial`` gives for its spec alone.

    ``specs``: TrialSpec (or (scenario, traits, seed) tuples) whose scenarios have the
    same number of pedestrians and walls. The navigator runs once per tick for the
    whole batch (``navigate_batch``); a finished trial stops stepping its pedestrians
    and consuming its noise stream, so batching changes no trial's random draws.
    A custom navigator (nav_core.navigators) runs through ``step_batch``; its trials carry
    its ``navigator_name`` as ``variant`` and ``params`` as given (Table I if None).

    ``sim`` (nav_core.sensing.SimModel) how the trials sense and move; ``observers`` a
    factory ``(scenario, seed, dt) -> Observer`` for ``sensing = perception`` (e.g.
    robot_link.sim_sensing.PerceptionObservers; nav_core has no sensors).
    """
    if not isinstance(sim, SimModel):
        raise ValueError(f"sim: expected a SimModel, got {type(sim).__name__}")
    if sim.sensing is Sensing.PERCEPTION and observers is None:
        raise ValueError("observers: sensing 'perception' needs an observer factory "
                         "(robot_link.sim_sensing.PerceptionObservers)")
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
    trials = [_TrialState(spec, dt, model, sim, observers) for spec in specs]
    shapes = {(t.n, len(t.walls)) for t in trials}
    if len(shapes) > 1:
        raise ValueError(f"specs: scenarios differ in pedestrian/wall counts {sorted(shapes)}")
    walls = np.stack([t.walls for t in trials])
    goal = np.stack([t.goal for t in trials])
    live = list(range(len(trials)))
    k = 0
    while live:
        state = np.array([trials[i].nav_state() for i in live])  # (B, 5): x, y, θ, v, ω
        if sim.exact:
            pos, vel = (np.stack([trials[i].pos for i in live]),
                        np.stack([trials[i].vel for i in live]))
            seen_walls = walls[live]
        else:
            pos, vel, seen_walls = _padded([trials[i].observe(k, dt) for i in live])
        out = step_batch(navigator, *state.T, pos, vel, seen_walls, goal[live], dt)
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


def _padded(seen: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, M, 2) positions and velocities and (B, K, 2, 2) walls of a batch's ``Seen``s,
    each padded to the batch's largest M and K with rows at ``_FAR`` (zero force)."""
    b = len(seen)
    m = max(len(s.ped_pos) for s in seen)
    n_w = max(len(s.walls) for s in seen)
    pos, vel = np.full((b, m, 2), _FAR), np.zeros((b, m, 2))
    walls = np.full((b, n_w, 2, 2), _FAR)
    walls[..., 1, 0] += 1.0
    for i, s in enumerate(seen):
        pos[i, :len(s.ped_pos)] = s.ped_pos
        vel[i, :len(s.ped_vel)] = s.ped_vel
        walls[i, :len(s.walls)] = s.walls
    return pos, vel, walls


class _TrialState:
    """One trial's running state and preallocated records inside ``run_trials``."""

    def __init__(self, spec: TrialSpec, dt: float, model: PedModel, sim: SimModel = EXACT,
                 observers=None) -> None:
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
        self.sim = sim
        self.odom = tuple(self.robot[:3])  # the odom frame starts on the world
        self.odom_vel = (0.0, 0.0)
        self.cmd = (0.0, 0.0)
        self.observer = None
        if not sim.exact:
            self.observer = IdealObserver() if sim.sensing is Sensing.IDEAL \
                else observers(scenario, self.seed, dt)
            self.odom_rec = np.empty((n_max, 3))
            self.track = np.full((n_max, 2, n, 2), np.nan)  # matched track: pos, vel (world)
            self.track_age = np.full(n_max, np.nan)
            self.f_soc_sum = np.empty((n_max, 2))
            self.match = np.full(n, -1)

    def nav_state(self) -> list:
        """x, y, θ, v, ω as the navigator knows them: the odometry's pose (exact by default)
        and the velocity it integrates from (the last command, or the odometry's)."""
        base = self.sim.base
        if base is None:
            return [*self.odom, *self.robot[3:]] if self.observer is not None else self.robot
        return [*self.odom, *base.integrated_from(self.cmd, self.odom_vel)]

    def observe(self, k: int, dt: float):
        """The observer's ``Seen`` at tick ``k``; records its track on each pedestrian."""
        truth = Truth(k * dt, tuple(self.robot[:3]), self.pos, self.vel, self.walls, self.odom)
        seen = self.observer.observe(truth)
        rot, off = world_to_odom(truth)
        track_pos = (seen.ped_pos - off) @ rot  # odom -> world: Rᵀ (p - o)
        self.match = idx = match_tracks(track_pos, self.pos)
        ok = idx >= 0
        self.track[k, 0, ok] = track_pos[idx[ok]]
        self.track[k, 1, ok] = seen.ped_vel[idx[ok]] @ rot
        self.track_age[k] = k * dt - seen.stamp
        self.odom_rec[k] = self.odom
        return seen

    def record_and_step(self, k: int, b: int, out, dt: float, model: PedModel) -> bool:
        """Record tick ``k`` (row ``b`` of the batch output); advance; False once done."""
        x, y, theta, v, omega = self.robot
        v_cmd, omega_cmd = float(out.v_cmd[b]), float(out.omega_cmd[b])
        self.rec[k] = (x, y, theta, v, omega, v_cmd, omega_cmd, out.s[b])
        self.vec[k, 0] = out.f_des[b]
        self.vec[k, 1] = out.force[b]
        self.vec[k, 2] = out.v_des[b]
        self.ped_pos[k] = self.pos
        self.ped_vel[k] = self.vel
        if self.observer is None:
            self.f_bnd_wall[k] = out.f_bnd[b]
            self.f_soc_ped[k] = out.f_soc[b]
            self.pttc[k] = out.pttc[b]
            gx, gy = self.goal
            in_goal = math.hypot(x - gx, y - gy) <= self.scenario.goal_radius
        else:
            self._record_seen(k, b, out)
            gx, gy = self.goal
            in_goal = math.hypot(self.odom[0] - gx, self.odom[1] - gy) <= self.scenario.goal_radius
        self.length = k + 1
        if in_goal:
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
        base = self.sim.base
        self.cmd = (v_cmd, omega_cmd)
        if base is None:
            v, omega = v_cmd, omega_cmd
        else:
            v, omega = base.step(v, omega, v_cmd, omega_cmd, dt)
        x, y, theta = step_pose(x, y, theta, v, omega, dt)
        if base is None:
            self.odom = (x, y, theta)
        else:
            self.odom, self.odom_vel = odom_step(self.odom, v, omega, dt, base.odom)
        self.robot = [x, y, theta, v, omega]
        return True

    def _record_seen(self, k: int, b: int, out) -> None:
        """Tick ``k``'s forces with an observer: per pedestrian those of its matched track."""
        idx = self.match
        ok = idx >= 0
        f_soc = out.f_soc[b]
        self.f_soc_sum[k] = f_soc.sum(axis=0)  # padding rows add exact zeros
        self.f_soc_ped[k] = 0.0
        self.f_soc_ped[k, ok] = f_soc[idx[ok]]
        self.pttc[k] = math.inf
        self.pttc[k, ok] = out.pttc[b][idx[ok]]
        f_bnd = out.f_bnd[b]
        if len(f_bnd) == len(self.walls):
            self.f_bnd_wall[k] = f_bnd
        elif len(self.walls):  # walls mapped, not the scenario's: only their sum is kept
            self.f_bnd_wall[k] = 0.0
            self.f_bnd_wall[k, 0] = f_bnd.sum(axis=0)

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
            s=rec[:, 7].copy(), f_des=vec[:, 0].copy(),
            f_soc=f_soc_ped.sum(axis=1) if self.observer is None else self.f_soc_sum[:T].copy(),
            f_bnd=self.f_bnd_wall[:T].sum(axis=1), force=vec[:, 1].copy(),
            v_des=vec[:, 2].copy(), ped_pos=ped_pos, ped_vel=self.ped_vel[:T].copy(),
            f_soc_ped=f_soc_ped, pttc=self.pttc[:T].copy(),
            collided=not math.isnan(collide_at), collision_time=collide_at,
            reached_goal=self.reached,
            min_distance=float(dist.min()) if dist.size else math.inf, metrics=None,
            **self._seen_series(T))

    def _seen_series(self, T: int) -> dict:
        if self.observer is None:
            return {}
        return {"sim": self.sim, "odom_pose": self.odom_rec[:T].copy(),
                "track_pos": self.track[:T, 0].copy(), "track_vel": self.track[:T, 1].copy(),
                "track_age": self.track_age[:T].copy()}


def _with_metrics(result: TrialResult, trial: _TrialState) -> TrialResult:
    if len(result) < 2:
        return result
    from nav_core.metrics import trial_metrics

    metrics = trial_metrics(result.t, result.robot_xy, result.robot_theta, result.robot_v,
                            result.ped_pos, result.ped_vel, start=trial.start, goal=trial.goal,
                            walls=trial.walls)
    return dataclasses.replace(result, metrics=metrics)
