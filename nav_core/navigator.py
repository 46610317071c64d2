"""One navigator tick: forces (eq. 1, 6–13), the speed law (eq. 7–8) and the command.

``navigate`` is the whole control law of the paper for one instant; callers own
all state (the robot's pose and velocity come in, the saturated command goes out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nav_core.dynamics import step_velocity
from nav_core.forces import boundary_forces, pttc
from nav_core.params import Params, Variant
from nav_core.prediction import social_forces
from nav_core.state import RobotState, as_points, as_segments


@dataclass(frozen=True)
class NavOutput:
    """Everything one tick computed (world frame, SI units).

    ``force`` (2,) total F, eq. (1) [N]; ``f_des`` (2,) eq. (6) [N];
    ``f_soc`` (N, 2) per pedestrian [N] (the predictive average for PSFM/PTSFM);
    ``f_bnd`` (K, 2) per wall [N]; ``s`` the crowding sum S, eq. (8) [N];
    ``v_des`` (2,) eq. (7) [m/s]; ``pttc`` (N,) eq. (5) [s] (+inf if receding);
    ``f_m``, ``f_n`` F along/normal to the heading [N]; ``v_cmd`` [m/s] and
    ``omega_cmd`` [rad/s] the saturated command from eq. (4).
    """

    force: np.ndarray
    f_des: np.ndarray
    f_soc: np.ndarray
    f_bnd: np.ndarray
    s: float
    v_des: np.ndarray
    pttc: np.ndarray
    f_m: float
    f_n: float
    v_cmd: float
    omega_cmd: float


def navigate(state: RobotState, ped_pos, ped_vel, walls, goal, params: Params,
             variant: Variant, dt: float = 0.02) -> NavOutput:
    """Run the navigator once.

    ``state`` the robot (its ``v``/``omega`` are what eq. (4) integrates from:
    the last command, or the measured velocity); ``ped_pos``/``ped_vel`` (N, 2)
    pedestrians [m], [m/s]; ``walls`` (K, 2, 2) segments [m]; ``goal`` (2,) [m];
    ``dt`` the control period [s].
    """
    ped_pos = as_points(ped_pos, "ped_pos")
    ped_vel = as_points(ped_vel, "ped_vel")
    if ped_vel.shape != ped_pos.shape:
        raise ValueError(f"ped_vel: shape {ped_vel.shape} does not match ped_pos {ped_pos.shape}")
    walls = as_segments(walls)
    goal = np.asarray(goal, dtype=float)
    if goal.shape != (2,):
        raise ValueError(f"goal: expected shape (2,), got {goal.shape}")

    position = state.position
    heading = state.heading
    normal = np.array([-heading[1], heading[0]])
    d = position - ped_pos
    v_rel = ped_vel - state.velocity

    f_soc = social_forces(variant, d, v_rel, params)
    f_bnd = boundary_forces(position, walls, params)
    s = float(np.sqrt((f_soc ** 2).sum(axis=1)).sum() + np.sqrt((f_bnd ** 2).sum(axis=1)).sum())

    to_goal = goal - position
    dist = float(np.hypot(*to_goal))
    e_des = to_goal / dist if dist > 1e-9 else np.zeros(2)
    v_des = params.v_max * np.exp(-s / params.sigma) * e_des
    f_des = params.mass * (v_des - state.v * heading) / params.tau_d

    force = f_des + f_soc.sum(axis=0) + f_bnd.sum(axis=0)
    f_m = float(force @ heading)
    f_n = float(force @ normal)
    v_cmd, omega_cmd = step_velocity(state.v, state.omega, f_m, f_n, params, dt)
    return NavOutput(force=force, f_des=f_des, f_soc=f_soc, f_bnd=f_bnd, s=s, v_des=v_des,
                     pttc=pttc(d, v_rel), f_m=f_m, f_n=f_n, v_cmd=v_cmd, omega_cmd=omega_cmd)
