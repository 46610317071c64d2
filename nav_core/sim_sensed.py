"""Trials under a sensing or base model, stepped trial by trial between navigator calls.

Why it exists: with an ``Observer`` (nav_core.sensing) each trial sees its own tracks and
walls, and with a ``BaseResponse`` its own lagging base and drifting odometry, so these
trials keep a Python state each (``_TrialState``) while the navigator still runs once per
tick for the batch (padded to the batch's largest track and wall counts). The exact
simulation, where nothing of the kind is per trial, runs as arrays in nav_core.lockstep.
"""

from __future__ import annotations

import math

import numpy as np

from nav_core.actuation import odom_step
from nav_core.dynamics import step_pose
from nav_core.navigators import step_batch
from nav_core.params import Params, Variant
from nav_core.ped_model import PedModel
from nav_core.pedestrian import step_arrays
from nav_core.sensing import IdealObserver, Sensing, SimModel, Truth, match_tracks, world_to_odom
from nav_core.trial import TrialResult, TrialSetup

# Where the padding rows of a lockstep batch sit [m]: pedestrians and walls this far away
# exert exactly zero force (e^{-1e9/β} underflows), so a trial seeing fewer tracks or walls
# than its batch-mates navigates as it would alone.
_FAR = 1e9


def run_sensed(setups: list[TrialSetup], navigator, dt: float, model: PedModel,
               sim: SimModel, observers) -> list[_TrialState]:
    """Run the trials in lockstep (one ``step_batch`` per tick); their final states."""
    trials = [_TrialState(s, dt, sim, observers) for s in setups]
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
    return trials


def _walk(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt, rng, model, waiting):
    """Pedestrian step in which those flagged ``waiting`` (N,) stand still."""
    new_pos, new_vel = step_arrays(pos, vel, goals, traits, robot_pos, robot_vel, walls, dt,
                                   rng, model)
    if waiting is not None and waiting.any():
        new_pos = np.where(waiting[:, None], pos, new_pos)
        new_vel = np.where(waiting[:, None], 0.0, new_vel)
    return new_pos, new_vel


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

    def __init__(self, setup: TrialSetup, dt: float, sim: SimModel, observers=None) -> None:
        scenario = setup.scenario
        self.setup = setup
        self.noise_rng = setup.noise_rng
        self.scenario, self.seed = scenario, setup.seed
        self.walls, self.goal, self.ped_goal, self.traits = (setup.walls, setup.goal,
                                                             setup.ped_goal, setup.traits)
        self.start_time = setup.start_time
        self.n = n = setup.n
        self.n_max = n_max = setup.n_max
        self.rec = np.empty((n_max, 8))  # x, y, theta, v, omega, v_cmd, omega_cmd, s
        self.vec = np.empty((n_max, 3, 2))  # f_des, force, v_des
        self.f_bnd_wall = np.empty((n_max, len(self.walls), 2))
        self.ped_pos = np.empty((n_max, n, 2))
        self.ped_vel = np.empty((n_max, n, 2))
        self.f_soc_ped = np.empty((n_max, n, 2))
        self.pttc = np.empty((n_max, n))
        self.start, self.axis, self.axis_len = setup.start, setup.axis, setup.axis_len
        self.reached = False
        self.passed = np.zeros(n, bool)
        self.scanned = 0
        self.robot = [float(c) for c in scenario.robot_start] + [0.0, 0.0]
        self.pos, self.vel = setup.ped_start.copy(), np.zeros_like(setup.ped_start)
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
