"""The force field a navigator "feels" over a grid of robot positions (paper Fig. 2).

For every grid point g the field is what a robot standing at g, moving with the
robot's current velocity, would receive from the pedestrians and the walls:

    F(g) = Σ_j f_soc,j(d_j = g − p_j, v_j = u_j − v_robot) + Σ_k f_bnd,k(g)

with f_soc,j the variant's law — eq. (10)/(11), or the horizon average eq. (13)/(14)
for PSFM/PTSFM — and f_bnd,k eq. (9). The desired force is left out: it depends on
the goal, not on where the obstacles are. All G·N pairs go through one
``social_forces`` call and all G·K wall vectors through one ``boundary_forces`` call.

Display helpers (grid placement, arrow length scaling) live here too because they
only depend on the field's own numbers, not on any renderer.
"""

from __future__ import annotations

import math

import numpy as np

from nav_core.forces import boundary_forces
from nav_core.params import Params, Variant
from nav_core.prediction import social_forces
from nav_core.state import as_points, as_segments

SCALINGS = ("log", "normalized")


def force_field(grid_xy, robot_vel, ped_pos, ped_vel, walls, params: Params,
                variant: Variant) -> np.ndarray:
    """Social + boundary force [N] on a robot placed at each grid point.

    ``grid_xy`` (G, 2) [m]; ``robot_vel`` (2,) world-frame robot velocity [m/s];
    ``ped_pos`` (N, 2) [m] and ``ped_vel`` (N, 2) [m/s]; ``walls`` (K, 2, 2) [m].
    Returns (G, 2). N = 0 or K = 0 simply drop that term.
    """
    grid = as_points(grid_xy, "grid_xy")
    robot_vel = np.asarray(robot_vel, dtype=float)
    if robot_vel.shape != (2,):
        raise ValueError(f"robot_vel: expected shape (2,), got {robot_vel.shape}")
    ped_pos = as_points(ped_pos, "ped_pos")
    ped_vel = as_points(ped_vel, "ped_vel")
    if ped_pos.shape != ped_vel.shape:
        raise ValueError(f"ped_vel: shape {ped_vel.shape} does not match ped_pos {ped_pos.shape}")
    walls = as_segments(walls, "walls")
    variant = Variant(variant)

    total = np.zeros_like(grid)
    if ped_pos.shape[0]:
        d = grid[:, None, :] - ped_pos[None, :, :]  # (G, N, 2) pedestrian → grid point
        v_rel = np.broadcast_to(ped_vel - robot_vel, d.shape)  # same for every g
        total += social_forces(variant, d, v_rel, params).sum(axis=1)
    if walls.shape[0]:
        total += boundary_forces(grid, walls, params).sum(axis=1)  # (G, K, 2) → (G, 2)
    return total


def field_grid(walls, centre=(0.0, 0.0), *, spacing: float = 0.3, margin: float = 0.0,
               half_extent: float = 6.0, max_points: int = 800) -> np.ndarray:
    """Grid points for the field: the corridor near ``centre``.

    The region is the walls' bounding box shrunk by ``margin`` [m] (so no point sits
    on a wall), intersected with the square ``centre`` (2,) ± ``half_extent`` [m];
    without walls just that square. Points lie on the lattice of multiples of
    ``spacing`` [m], so moving ``centre`` does not make the arrows swim; the spacing
    doubles until at most ``max_points`` remain. Returns (G, 2), possibly empty.
    """
    if not spacing > 0:
        raise ValueError(f"spacing: must be > 0, got {spacing!r}")
    if not half_extent > 0:
        raise ValueError(f"half_extent: must be > 0, got {half_extent!r}")
    if max_points < 1:
        raise ValueError(f"max_points: must be >= 1, got {max_points!r}")
    walls = as_segments(walls, "walls")
    c = np.asarray(centre, dtype=float).reshape(2)
    lo, hi = c - half_extent, c + half_extent
    if walls.shape[0]:
        pts = walls.reshape(-1, 2)
        lo = np.maximum(lo, pts.min(axis=0) + margin)
        hi = np.minimum(hi, pts.max(axis=0) - margin)
    if np.any(hi < lo):
        return np.zeros((0, 2))
    while True:
        first = np.ceil(lo / spacing - 1e-9)
        last = np.floor(hi / spacing + 1e-9)
        n = (last - first + 1).astype(int)
        if n[0] * n[1] <= max_points:
            break
        spacing *= 2.0
    xs = spacing * np.arange(first[0], last[0] + 1)
    ys = spacing * np.arange(first[1], last[1] + 1)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def display_vectors(forces, *, max_len: float, mode: str = "log", ref: float = 1.0,
                    saturation: float = 1e4) -> np.ndarray:
    """Arrow vectors [m] for forces [N]: same directions, readable lengths.

    ``mode="log"``: length = max_len · log(1 + |f|/ref) / log(1 + saturation/ref),
    clipped at max_len — SFM's ~10² N and TSFM's up to ~10⁵ N both stay visible and
    comparable across frames. ``mode="normalized"``: length = max_len · |f| / max|f|
    over this batch (shape only; magnitudes between frames are not comparable).
    Non-finite forces are drawn as zero. ``forces`` (..., 2) → (..., 2).
    """
    if mode not in SCALINGS:
        raise ValueError(f"mode: must be one of {SCALINGS}, got {mode!r}")
    if not (ref > 0 and saturation > 0 and max_len > 0):
        raise ValueError("ref, saturation, max_len: must be > 0")
    f = np.asarray(forces, dtype=float)
    f = np.where(np.isfinite(f).all(axis=-1, keepdims=True), f, 0.0)
    mag = np.linalg.norm(f, axis=-1)
    if mode == "log":
        length = max_len * np.minimum(np.log1p(mag / ref) / math.log1p(saturation / ref), 1.0)
    else:
        top = mag.max() if mag.size else 0.0
        length = max_len * mag / top if top > 0 else np.zeros_like(mag)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(mag[..., None] > 0, f / mag[..., None], 0.0)
    return unit * length[..., None]

