"""A persistent world-frame map of wall segments, merged from each scan's RANSAC fit.

Why: the Mid-360 sits low (0.45 m) and looks up at most 52°, so the wall band above heads
(~1.9 m to the ceiling) leaves its view within ~1.1 m of a wall: a single scan then sees
the wall only ahead of and behind the robot, and the part beside it - where the wall force
matters - is lost. Walls do not move, so what was seen on the way in is kept.

Merging: a new segment whose line is collinear with a mapped one (directions within
``max_angle``, its midpoint within ``max_offset`` of the mapped line) and whose extent
overlaps it or leaves a gap of at most ``max_gap`` along it refines that wall: the line
becomes the weight-averaged one (weights = supporting points, capped at ``max_weight`` so
the map keeps following small odometry drift) and the extent the union of both. A segment
matching several mapped walls bridges them into one; a segment matching none is added.
Collinear walls farther apart than ``max_gap`` (a doorway) stay two, as in the fit itself.
A wall is dropped when a scan comes more than ``lifetime`` [s] after it was last seen
(``lifetime = 0`` keeps only the newest scan's walls, i.e. no memory); the map's age is
the caller's to judge, as for a single scan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .lidar import point_segment_distance


@dataclass(frozen=True)
class WallMapParams:
    """``max_angle`` [rad], ``max_offset`` [m], ``max_gap`` [m], ``max_weight`` [points],
    ``lifetime`` [s] (may be inf: kept until reset), see the module docstring;
    ``cluster_margin`` [m]: body-height points this close to a mapped wall never reach the
    person clustering (wall returns at body height are not people)."""

    max_angle: float = math.radians(3.0)
    max_offset: float = 0.1
    max_gap: float = 0.8
    max_weight: float = 2000.0
    lifetime: float = 60.0
    cluster_margin: float = 0.15

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or math.isnan(value) or value < 0 \
                    or (not math.isfinite(value) and f.name != "lifetime"):
                raise ValueError(f"{f.name}: expected a finite number >= 0, got {value!r}")
        if not self.max_angle < math.pi / 2:
            raise ValueError("max_angle: must be < π/2")
        if self.max_weight <= 0:
            raise ValueError("max_weight: must be > 0")


def _directions(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2) unit directions and (K,) lengths of segments (K, 2, 2)."""
    ab = segments[:, 1] - segments[:, 0]
    length = np.linalg.norm(ab, axis=1)
    return ab / np.maximum(length, 1e-12)[:, None], length


def near_walls(xy, segments, margin: float) -> np.ndarray:
    """(L,) bool: points (L, 2) within ``margin`` [m] of any segment (K, 2, 2)."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    s = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    if not len(s) or not len(p):
        return np.zeros(len(p), dtype=bool)
    return (point_segment_distance(p, s) <= margin).any(axis=1)


class WallMap:
    """Mapped walls in the world frame: ``segments`` (K, 2, 2) [m], ``weights`` (K,),
    ``last_seen`` (K,) [s]."""

    def __init__(self, params: WallMapParams = WallMapParams()) -> None:
        self.params = params
        self.clear()

    def clear(self) -> None:
        self.segments = np.zeros((0, 2, 2))
        self.weights = np.zeros(0)
        self.last_seen = np.zeros(0)

    def __len__(self) -> int:
        return len(self.segments)

    def merge(self, segments, weights, stamp: float) -> None:
        """Fold one scan's world-frame segments (S, 2, 2) with weights (S,) (supporting
        points) seen at ``stamp`` [s] into the map, after dropping walls older than lifetime."""
        new = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
        w_new = np.broadcast_to(np.asarray(weights, dtype=float), (len(new),))
        if not np.isfinite(new).all() or not np.isfinite(w_new).all() or (w_new <= 0).any():
            raise ValueError("segments: expected finite segments with positive weights")
        p = self.params
        # Expired walls go first: a stale wall must not be revived by what it would absorb.
        keep = stamp - self.last_seen <= p.lifetime
        self.segments, self.weights = self.segments[keep], self.weights[keep]
        self.last_seen = self.last_seen[keep]
        cos_max = math.cos(p.max_angle)
        for s, w in zip(new, w_new):  # a handful of segments per scan; each vectorized over the map
            seg, wts, seen = self.segments, self.weights, self.last_seen
            if len(seg):
                d_map, len_map = _directions(seg)
                d_s, _ = _directions(s[None])
                n_map = np.stack([-d_map[:, 1], d_map[:, 0]], axis=1)
                mid = s.mean(axis=0)
                offset = np.abs(np.einsum("kd,kd->k", n_map, mid - seg[:, 0]))
                t = np.einsum("kd,jd->kj", d_map, s) - np.einsum("kd,kd->k", d_map,
                                                                  seg[:, 0])[:, None]
                gap = np.maximum.reduce([t.min(axis=1) - len_map, -t.max(axis=1),
                                         np.zeros(len(seg))])
                match = (np.abs(d_map @ d_s[0]) >= cos_max) & (offset <= p.max_offset) \
                    & (gap <= p.max_gap)
            else:
                match = np.zeros(0, dtype=bool)
            if not match.any():
                self.segments = np.concatenate([seg, s[None]])
                self.weights = np.append(wts, min(w, p.max_weight))
                self.last_seen = np.append(seen, stamp)
                continue
            group = np.concatenate([seg[match], s[None]])
            gw = np.append(wts[match], w)
            d, _ = _directions(group)
            ref = d[np.argmax(gw)]
            d = d * np.where(d @ ref < 0, -1.0, 1.0)[:, None]  # one sense before averaging
            d_avg = (gw[:, None] * d).sum(axis=0)
            d_avg /= np.linalg.norm(d_avg)
            n = np.array([-d_avg[1], d_avg[0]])
            c = float(gw @ (group.mean(axis=1) @ n)) / gw.sum()
            along = (group.reshape(-1, 2) @ d_avg)
            merged = np.stack([n * c + along.min() * d_avg, n * c + along.max() * d_avg])
            self.segments = np.concatenate([seg[~match], merged[None]])
            self.weights = np.append(wts[~match], min(gw.sum(), p.max_weight))
            self.last_seen = np.append(seen[~match], max(stamp, seen[match].max()))
