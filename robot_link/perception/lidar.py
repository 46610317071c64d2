"""Livox Mid-360 point clouds -> wall segments (RANSAC lines) and blind-spot person clusters.

Points arrive in the lidar frame, which sits at the robot's centre of rotation (REP 103,
z up, z = 0 at the sensor). Heights below are measured from the floor:
``z_floor = z + lidar_height``.

Walls: only points between pedestrians' heads and the ceiling are used, so people, chairs
and the floor never become walls; projected to 2-D they trace the walls' footprints, which
an iterative RANSAC (fit a line, take its inliers away, repeat) turns into segments. Persons:
points at body height that no wall explains, grouped on an occupancy grid and kept when the
group has a person's footprint and height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class LidarParams:
    """Wall and cluster extraction constants (SI units; heights above the floor).

    ``lidar_height`` [m] sensor origin above the floor. Wall band: from ``wall_z_min``
    (above the tallest pedestrian) to ``ceiling_margin`` below the ceiling, whose height is
    ``ceiling_height`` or, when None, found as the dense horizontal layer of points above the
    band's bottom (``wall_z_max`` caps the band when none is found). RANSAC: ``voxel`` [m]
    2-D thinning so that near, dense returns do not outvote far walls; ``ransac_iters``
    hypotheses per line, ``inlier_dist`` [m], at most ``max_lines`` lines of at least
    ``min_inliers`` thinned points; a line's inliers split into segments at gaps wider than
    ``max_gap`` [m], segments shorter than ``min_length`` [m] dropped. Clusters: body band
    ``body_z_min``..``body_z_max`` within ``cluster_max_range`` [m]; points within
    ``wall_margin`` [m] of a wall (each segment extended by ``wall_extend`` [m] at both ends:
    the band above heads sees a wall less far than body height does) or inside
    ``robot_radius`` [m] (the robot's own body) ignored; occupancy grid of ``cell`` [m] with
    8-connectivity; a person has ``cluster_min_points`` points, a footprint extent in
    ``cluster_min_size``..``cluster_max_size`` [m] and its top above ``cluster_min_top``;
    ``body_radius`` [m] moves the centroid of the visible (near) surface back to the body
    axis.
    """

    lidar_height: float = 0.45
    max_range: float = 15.0
    wall_z_min: float = 1.9
    ceiling_margin: float = 0.15
    ceiling_height: float | None = None
    wall_z_max: float = 4.0
    voxel: float = 0.05
    ransac_iters: int = 256
    inlier_dist: float = 0.05
    min_inliers: int = 25
    max_lines: int = 8
    max_gap: float = 0.8
    min_length: float = 0.5
    body_z_min: float = 0.3
    body_z_max: float = 1.8
    wall_margin: float = 0.2
    wall_extend: float = 1.0
    cluster_max_range: float = 8.0
    robot_radius: float = 0.45
    cell: float = 0.1
    cluster_min_points: int = 6
    cluster_min_size: float = 0.08
    cluster_max_size: float = 1.0
    cluster_min_top: float = 1.1
    body_radius: float = 0.18

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "ceiling_height" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name}: expected a finite number >= 0, got {value!r}")
        for name in ("ransac_iters", "min_inliers", "max_lines", "cluster_min_points"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
        for name in ("voxel", "inlier_dist", "cell", "max_range"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be > 0")
        if self.min_inliers < 2:
            raise ValueError("min_inliers: must be >= 2")
        if not self.body_z_min < self.body_z_max:
            raise ValueError("body_z_max: must exceed body_z_min")
        if not self.wall_z_min < self.wall_z_max:
            raise ValueError("wall_z_max: must exceed wall_z_min")


@dataclass(frozen=True)
class WallFit:
    """Walls found in one scan, in the lidar (robot) frame.

    ``segments`` (K, 2, 2) [m] endpoints; ``normals`` (K, 2) unit normals pointing from the
    robot centre to the wall's line; ``offsets`` (K,) perpendicular distance [m] from the
    robot centre to each wall's line (n·p = offset on the line); ``distances`` (K,) distance
    [m] from the centre to the segment itself; ``inliers`` (K,) thinned points supporting it;
    ``ceiling`` the ceiling height used [m] above the floor (None if none was found).
    """

    segments: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    distances: np.ndarray
    inliers: np.ndarray
    ceiling: float | None


def as_points3(points) -> np.ndarray:
    """Coerce to float (M, 3), dropping non-finite rows (the driver's invalid returns)."""
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"points: expected shape (M, 3), got {p.shape}")
    p = p[:, :3]
    return p[np.isfinite(p).all(axis=1)]


def estimate_ceiling(z_floor, z_min: float, bin_size: float = 0.05) -> float | None:
    """Height [m] of the ceiling: the densest 5 cm layer above ``z_min``, if it stands out.

    Walls spread their points evenly over height; a ceiling piles them into one layer.
    A layer counts as the ceiling when it holds 3x the median occupied layer's count.
    """
    z = np.asarray(z_floor, dtype=float)
    z = z[z > z_min]
    if len(z) < 10:
        return None
    bins = np.floor((z - z_min) / bin_size).astype(int)
    counts = np.bincount(bins)
    peak = int(np.argmax(counts))
    occupied = counts[counts > 0]
    if counts[peak] < 3.0 * np.median(occupied) or counts[peak] < 10:
        return None
    # The lower edge of the densest layer, minus one layer to absorb range noise.
    return z_min + max(peak - 1, 0) * bin_size


def wall_band(points, params: LidarParams) -> tuple[np.ndarray, float | None]:
    """(L, 2) horizontal projection of the points in the wall band, and the ceiling used."""
    p = as_points3(points)
    zf = p[:, 2] + params.lidar_height
    rng = np.hypot(p[:, 0], p[:, 1])
    p, zf = p[rng <= params.max_range], zf[rng <= params.max_range]
    ceiling = params.ceiling_height
    if ceiling is None:
        ceiling = estimate_ceiling(zf, params.wall_z_min)
    top = params.wall_z_max if ceiling is None else min(ceiling - params.ceiling_margin,
                                                         params.wall_z_max)
    keep = (zf >= params.wall_z_min) & (zf <= top)
    return p[keep, :2], ceiling


def thin(xy, voxel: float) -> np.ndarray:
    """One point (the cell mean) per occupied ``voxel`` x ``voxel`` cell: (L', 2), in the
    cells' (x, y) lexicographic order."""
    if not len(xy):
        return xy.reshape(0, 2)
    cells = np.floor(xy / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    # One integer key per cell in the same lexicographic order: np.unique on (L,) keys is
    # several times faster than np.unique(axis=0) on rows.
    key = cells[:, 0] * (int(cells[:, 1].max()) + 1) + cells[:, 1]
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inv, weights=xy[:, k]) for k in range(2)], axis=1)
    return sums / counts[:, None]


def _tls_line(xy):
    """Total-least-squares line through (L, 2) points: unit normal n and offset c (n·p = c).

    The normal is the eigenvector of the points' 2x2 scatter matrix with the smaller
    eigenvalue, in closed form (an SVD of the (L, 2) residuals gives the same line at
    several times the cost, and this runs three times per wall per scan)."""
    centre = xy.mean(axis=0)
    r = xy - centre
    sxx, syy, sxy = float(r[:, 0] @ r[:, 0]), float(r[:, 1] @ r[:, 1]), float(r[:, 0] @ r[:, 1])
    # The line's direction angle φ maximizes the scatter along it: tan 2φ = 2 sxy / (sxx - syy).
    phi = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    n = np.array([-math.sin(phi), math.cos(phi)])
    return n, float(n @ centre)


def fit_walls(points, params: LidarParams = LidarParams(), rng=None) -> WallFit:
    """Wall segments from one scan (M, 3) in the lidar frame; ``rng`` a numpy Generator or
    seed (the result is deterministic for a given seed).

    Iterative RANSAC: the two-point line hypotheses of one round are scored at once, the
    best is refined by total least squares on its inliers (twice), its inliers are split at
    gaps into segments whose endpoints are the inliers' extreme projections on the line, and
    those inliers leave the pool before the next round.
    """
    rng = np.random.default_rng(rng)
    band, ceiling = wall_band(points, params)
    pool = thin(band, params.voxel)
    segs, normals, offsets, support = [], [], [], []
    for _ in range(params.max_lines):  # one round per wall, vectorized over hypotheses
        n_pool = len(pool)
        if n_pool < params.min_inliers:
            break
        i, j = rng.integers(n_pool, size=(2, params.ransac_iters))
        d = pool[j] - pool[i]
        length = np.hypot(d[:, 0], d[:, 1])
        good = length > 2 * params.voxel
        if not good.any():
            break
        nrm = np.stack([-d[good, 1], d[good, 0]], axis=1) / length[good, None]
        c = np.einsum("hk,hk->h", nrm, pool[i[good]])
        score = (np.abs(pool @ nrm.T - c) <= params.inlier_dist).sum(axis=0)
        best = int(np.argmax(score))
        if score[best] < params.min_inliers:
            break
        n, c0 = nrm[best], c[best]
        inl = np.abs(pool @ n - c0) <= params.inlier_dist
        for _ in range(2):
            n, c0 = _tls_line(pool[inl])
            inl = np.abs(pool @ n - c0) <= params.inlier_dist
        if inl.sum() < params.min_inliers:
            break
        if c0 < 0:
            n, c0 = -n, -c0
        direction = np.array([-n[1], n[0]])
        t = np.sort(pool[inl] @ direction)
        cuts = np.flatnonzero(np.diff(t) > params.max_gap)
        starts = np.concatenate([[0], cuts + 1])
        ends = np.concatenate([cuts, [len(t) - 1]])
        for a, b in zip(starts, ends):  # a handful of runs per line
            if t[b] - t[a] >= params.min_length and b - a + 1 >= max(2, params.min_inliers // 4):
                foot = n * c0
                segs.append([foot + t[a] * direction, foot + t[b] * direction])
                normals.append(n)
                offsets.append(c0)
                support.append(b - a + 1)
        pool = pool[~inl]
    segments = np.asarray(segs, dtype=float).reshape(-1, 2, 2)
    return WallFit(segments, np.asarray(normals, dtype=float).reshape(-1, 2),
                   np.asarray(offsets, dtype=float), point_segment_distance(np.zeros((1, 2)),
                                                                            segments)[0],
                   np.asarray(support, dtype=int), ceiling)


def point_segment_distance(points, segments) -> np.ndarray:
    """(L, K) Euclidean distance from each point (L, 2) to each segment (K, 2, 2)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    s = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    out = np.empty((len(p), len(s)))
    px, py = p[:, 0], p[:, 1]
    # One segment at a time on (L,) arrays: K is a handful of walls and L up to a scan's
    # points, where (L, K, 2) temporaries cost more than the loop (this runs every scan).
    for k, ((ax, ay), (bx, by)) in enumerate(s):
        abx, aby = bx - ax, by - ay
        denom = max(abx * abx + aby * aby, 1e-12)
        dx, dy = px - ax, py - ay
        u = np.clip((dx * abx + dy * aby) / denom, 0.0, 1.0)
        out[:, k] = np.hypot(dx - u * abx, dy - u * aby)
    return out


@dataclass(frozen=True)
class Clusters:
    """Person-like clusters in the lidar (robot) frame: ``centres`` (C, 2) [m] (body axis
    estimate), ``counts`` (C,) points, ``sizes`` (C,) footprint extent [m], ``tops`` (C,)
    highest point above the floor [m]."""

    centres: np.ndarray
    counts: np.ndarray
    sizes: np.ndarray
    tops: np.ndarray


def detect_clusters(points, walls=None, params: LidarParams = LidarParams()) -> Clusters:
    """Person clusters from one scan (M, 3): body-height points no wall (K, 2, 2) explains.

    Occupied cells of a ``cell``-sized grid are joined by 8-connectivity (a person's legs
    and torso project onto one blob; two people a shoulder apart stay two blobs only if a
    free cell separates them). The lidar sees a person's near side only: the mean of those
    points sits ~2r/π in front of the body axis (the centroid of a half circle of radius r),
    so each centre is pushed back by that much along its bearing.
    """
    p = as_points3(points)
    zf = p[:, 2] + params.lidar_height
    rng = np.hypot(p[:, 0], p[:, 1])
    keep = (zf >= params.body_z_min) & (zf <= params.body_z_max) \
        & (rng >= params.robot_radius) & (rng <= params.cluster_max_range)
    xy, zf = p[keep, :2], zf[keep]
    if walls is not None and len(xy):
        seg = np.asarray(walls, dtype=float).reshape(-1, 2, 2)
        if len(seg):
            ab = seg[:, 1] - seg[:, 0]
            ab = ab / np.maximum(np.linalg.norm(ab, axis=1, keepdims=True), 1e-12)
            seg = np.stack([seg[:, 0] - params.wall_extend * ab,
                            seg[:, 1] + params.wall_extend * ab], axis=1)
            free = (point_segment_distance(xy, seg) > params.wall_margin).all(axis=1)
            xy, zf = xy[free], zf[free]
    empty = Clusters(np.zeros((0, 2)), np.zeros(0, dtype=int), np.zeros(0), np.zeros(0))
    if not len(xy):
        return empty
    cells = np.floor(xy / params.cell).astype(np.int64)
    cells -= cells.min(axis=0)
    shape = tuple(cells.max(axis=0) + 1)
    grid = np.zeros(shape, dtype=bool)
    grid[cells[:, 0], cells[:, 1]] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
    lab = labels[cells[:, 0], cells[:, 1]] - 1
    counts = np.bincount(lab, minlength=n)
    centre = np.stack([np.bincount(lab, weights=xy[:, k], minlength=n) for k in range(2)],
                      axis=1) / np.maximum(counts, 1)[:, None]
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    np.minimum.at(lo, lab, xy)
    np.maximum.at(hi, lab, xy)
    top = np.full(n, -np.inf)
    np.maximum.at(top, lab, zf)
    size = (hi - lo).max(axis=1)
    ok = (counts >= params.cluster_min_points) & (size >= params.cluster_min_size) \
        & (size <= params.cluster_max_size) & (top >= params.cluster_min_top)
    if not ok.any():
        return empty
    c = centre[ok]
    bearing = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-9)
    c = c + (2.0 / math.pi) * params.body_radius * bearing
    return Clusters(c, counts[ok], size[ok], top[ok])
