"""A simulated trial's records: what to run (``TrialSpec``), what it starts from
(``TrialSetup``) and what it gave (``TrialResult``).

Why it exists: the simulator has two loops over the same trials, the exact lockstep
batch (nav_core.lockstep) and the trial-by-trial loop of the sensing and base models
(nav_core.sim_sensed); both start from a ``TrialSetup`` and end in a ``TrialResult``, and
nav_core.sim, which drives them, re-exports all three.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nav_core.metrics import TrialMetrics
from nav_core.params import Params, Variant
from nav_core.ped_traits import TraitArrays
from nav_core.scenarios import Scenario
from nav_core.sensing import EXACT, SimModel

__all__ = ["TrialResult", "TrialSetup", "TrialSpec"]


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


@dataclass(frozen=True, eq=False)
class TrialSetup:
    """One trial at t = 0: its ``scenario`` as run and ``seed``; the pedestrians'
    ``traits``, goals ``ped_goal`` (N, 2) [m] and start times ``start_time`` (N,) [s] or
    None; the ``walls`` (K, 2, 2) and robot ``goal`` (2,) [m]; ``noise_rng`` the
    pedestrians' noise stream; ``n_max`` the ticks allowed by the time limit; the
    start→goal axis (``start`` (2,), unit ``axis`` (2,), ``axis_len`` [m]) along which
    passing is judged."""

    scenario: Scenario
    seed: int
    traits: TraitArrays
    ped_start: np.ndarray
    ped_goal: np.ndarray
    start_time: np.ndarray | None
    walls: np.ndarray
    goal: np.ndarray
    noise_rng: np.random.Generator
    n_max: int
    start: np.ndarray
    axis: np.ndarray
    axis_len: float

    @property
    def n(self) -> int:
        return self.scenario.n_peds
