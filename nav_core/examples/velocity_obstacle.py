"""A constant-velocity velocity-obstacle baseline: the worked example of a navigator of your own.

Why it exists: to show, in one small file, what ``--navigator package.module:Name`` takes (the
``Navigator`` protocol of nav_core.navigators) with a planner that shares nothing with the
social-force model. It is the textbook velocity obstacle (Fiorini & Shiller 1998) with every
pedestrian assumed to keep its current velocity:

1. candidate velocities u: ``speeds`` × ``headings`` spread around the goal direction;
2. a candidate collides with pedestrian j when, at constant velocities, the robot comes
   closer than ``clearance`` [m] (centre to centre) within ``horizon`` [s]; the time of
   closest approach is t* = clip(d·w / |w|², 0, horizon), d = p_j − p_robot, w = u − u_j;
3. cost = |u − u_pref| (u_pref: ``v_max`` toward the goal, slowing inside ``slow_radius``)
   + ``penalty`` / (t* + 0.5 s) for a colliding candidate + ``penalty`` for one that would
   bring the robot within ``wall_clearance`` of a wall one second ahead;
4. the cheapest u becomes (v, ω) by pure pursuit: ω = ``k_heading`` · heading error, v = |u|
   cos(error) (never reversing), each within the base's rate limits.

No forces: the output's force fields are zeros (the views draw no arrows); its PTTC per
pedestrian is eq. (5)'s, for the views and the recordings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nav_core.forces import pttc
from nav_core.navigator import NavOutput
from nav_core.state import RobotState


@dataclass(frozen=True)
class VelocityObstacle:
    """Constant-velocity VO planner; SI units (see the module docstring)."""

    v_max: float = 1.5  # preferred speed [m/s]
    horizon: float = 4.0  # look-ahead [s]
    clearance: float = 1.0  # centre-to-centre distance to keep from a pedestrian [m]
    wall_clearance: float = 0.5  # robot centre to wall, one second ahead [m]
    slow_radius: float = 1.5  # the preferred speed falls linearly inside this goal distance [m]
    n_headings: int = 15
    spread_deg: float = 70.0  # candidates within ± this of the goal direction [deg]
    n_speeds: int = 6
    penalty: float = 20.0
    k_heading: float = 2.5  # [1/s]
    omega_max: float = 2.0  # [rad/s]
    accel_max: float = 1.5  # [m/s²]
    name: str = "VO"

    def step(self, state: RobotState, ped_pos, ped_vel, walls, goal, dt: float) -> NavOutput:
        out = self.step_batch(np.array([state.x]), np.array([state.y]), np.array([state.theta]),
                              np.array([state.v]), np.array([state.omega]), np.asarray(ped_pos)[None],
                              np.asarray(ped_vel)[None], walls, np.asarray(goal)[None], dt)
        return NavOutput(**{k: (getattr(out, k)[0].item() if np.ndim(getattr(out, k)) == 1
                                else getattr(out, k)[0]) for k in NavOutput.__dataclass_fields__})

    def step_batch(self, x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, dt: float) -> NavOutput:
        """B robots at once: ``x`` … ``omega`` (B,), ``ped_pos``/``ped_vel`` (B, N, 2),
        ``walls`` (K, 2, 2) or (B, K, 2, 2), ``goal`` (B, 2)."""
        x, y, theta, v = (np.asarray(a, float) for a in (x, y, theta, v))
        position = np.stack((x, y), axis=-1)  # (B, 2)
        to_goal = np.asarray(goal, float) - position
        dist_goal = np.hypot(to_goal[:, 0], to_goal[:, 1])
        goal_dir = np.arctan2(to_goal[:, 1], to_goal[:, 0])
        pref_speed = self.v_max * np.minimum(dist_goal / self.slow_radius, 1.0)
        u_pref = pref_speed[:, None] * np.stack((np.cos(goal_dir), np.sin(goal_dir)), axis=-1)

        # Candidates (B, C, 2): every heading offset at every speed, plus standing still.
        offsets = np.radians(np.linspace(-self.spread_deg, self.spread_deg, self.n_headings))
        speeds = np.linspace(self.v_max / self.n_speeds, self.v_max, self.n_speeds)
        angle = goal_dir[:, None, None] + offsets[None, :, None]  # (B, H, 1)
        u = np.stack((np.cos(angle) * speeds, np.sin(angle) * speeds), axis=-1).reshape(len(x), -1, 2)
        u = np.concatenate((np.zeros((len(x), 1, 2)), u), axis=1)
        cost = np.hypot(*(u - u_pref[:, None, :]).transpose(2, 0, 1))  # (B, C)

        ped_pos, ped_vel = np.asarray(ped_pos, float), np.asarray(ped_vel, float)
        if ped_pos.shape[1]:
            d = (ped_pos - position[:, None, :])[:, None, :, :]  # (B, 1, N, 2) robot -> pedestrian
            w = u[:, :, None, :] - ped_vel[:, None, :, :]  # (B, C, N, 2) robot relative to pedestrian
            ww = (w * w).sum(-1)
            t_star = np.clip((d * w).sum(-1) / np.maximum(ww, 1e-12), 0.0, self.horizon)
            miss = np.linalg.norm(d - w * t_star[..., None], axis=-1)
            hit = miss < self.clearance
            cost += (self.penalty * hit / (t_star + 0.5)).sum(-1)

        walls = np.asarray(walls, float)
        if walls.size:
            ahead = position[:, None, :] + u * 1.0  # (B, C, 2) one second ahead
            segs = walls if walls.ndim == 4 else np.broadcast_to(walls, (len(x),) + walls.shape)
            a, b = segs[:, None, :, 0, :], segs[:, None, :, 1, :]  # (B, 1, K, 2)
            ab = b - a
            s = np.clip(((ahead[:, :, None, :] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
            gap = np.linalg.norm(ahead[:, :, None, :] - (a + s[..., None] * ab), axis=-1).min(-1)
            cost += self.penalty * (gap < self.wall_clearance)

        best = u[np.arange(len(x)), np.argmin(cost, axis=1)]  # (B, 2)
        err = np.angle(np.exp(1j * (np.arctan2(best[:, 1], best[:, 0]) - theta)))
        speed = np.hypot(best[:, 0], best[:, 1])
        err = np.where(speed > 0, err, 0.0)
        v_target = speed * np.maximum(np.cos(err), 0.0)
        v_cmd = np.clip(v_target, v - self.accel_max * dt, v + self.accel_max * dt)
        omega_cmd = np.clip(self.k_heading * err, -self.omega_max, self.omega_max)

        heading = np.stack((np.cos(theta), np.sin(theta)), axis=-1)
        n, k = ped_pos.shape[1], walls.shape[-3] if walls.size else 0
        b_ = len(x)
        tc = pttc(position[:, None, :] - ped_pos, ped_vel - (v[:, None] * heading)[:, None, :])
        return NavOutput(force=np.zeros((b_, 2)), f_des=np.zeros((b_, 2)), f_soc=np.zeros((b_, n, 2)),
                         f_bnd=np.zeros((b_, k, 2)), s=np.zeros(b_), v_des=best, pttc=tc,
                         f_m=np.zeros(b_), f_n=np.zeros(b_), v_cmd=v_cmd, omega_cmd=omega_cmd)


def _check() -> None:  # pragma: no cover - a quick look: python -m nav_core.examples.velocity_obstacle
    from nav_core.sim import run_trial

    r = run_trial("facing", VelocityObstacle(), seed=0)
    print(f"{len(r)} ticks, reached goal {r.reached_goal}, collided {r.collided}, "
          f"D_min {r.metrics.D_min:.2f} m, T_p {r.metrics.T_p:.2f} s")


if __name__ == "__main__":  # pragma: no cover
    _check()
