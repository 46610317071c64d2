"""One navigator tick: forces (eq. 1, 6–13), the speed law (eq. 7–8) and the command.

``navigate`` is the whole control law of the paper for one robot at one instant;
``navigate_batch`` is the same law for B independent robots at once (a simulated
campaign steps many trials in lockstep). Callers own all state: pose and velocity
come in, the saturated command goes out.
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
    From ``navigate_batch`` every field has a leading batch axis (B, ...).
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
    one = lambda value: np.array([value], dtype=float)
    out = navigate_batch(one(state.x), one(state.y), one(state.theta), one(state.v),
                         one(state.omega), ped_pos[None], ped_vel[None], walls, goal[None],
                         params, variant, dt)
    return NavOutput(force=out.force[0], f_des=out.f_des[0], f_soc=out.f_soc[0],
                     f_bnd=out.f_bnd[0], s=float(out.s[0]), v_des=out.v_des[0],
                     pttc=out.pttc[0], f_m=float(out.f_m[0]), f_n=float(out.f_n[0]),
                     v_cmd=float(out.v_cmd[0]), omega_cmd=float(out.omega_cmd[0]))


def navigate_batch(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, params: Params,
                   variant: Variant, dt: float = 0.02) -> NavOutput:
    """``navigate`` for B robots sharing ``params`` and ``variant``; no input checks.

    ``x, y, theta, v, omega`` (B,); ``ped_pos``/``ped_vel`` (B, N, 2) each robot's
    pedestrians; ``walls`` (K, 2, 2) shared or (B, K, 2, 2); ``goal`` (B, 2).
    """
    cos, sin = np.cos(theta), np.sin(theta)
    # (B, 2) as views of (2, B): np.stack's dispatch costs more than a tick's arithmetic.
    heading = np.array((cos, sin)).T  # e_θ
    position = np.array((x, y)).T
    d = position[:, None, :] - ped_pos
    v_rel = ped_vel - (v[:, None] * heading)[:, None, :]

    f_soc = social_forces(variant, d, v_rel, params)  # (B, N, 2)
    f_bnd = boundary_forces(position, walls, params)  # (B, K, 2)
    s = np.sqrt((f_soc * f_soc).sum(axis=-1)).sum(axis=-1) \
        + np.sqrt((f_bnd * f_bnd).sum(axis=-1)).sum(axis=-1)

    to_goal = goal - position
    dist = np.sqrt((to_goal * to_goal).sum(axis=-1))
    e_des = np.divide(to_goal, dist[:, None], out=np.zeros_like(to_goal), where=dist[:, None] > 1e-9)
    v_des = (params.v_max * np.exp(-s / params.sigma))[:, None] * e_des
    f_des = params.mass * (v_des - v[:, None] * heading) / params.tau_d

    force = f_des + f_soc.sum(axis=1) + f_bnd.sum(axis=1)
    f_m = force[:, 0] * cos + force[:, 1] * sin
    f_n = force[:, 1] * cos - force[:, 0] * sin  # F · n_θ, n_θ = (−sin θ, cos θ)
    v_cmd, omega_cmd = step_velocity(v, omega, f_m, f_n, params, dt)
    return NavOutput(force=force, f_des=f_des, f_soc=f_soc, f_bnd=f_bnd, s=s, v_des=v_des,
                     pttc=pttc(d, v_rel), f_m=f_m, f_n=f_n, v_cmd=v_cmd, omega_cmd=omega_cmd)
