"""One navigator tick: forces (eq. 1, 6–13), the speed law (eq. 7–8) and the command.

``navigate`` is the whole control law of the paper for one robot at one instant;
``navigate_batch`` is the same law for B independent robots at once (a simulated
campaign steps many trials in lockstep). Callers own all state: pose and velocity
come in, the saturated command goes out.

Both share ``_robot_law`` (eq. 6–8, 1, 4 from the summed forces), written once over
Python floats (one robot: math's functions cost a tenth of numpy's on one value, and
``navigate`` runs in the real-time control loop) or (B,) arrays (a batch). The two agree
to rounding, not to the bit: math's exp and numpy's may differ in the last place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from nav_core.dynamics import step_velocity
from nav_core.forces import boundary_forces, pttc
from nav_core.inputs import checked_batch, checked_pedestrians, checked_walls_goal, expand_rows
from nav_core.jit import enabled
from nav_core.params import Params, Variant
from nav_core.prediction import social_forces
from nav_core.state import RobotState

# Below this distance to the goal [m] the goal direction e_des of eq. (7) shrinks
# linearly to 0: it has no direction at the goal itself.
_AT_GOAL = 1e-9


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
             variant: Variant, dt: float = 0.02, *, ped_seen=None) -> NavOutput:
    """Run the navigator once.

    ``state`` the robot (its ``v``/``omega`` are what eq. (4) integrates from:
    the last command, or the measured velocity); ``ped_pos``/``ped_vel`` (N, 2)
    pedestrians [m], [m/s]; ``walls`` (K, 2, 2) segments [m]; ``goal`` (2,) [m];
    ``dt`` the control period [s]; ``ped_seen`` (N,) bools, False for a pedestrian not
    seen now (its row is ignored: the command is that of leaving it out; its ``f_soc``
    row is 0 and its ``pttc`` +inf). Any other non-finite input is a ValueError naming
    the argument and the row (nav_core.inputs).
    """
    ped_pos, ped_vel, seen = checked_pedestrians(ped_pos, ped_vel, ped_seen)
    walls, goal = checked_walls_goal(walls, goal)
    x, y, theta, v, omega = _finite_state(state)
    cos, sin = math.cos(theta), math.sin(theta)
    position = np.array((x, y))
    d = position - ped_pos
    v_rel = ped_vel - np.array((v * cos, v * sin))

    f_soc = social_forces(variant, d, v_rel, params)  # (N, 2)
    f_bnd = boundary_forces(position, walls, params)  # (K, 2)
    s, (fx, fy) = _crowding_and_sum(f_soc, f_bnd)
    gx, gy = goal.tolist()
    law = _robot_law(x, y, cos, sin, v, omega, float(fx), float(fy), float(s), gx, gy, params, dt, _FLOATS)
    return NavOutput(force=np.array(law.force), f_des=np.array(law.f_des),
                     f_soc=expand_rows(f_soc, seen, 0.0), f_bnd=f_bnd, s=float(s),
                     v_des=np.array(law.v_des), pttc=expand_rows(pttc(d, v_rel), seen, math.inf),
                     f_m=law.f_m, f_n=law.f_n, v_cmd=law.v_cmd, omega_cmd=law.omega_cmd)


def navigate_batch(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, params: Params,
                   variant: Variant, dt: float = 0.02, *, ped_seen=None) -> NavOutput:
    """``navigate`` for B robots sharing ``params`` and ``variant``.

    ``x, y, theta, v, omega`` (B,); ``ped_pos``/``ped_vel`` (B, N, 2) each robot's
    pedestrians; ``walls`` (K, 2, 2) shared or (B, K, 2, 2); ``goal`` (B, 2);
    ``ped_seen`` (B, N) bools as in ``navigate`` (the same command as leaving those
    rows out, to rounding). Shapes are not checked (the simulator's inner loop); a
    non-finite input is a ValueError naming it, e.g. ``ped_pos[3, 0]`` or ``x[3]``.
    """
    (x, y, theta, v, omega), ped_pos, ped_vel, walls, goal, seen = checked_batch(
        (x, y, theta, v, omega), ped_pos, ped_vel, walls, goal, ped_seen)
    jit = enabled(len(x))
    return _navigate_rows(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal,
                          lambda d, v_rel: social_forces(variant, d, v_rel, params, compiled=jit),
                          params, params, dt, seen)


def navigate_lanes(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, lanes, dt: float = 0.02,
                   *, constants: tuple | None = None) -> NavOutput:
    """``navigate_batch`` for B robots in blocks of their own parameters and variant:
    ``lanes`` a sequence of ``(lo, hi, params, variant)`` covering rows 0 … B in order.
    Each row's numbers are what ``navigate_batch`` gives it with its block's ``params`` and
    ``variant``, bit for bit: the social force runs per block, and the rest of the law
    reads each constant as a scalar where the blocks agree on it or as a per-row array
    (the same arithmetic elementwise). ``constants``: ``lane_constants(lanes)``, if the
    caller keeps it across ticks.

    Why: the lockstep simulator steps the four variants' trials together, and at tens of
    trials a tick pays per numpy call; this is one pass for all of them."""
    (x, y, theta, v, omega), ped_pos, ped_vel, walls, goal, _ = checked_batch(
        (x, y, theta, v, omega), ped_pos, ped_vel, walls, goal)
    law_constants, wall_constants = lane_constants(lanes) if constants is None else constants
    jit = enabled(len(x))

    def social(d, v_rel):
        if len(lanes) == 1:
            (_, _, params, variant), = lanes
            return social_forces(variant, d, v_rel, params, compiled=jit)
        f_soc = np.empty(d.shape)
        for lo, hi, params, variant in lanes:
            f_soc[lo:hi] = social_forces(variant, d[lo:hi], v_rel[lo:hi], params, compiled=jit)
        return f_soc

    return _navigate_rows(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, social,
                          law_constants, wall_constants, dt, None)


def lane_constants(lanes) -> tuple[SimpleNamespace, SimpleNamespace]:
    """The constants of eq. (4), (6)–(8) and of eq. (9) for ``navigate_lanes``' rows: each
    a scalar where the lanes agree, else (B,) (eq. 9's (B, 1), against (B, K) walls)."""
    sizes = [hi - lo for lo, hi, _, _ in lanes]

    def per_row(name: str, shape: tuple = ()):
        values = [getattr(p, name) for _, _, p, _ in lanes]
        if all(value == values[0] for value in values):
            return values[0]
        return np.repeat(np.array(values, float), sizes).reshape(-1, *shape)

    return (SimpleNamespace(**{f: per_row(f) for f in _LAW_FIELDS}),
            SimpleNamespace(alpha_b=per_row("alpha_b", (1,)), beta_b=per_row("beta_b", (1,))))


# The constants eq. (4) and (6)–(8) read (``_robot_law``, ``step_velocity``).
_LAW_FIELDS = ("mass", "inertia", "torque_arm", "tau_d", "sigma", "v_max", "accel_limit",
               "alpha_limit", "v_min", "v_limit", "omega_limit")


def _navigate_rows(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, social, law_constants,
                   wall_constants, dt: float, seen) -> NavOutput:
    """The batch law on checked arrays: ``social(d, v_rel)`` the (B, N, 2) social forces,
    ``law_constants`` the constants of eq. (4), (6)–(8) and ``wall_constants`` those of eq. (9)."""
    cos, sin = np.cos(theta), np.sin(theta)
    # (B, 2) as views of (2, B): np.stack's dispatch costs more than a tick's arithmetic.
    position = np.array((x, y)).T
    d = position[:, None, :] - ped_pos
    v_rel = ped_vel - np.array((v * cos, v * sin)).T[:, None, :]

    f_soc = social(d, v_rel)  # (B, N, 2)
    tc = pttc(d, v_rel)
    if seen is not None:  # the stand-ins give exactly 0 already; say so regardless
        f_soc = np.where(seen[..., None], f_soc, 0.0)
        tc = np.where(seen, tc, np.inf)
    f_bnd = boundary_forces(position, walls, wall_constants)  # (B, K, 2)
    s, total = _crowding_and_sum(f_soc, f_bnd)
    law = _robot_law(x, y, cos, sin, v, omega, total[:, 0], total[:, 1], s, goal[:, 0], goal[:, 1],
                     law_constants, dt, np)
    return NavOutput(force=_rows(law.force), f_des=_rows(law.f_des), f_soc=f_soc, f_bnd=f_bnd, s=s,
                     v_des=_rows(law.v_des), pttc=tc, f_m=law.f_m, f_n=law.f_n,
                     v_cmd=law.v_cmd, omega_cmd=law.omega_cmd)


def _rows(xy: tuple) -> np.ndarray:
    """(x, y) of (B,) arrays -> (B, 2)."""
    return np.array(xy).T


def _finite_state(state: RobotState) -> tuple[float, float, float, float, float]:
    """(x, y, θ, v, ω) as Python floats (float32 fields would otherwise carry into the
    results); ValueError naming a non-finite one."""
    values = (float(state.x), float(state.y), float(state.theta), float(state.v), float(state.omega))
    if not math.isfinite(sum(values)):
        for name, value in zip(("x", "y", "theta", "v", "omega"), values):
            if not math.isfinite(value):
                raise ValueError(f"state.{name}: not finite ({value})")
    return values


def _crowding_and_sum(f_soc: np.ndarray, f_bnd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """S = Σ|f_soc,j| + Σ|f_bnd,k| (eq. 8) [N] and Σ f_soc + Σ f_bnd (the eq. 1 terms) [N],
    over the second-last axis of (..., N, 2) and (..., K, 2)."""
    both = np.concatenate((f_soc, f_bnd), axis=-2)
    return np.sqrt((both * both).sum(axis=-1)).sum(axis=-1), both.sum(axis=-2)


# The law's elementary functions on Python floats (on arrays they are numpy's). ``max``
# passes a NaN on as np.maximum does only as its first argument, which is how it is called.
_FLOATS = SimpleNamespace(exp=math.exp, sqrt=math.sqrt, maximum=max)


@dataclass(frozen=True)
class _Law:
    """``_robot_law``'s result, each value a float or a (B,) array; vectors as (x, y) pairs."""

    v_des: tuple
    f_des: tuple
    force: tuple
    f_m: float | np.ndarray
    f_n: float | np.ndarray
    v_cmd: float | np.ndarray
    omega_cmd: float | np.ndarray


def _robot_law(x, y, cos, sin, v, omega, fx, fy, s, gx, gy, params: Params, dt: float, xp) -> _Law:
    """Eq. (6)–(8), (1) and (4) for robots at (x, y) [m] heading (cos θ, sin θ) at ``v`` [m/s],
    ``omega`` [rad/s], given the summed social and boundary force (fx, fy) [N], the
    crowding sum ``s`` [N] and the goal (gx, gy) [m]: floats with ``xp = _FLOATS``,
    (B,) arrays with ``xp = np``."""
    tx, ty = gx - x, gy - y
    # v_des = v_max e^{−S/σ} e_des (eq. 7–8), e_des the unit vector to the goal.
    k = params.v_max * xp.exp(-s / params.sigma) / xp.maximum(xp.sqrt(tx * tx + ty * ty), _AT_GOAL)
    vdx, vdy = k * tx, k * ty
    # f_des = m (v_des − v e_θ) / τ_d, eq. (6).
    fdx = params.mass * (vdx - v * cos) / params.tau_d
    fdy = params.mass * (vdy - v * sin) / params.tau_d
    force_x, force_y = fdx + fx, fdy + fy
    f_m = force_x * cos + force_y * sin
    f_n = force_y * cos - force_x * sin  # F · n_θ, n_θ = (−sin θ, cos θ)
    v_cmd, omega_cmd = step_velocity(v, omega, f_m, f_n, params, dt)
    return _Law(v_des=(vdx, vdy), f_des=(fdx, fdy), force=(force_x, force_y), f_m=f_m, f_n=f_n,
                v_cmd=v_cmd, omega_cmd=omega_cmd)
