"""Synthetic sensors with known ground truth, written independently of the code under test.

Transforms use explicit rotation matrices; the LiDAR is a ray caster against analytic
surfaces (floor, ceiling, two walls, vertical cylinders for people).
"""

from __future__ import annotations

import math

import numpy as np
import pytest


def rot(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


def world_to_camera(world_xy, pose, cam_yaw, cam_off):
    """World (N, 2) -> camera frame (N, 2): p_c = R(yaw)ᵀ (R(θ)ᵀ (p_w - t) - off)."""
    x, y, th = pose
    p_r = (rot(th).T @ (np.asarray(world_xy, float) - [x, y]).T).T
    return (rot(cam_yaw).T @ (p_r - np.asarray(cam_off, float)[:2]).T).T


def zed_frame(world_xy, world_vel, pose, cam_yaw, cam_off, rng, noise=0.03,
              fov=math.radians(114), max_range=10.0, height=0.5, robot_vel=(0.0, 0.0)):
    """What one ZED reports for people at world_xy: positions (M, 3) camera frame, velocities,
    confidence, tracking_ok, label_person; plus the row of world_xy each object is."""
    pc = world_to_camera(world_xy, pose, cam_yaw, cam_off)
    bearing = np.degrees(np.arctan2(pc[:, 1], pc[:, 0]))
    rng_h = np.hypot(pc[:, 0], pc[:, 1])
    seen = np.flatnonzero((np.abs(bearing) <= math.degrees(fov) / 2) & (rng_h <= max_range)
                          & (rng_h >= 0.3))
    m = len(seen)
    pos = np.zeros((m, 3))
    pos[:, :2] = pc[seen] + rng.normal(0, noise, (m, 2))
    pos[:, 2] = height
    vel = np.zeros((m, 3))
    r_tot = rot(pose[2] + cam_yaw)
    vel[:, :2] = (r_tot.T @ (np.asarray(world_vel, float)[seen] - robot_vel).T).T
    conf = rng.uniform(60, 95, m)
    return pos, vel, conf, np.ones(m, bool), np.ones(m, bool), seen


def ray_directions(n, rng, el_min=-7.0, el_max=52.0):
    """Mid-360-like directions: azimuth uniform over 360°, elevation in [-7°, 52°]."""
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.radians(rng.uniform(el_min, el_max, n))
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)


def corridor_scan(rng, n=20000, lidar_height=0.45, ceiling=2.8, half_width=1.6,
                  pose_in_corridor=(0.0, 0.0, 0.0), people=(), people_height=1.75,
                  people_radius=0.2, boxes=(), range_noise=0.02, outlier_frac=0.03):
    """Ray-cast one scan in a corridor y ∈ [-half_width, half_width] (corridor frame), the
    lidar at pose_in_corridor (x, y, yaw) and lidar_height above the floor. ``people``:
    corridor-frame (x, y) of vertical cylinders; ``boxes``: (x, y, radius, height) short
    cylinders. Returns points (M, 3) in the lidar frame."""
    px, py, yaw = pose_in_corridor
    d_l = ray_directions(n, rng)
    r = rot(yaw)
    d = d_l.copy()
    d[:, :2] = d_l[:, :2] @ r.T
    t = np.full(n, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for cand in ((-lidar_height) / d[:, 2], (ceiling - lidar_height) / d[:, 2],
                     (half_width - py) / d[:, 1], (-half_width - py) / d[:, 1]):
            t = np.minimum(t, np.where(cand > 0, cand, np.inf))
        cyl = [(cx, cy, people_radius, people_height) for cx, cy in people] + list(boxes)
        for cx, cy, rad, h in cyl:
            ox, oy = px - cx, py - cy
            a = d[:, 0] ** 2 + d[:, 1] ** 2
            b = 2 * (d[:, 0] * ox + d[:, 1] * oy)
            c = ox * ox + oy * oy - rad * rad
            disc = b * b - 4 * a * c
            tc = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
            z = tc * d[:, 2] + lidar_height
            t = np.minimum(t, np.where((disc > 0) & (tc > 0) & (z > 0) & (z < h), tc, np.inf))
    ok = t < 40
    pts = d_l[ok] * (t[ok] + rng.normal(0, range_noise, ok.sum()))[:, None]
    n_out = int(outlier_frac * len(pts))
    out = np.column_stack([rng.uniform(-10, 10, n_out), rng.uniform(-half_width, half_width, n_out),
                           rng.uniform(-lidar_height, ceiling - lidar_height, n_out)])
    return np.concatenate([pts, out])


@pytest.fixture
def synth():
    """The helpers above, as a namespace."""
    class S:
        pass
    s = S()
    for f in (rot, world_to_camera, zed_frame, corridor_scan, ray_directions):
        setattr(s, f.__name__, staticmethod(f))
    return s
