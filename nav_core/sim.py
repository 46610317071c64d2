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

from nav_core import jit
from nav_core.dynamics import step_pose
from nav_core.lockstep import Lane, run_lanes
from nav_core.navigators import Navigator, SocialForce, navigator_for, navigator_name
from nav_core.params import Params, Variant
from nav_core.pedestrian import (
    DEFAULT_MODEL,
    PedModel,
    TraitArrays,
    draw_traits,
    merge_traits,
    stack_traits,
)
from nav_core.scenarios import Scenario, make_scenario
from nav_core.sensing import EXACT, Sensing, SimModel
from nav_core.sim_sensed import _FAR, _walk, run_sensed
from nav_core.state import RobotState
from nav_core.trial import TrialResult, TrialSetup, TrialSpec

__all__ = ["TrialResult", "TrialSetup", "TrialSpec", "World", "centre_distances", "make_world",
           "observe", "run_trial", "run_trial_groups", "run_trials", "scenario_traits", "setup_trial", "trial_streams",
           "world_step", "_FAR"]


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
    (results,) = run_trial_groups([(specs, variant, params)], dt, model, metrics, sim=sim,
                                  observers=observers)
    return results


def run_trial_groups(groups, dt: float = 0.02, model: PedModel = DEFAULT_MODEL,
                     metrics: bool = True, *, sim: SimModel = EXACT,
                     observers=None) -> list[list[TrialResult]]:
    """``run_trials`` for several navigators at once: ``groups`` a sequence of ``(specs,
    variant, params)`` (arguments as ``run_trials``'), each group's results in order, each
    what ``run_trials`` gives that group alone.

    With the exact default ``sim`` the groups whose scenarios have the same pedestrian and
    wall counts step in one lockstep batch (nav_core.lockstep.run_lanes: each navigator
    once per tick on its rows, the rest of the tick once for all), which costs less per
    trial than one batch per group when the groups are small.
    """
    if not isinstance(sim, SimModel):
        raise ValueError(f"sim: expected a SimModel, got {type(sim).__name__}")
    if sim.sensing is Sensing.PERCEPTION and observers is None:
        raise ValueError("observers: sensing 'perception' needs an observer factory "
                         "(robot_link.sim_sensing.PerceptionObservers)")
    if not (isinstance(dt, (int, float)) and 0 < dt <= 0.5):
        raise ValueError(f"dt: must lie in (0, 0.5] s, got {dt!r}")
    lanes = []
    for specs, variant, params in groups:
        if params is not None and not isinstance(params, Params):
            raise ValueError(f"params: expected a Params, got {type(params).__name__}")
        navigator = navigator_for(variant, params)
        if isinstance(navigator, SocialForce):
            variant, params = navigator.variant, navigator.params
        else:
            variant, params = navigator_name(navigator), params or Params()
        specs = [s if isinstance(s, TrialSpec) else TrialSpec(*s) for s in specs]
        if not specs:
            raise ValueError("specs: at least one trial is required")
        setups = [setup_trial(spec, dt, model) for spec in specs]
        shapes = {(s.n, len(s.walls)) for s in setups}
        if len(shapes) > 1:
            raise ValueError(f"specs: scenarios differ in pedestrian/wall counts {sorted(shapes)}")
        lanes.append(Lane(setups, navigator, params, variant))
    if sim.exact:
        out: list = [None] * len(lanes)
        by_shape: dict[tuple[int, int], list[int]] = {}
        for g, lane in enumerate(lanes):
            by_shape.setdefault((lane.setups[0].n, len(lane.setups[0].walls)), []).append(g)
        for members in by_shape.values():
            for g, results in zip(members, run_lanes([lanes[g] for g in members], dt, model)):
                out[g] = results
    else:
        out = [[t.result(lane.params, lane.variant, dt, model)
                for t in run_sensed(lane.setups, lane.navigator, dt, model, sim, observers)]
               for lane in lanes]
    if metrics:
        compiled = jit.enabled(sum(len(lane.setups) for lane in lanes))
        out = [[_with_metrics(r, s, compiled) for r, s in zip(results, lane.setups)]
               for results, lane in zip(out, lanes)]
    return out


def setup_trial(spec: TrialSpec, dt: float, model: PedModel = DEFAULT_MODEL) -> TrialSetup:
    """``spec`` at t = 0: its scenario (built from the seed's scenario stream if named), its
    traits (drawn from the traits stream if not given) and its noise stream."""
    trait_rng, noise_rng, scen_rng = trial_streams(spec.seed)
    scenario = spec.scenario
    if isinstance(scenario, str):
        scenario = make_scenario(scenario, scen_rng)
    world = make_world(scenario, spec.traits, trait_rng, model)
    start = scenario.robot_start[:2]
    axis = world.goal - start
    axis_len = float(np.hypot(*axis))
    return TrialSetup(scenario=scenario, seed=int(spec.seed), traits=world.traits,
                      ped_start=world.ped_pos, ped_goal=world.ped_goal,
                      start_time=world.ped_start_time, walls=world.walls, goal=world.goal,
                      noise_rng=noise_rng, n_max=int(math.ceil(scenario.duration / dt)) + 1,
                      start=start, axis=axis / axis_len if axis_len > 0 else np.array([1.0, 0.0]),
                      axis_len=axis_len)


def _with_metrics(result: TrialResult, trial: TrialSetup, compiled: bool = False) -> TrialResult:
    if len(result) < 2:
        return result
    from nav_core.metrics import trial_metrics

    metrics = trial_metrics(result.t, result.robot_xy, result.robot_theta, result.robot_v,
                            result.ped_pos, result.ped_vel, start=trial.start, goal=trial.goal,
                            walls=trial.walls, compiled=compiled)
    return dataclasses.replace(result, metrics=metrics)
