"""The exact simulation's lockstep batch, advanced as arrays over its trials.

Why it exists: ``run_trials`` used to advance each trial in Python between two navigator
calls (its pedestrians, its robot, its records), and at 50 Hz over ~1000 ticks a trial
that per-trial work cost more than the batched navigator. Here the batch's state lives
in arrays over its L running trials, and a tick is a fixed number of array operations
whatever L: one navigator call per lane (``run_lanes`` steps several navigators' trials
together), one pedestrian step (nav_core.pedestrian.step_lockstep), one robot step
(nav_core.dynamics.step_poses), writes into (T, B, ...) records. Only the
goal-zone check of a trial that is in the goal zone, and the drawing of each trial's
noise (``BLOCK`` ticks at a time from its own stream), stay per trial.

Each trial's numbers are bit for bit what the trial-by-trial loop gave
(tests/nav_core/test_lockstep.py): the operations are the same elementwise, each trial
still draws its noise from its own stream in the same order (a trial that finishes has
drawn up to ``BLOCK`` ticks ahead, which nothing reads: the stream is the trial's alone),
and the records are sliced out per trial before anything sums over them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from nav_core import jit, ped_kernel, robot_kernel
from nav_core.dynamics import step_poses
from nav_core.navigator import lane_constants, navigate_lanes
from nav_core.navigators import SocialForce, step_batch
from nav_core.params import Params, Variant
from nav_core.ped_model import PedModel
from nav_core.ped_traits import TraitArrays
from nav_core.pedestrian import step_lockstep
from nav_core.trial import TrialResult, TrialSetup

__all__ = ["BLOCK", "Lane", "run_lanes", "run_lockstep"]

BLOCK = 128  # ticks of noise drawn at once per trial (a few kB; one generator call)

_TRAITS = ("desired_speed", "relaxation_time", "reaction_range", "reaction_time", "clearance",
           "side")


@dataclass(frozen=True, eq=False)
class Lane:
    """Trials that share a navigator in a lockstep batch: their ``setups``, the
    ``navigator`` and the ``params`` and ``variant`` their results carry."""

    setups: Sequence[TrialSetup]
    navigator: object
    params: Params
    variant: Variant | str


def run_lockstep(setups: list[TrialSetup], navigator, params: Params, variant: Variant | str,
                 dt: float, model: PedModel) -> list[TrialResult]:
    """Simulate the trials (same pedestrian and wall counts) in lockstep; their results
    without metrics, in order."""
    (results,) = run_lanes([Lane(setups, navigator, params, variant)], dt, model)
    return results


def run_lanes(lanes: Sequence[Lane], dt: float, model: PedModel) -> list[list[TrialResult]]:
    """``run_lockstep`` for several navigators at once: every lane's trials (all with the
    same pedestrian and wall counts) step in one batch, each lane's navigator called once
    per tick on its own rows. Each lane's results, in order, are what ``run_lockstep``
    gives it alone, bit for bit: the navigator sees the same rows (a view of its
    contiguous block) and everything else is elementwise per trial.

    Why: at the batch sizes a sweep runs, a tick costs mostly its fixed number of array
    calls; one tick for four variants' trials pays the pedestrians', robots' and records'
    calls once instead of four times."""
    if len({(s.n, len(s.walls)) for lane in lanes for s in lane.setups}) > 1:
        raise ValueError("lanes: trials differ in pedestrian/wall counts")
    setups = [s for lane in lanes for s in lane.setups]
    counts = [len(lane.setups) for lane in lanes]
    # Each trial's lane; ``live`` stays sorted, so a lane's running trials stay one block.
    lane_of = np.repeat(np.arange(len(lanes)), counts)
    navigators = [lane.navigator for lane in lanes]
    paper = all(isinstance(nav, SocialForce) for nav in navigators)
    compiled = jit.enabled(len(setups))  # the robots' arcs (nav_core.robot_kernel)
    if not setups:
        return [[] for _ in lanes]
    b_all = len(setups)
    n = setups[0].n
    n_walls = len(setups[0].walls)
    t_max = max(s.n_max for s in setups)
    # Records, (T, B, ...) so that one tick's rows of the running trials are one write.
    rec = np.empty((t_max, b_all, 8))  # x, y, θ, v, ω, v_cmd, ω_cmd, s
    vec = np.empty((t_max, b_all, 3, 2))  # f_des, force, v_des
    f_bnd = np.empty((t_max, b_all, n_walls, 2))
    ped_pos = np.empty((t_max, b_all, n, 2))
    ped_vel = np.empty((t_max, b_all, n, 2))
    f_soc = np.empty((t_max, b_all, n, 2))
    pttc = np.empty((t_max, b_all, n))
    length = np.zeros(b_all, int)
    reached = np.zeros(b_all, bool)
    passed = np.zeros((b_all, n), bool)
    scanned = np.zeros(b_all, int)

    # The running trials' state, rows aligned with ``live``.
    live = np.arange(b_all)
    robot = np.array([[float(c) for c in s.scenario.robot_start] + [0.0, 0.0] for s in setups])
    pos = np.stack([s.ped_start for s in setups]).astype(float)
    vel = np.zeros_like(pos)
    goals = np.stack([s.ped_goal for s in setups])
    traits = TraitArrays(*(np.stack([getattr(s.traits, f) for s in setups]) for f in _TRAITS))
    walls = np.stack([s.walls for s in setups])
    goal = np.stack([s.goal for s in setups])
    radius = np.array([s.scenario.goal_radius for s in setups])
    last = np.array([s.n_max - 1 for s in setups])
    timed = any(s.start_time is not None for s in setups)
    start_time = np.stack([np.full(n, -math.inf) if s.start_time is None else s.start_time
                           for s in setups]) if timed else None
    noisy = model.noise > 0
    # The compiled pedestrian step (what step_lockstep runs for these shapes), its traits
    # stacked once rather than every tick.
    stacked = (ped_kernel.stacked_traits(traits)
               if compiled and n and ped_kernel.available(n, n_walls) else None)
    noise = np.empty((b_all, BLOCK, 2, n))
    k = 0
    spans = _spans(lane_of, live, len(lanes))
    constants = None  # navigate_lanes' blocks and constants for ``spans``, kept while it stands
    while live.size:
        x, y, theta, v, omega = robot.T
        if len(spans) == 1:
            g, _, _ = spans[0]
            out = step_batch(navigators[g], x, y, theta, v, omega, pos, vel, walls, goal, dt)
        elif paper:  # the paper's navigators: one pass of the law, the social force per lane
            if constants is None or constants[0] is not spans:
                blocks = [(lo, hi, navigators[g].params, navigators[g].variant)
                          for g, lo, hi in spans]
                constants = (spans, blocks, lane_constants(blocks))
            out = navigate_lanes(x, y, theta, v, omega, pos, vel, walls, goal, constants[1], dt,
                                 constants=constants[2])
        else:
            out = _joined([step_batch(navigators[g], x[lo:hi], y[lo:hi], theta[lo:hi], v[lo:hi],
                                      omega[lo:hi], pos[lo:hi], vel[lo:hi], walls[lo:hi],
                                      goal[lo:hi], dt) for g, lo, hi in spans])
        rows = rec[k]
        rows[live, :5] = robot
        rows[live, 5] = out.v_cmd
        rows[live, 6] = out.omega_cmd
        rows[live, 7] = out.s
        vec[k, live, 0] = out.f_des
        vec[k, live, 1] = out.force
        vec[k, live, 2] = out.v_des
        ped_pos[k, live] = pos
        ped_vel[k, live] = vel
        f_bnd[k, live] = out.f_bnd
        f_soc[k, live] = out.f_soc
        pttc[k, live] = out.pttc
        length[live] = k + 1
        done = k == last
        # In the goal zone: |goal − robot| ≤ radius with math.hypot (as py_hypot), asked only of
        # the rows whose squared distance comes near it (a superset; mostly none).
        gx, gy = x - goal[:, 0], y - goal[:, 1]
        for b in np.flatnonzero(gx * gx + gy * gy <= radius * radius * (1.0 + 1e-6)):
            i = live[b]
            if (math.hypot(gx[b], gy[b]) <= radius[b]
                    and _all_passed(setups[i], i, k, b, pos, rec, ped_pos, passed, scanned)):
                reached[i] = True
                done[b] = True
        v_cmd, omega_cmd = np.asarray(out.v_cmd, float), np.asarray(out.omega_cmd, float)
        if done.any():
            keep = ~done
            live = live[keep]
            if not live.size:
                break
            robot, pos, vel, goals, walls, goal = (robot[keep], pos[keep], vel[keep],
                                                   goals[keep], walls[keep], goal[keep])
            traits = TraitArrays(*(getattr(traits, f)[keep] for f in _TRAITS))
            stacked = None if stacked is None else stacked[:, keep]
            radius, last, noise = radius[keep], last[keep], noise[keep]
            v_cmd, omega_cmd = v_cmd[keep], omega_cmd[keep]
            start_time = None if start_time is None else start_time[keep]
            x, y, theta, v, omega = robot.T
            spans = _spans(lane_of, live, len(lanes))
        if noisy and k % BLOCK == 0:
            for b, i in enumerate(live):
                noise[b] = setups[i].noise_rng.normal(0.0, model.noise, size=(BLOCK, 2, n))
        waiting = None if start_time is None else k * dt < start_time
        if compiled:
            moved, seen = robot_kernel.advance(robot, v_cmd, omega_cmd, dt)
        if stacked is not None:  # the compiled pedestrian step, its traits kept stacked
            pos, vel = ped_kernel.step_stacked(pos, vel, goals, stacked, seen, walls, dt,
                                               noise[:, k % BLOCK] if noisy else None, model,
                                               waiting)
        else:
            robot_vel = (seen[:, 2:] if compiled
                         else np.column_stack([v * np.cos(theta), v * np.sin(theta)]))
            pos, vel = step_lockstep(pos, vel, goals, traits, robot[:, :2], robot_vel, walls, dt,
                                     noise[:, k % BLOCK] if noisy else None, model, waiting)
        if compiled:
            robot = moved
        else:
            x, y, theta = step_poses(x, y, theta, v_cmd, omega_cmd, dt)
            robot = np.column_stack([x, y, theta, v_cmd, omega_cmd])
        k += 1
    series = (rec, vec, f_bnd, ped_pos, ped_vel, f_soc, pttc)
    first = np.cumsum([0] + counts)
    return [[_result(s, i, int(length[i]), bool(reached[i]), series, lane.params, lane.variant,
                     dt, model) for i, s in enumerate(lane.setups, start=int(first[g]))]
            for g, lane in enumerate(lanes)]


def _spans(lane_of: np.ndarray, live: np.ndarray, n_lanes: int) -> list[tuple[int, int, int]]:
    """(lane, lo, hi): each lane's block of rows among the running trials ``live``."""
    cuts = np.searchsorted(lane_of[live], np.arange(n_lanes + 1)).tolist()
    return [(g, lo, hi) for g, (lo, hi) in enumerate(zip(cuts[:-1], cuts[1:])) if hi > lo]


_JOINED = ("v_cmd", "omega_cmd", "s", "f_des", "force", "v_des", "f_bnd", "f_soc", "pttc")


def _joined(outs) -> SimpleNamespace:
    """The lanes' navigator outputs as one, rows in lane order (the fields the tick reads)."""
    return SimpleNamespace(**{f: np.concatenate([np.asarray(getattr(o, f), float) for o in outs])
                              for f in _JOINED})


def _all_passed(setup: TrialSetup, i: int, k: int, b: int, pos, rec, ped_pos, passed,
                scanned) -> bool:
    """Trial ``i`` (row ``b``) is in the goal zone at tick ``k``: is every pedestrian passed?

    Passing is only asked in the goal zone, from the history not yet scanned: level with
    or behind the robot along the axis at some sample, or beyond the goal."""
    s = scanned[i]
    along = (ped_pos[s:k + 1, i] - rec[s:k + 1, i, None, :2]) @ setup.axis
    passed[i] |= (along <= 0.0).any(axis=0)
    scanned[i] = k + 1
    return bool(np.all(passed[i] | ((pos[b] - setup.start) @ setup.axis >= setup.axis_len)))


def _result(setup: TrialSetup, i: int, T: int, reached: bool, series, params: Params,
            variant: Variant | str, dt: float, model: PedModel) -> TrialResult:
    rec_all, vec_all, f_bnd, ped_pos_all, ped_vel, f_soc, pttc = series
    # Contiguous copies first: the sums below then run over the same memory layout as a
    # trial recorded alone, hence in the same order.
    rec = np.ascontiguousarray(rec_all[:T, i])
    vec = np.ascontiguousarray(vec_all[:T, i])
    t = np.arange(T) * dt
    ped_pos = ped_pos_all[:T, i].copy()
    f_soc_ped = f_soc[:T, i].copy()
    dist = np.hypot(ped_pos[..., 0] - rec[:, :1], ped_pos[..., 1] - rec[:, 1:2])  # (T, N)
    hit = np.flatnonzero(dist.min(axis=1) < model.radius + model.robot_radius)
    collide_at = float(t[hit[0]]) if len(hit) else math.nan
    return TrialResult(
        scenario=setup.scenario.name, variant=variant, seed=setup.seed, dt=float(dt),
        params=params, walls=setup.walls, goal=setup.goal, t=t, robot_x=rec[:, 0].copy(),
        robot_y=rec[:, 1].copy(), robot_theta=rec[:, 2].copy(), robot_v=rec[:, 3].copy(),
        robot_omega=rec[:, 4].copy(), v_cmd=rec[:, 5].copy(), omega_cmd=rec[:, 6].copy(),
        s=rec[:, 7].copy(), f_des=vec[:, 0].copy(), f_soc=f_soc_ped.sum(axis=1),
        f_bnd=np.ascontiguousarray(f_bnd[:T, i]).sum(axis=1), force=vec[:, 1].copy(),
        v_des=vec[:, 2].copy(), ped_pos=ped_pos, ped_vel=ped_vel[:T, i].copy(),
        f_soc_ped=f_soc_ped, pttc=pttc[:T, i].copy(),
        collided=not math.isnan(collide_at), collision_time=collide_at, reached_goal=reached,
        min_distance=float(dist.min()) if dist.size else math.inf, metrics=None)
