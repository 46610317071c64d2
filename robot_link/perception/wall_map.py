"""A persistent world-frame map of wall segments, merged from each scan's RANSAC fit.

Why: the Mid-360 sits low (0.45 m) and looks up at most 52°, so the wall band above heads
(~1.9 m to the ceiling) leaves its view within ~1.1 m of a wall: a single scan then sees
the wall only ahead of and behind the robot, and the part beside it - where the wall force
matters - is lost. Walls do not move, so what was seen a moment ago is kept.

Merging: a new segment whose line is collinear with a mapped wall as that wall's newest
scan saw it (directions within ``max_angle``, its midpoint within ``max_offset`` of that
line) and whose extent overlaps the wall's or leaves a gap of at most ``max_gap`` along it
joins the wall as one more piece. A segment matching several walls bridges them into one;
one matching none starts a wall. Collinear walls farther apart than ``max_gap`` (a
doorway) stay two, as in the fit itself. Each wall is refitted from its pieces seen within
``memory`` [s] of its newest one: the line of weight-averaged direction (weights =
supporting points, each piece capped at ``max_weight``) at the weighted mean distance of
the pieces' lines from the sensor's position (``origin``), spanning all those pieces.

Odometry drift: the map lives in odom, and a skid-steer's wheel odometry drifts (heading
1-3°/s while turning, less driving straight; a few % of the distance). Each scan is placed
with the odometry of its own instant, so relative to the robot's pose now a piece of age a
is off by the odometry's error over a: rotated by ω_e·a about the robot (which leaves a
line's distance from the robot as it is) and shifted by up to s·v·a + v·ω_e·a²/2 (ω_e the
yaw-rate error, s the scale error). The map forgets pieces older than ``memory`` and
matches against each wall's newest line (one scan period of drift apart), so it follows
the drift: its error about the robot is that of one window (at 2°/s + 5 % yaw scale, 3 %
scale, 1 m/s, memory 1 s: <= 6.5 cm, measured ~2 cm; ~0.2 cm with exact odometry), not the
drift since first sight (tens of cm within seconds). A wall the newest scan saw through -
``see_through`` of its wall-band returns beyond it by more than ``max_offset`` on rays
crossing it - is dropped unless that scan refitted it: a stale copy left behind by drift,
or a stray fit. Limits: a wall not seen again keeps its last place in odom until
``lifetime`` [s] (the drift since then is not corrected - nothing would tell by how much);
its extent too keeps only what the window's pieces span, so the part beside the robot
stays known as long as the scan sees the wall somewhere on both sides of it (ahead and
behind; at its end, for ``memory`` only). A wall is dropped when a scan comes more than
``lifetime`` after it was last seen (``lifetime = 0`` keeps only the newest scan's walls,
i.e. no memory); the map's age is the caller's to judge, as for a single scan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .lidar import point_segment_distance


@dataclass(frozen=True)
class WallMapParams:
    """``max_angle`` [rad], ``max_offset`` [m], ``max_gap`` [m], ``max_weight`` [points]
    per piece, ``memory`` [s] (> 0, finite), ``lifetime`` [s] (may be inf: kept until
    reset), ``see_through`` [points] (0: never drop a wall seen through), see the module
    docstring;
    ``cluster_margin`` [m]: body-height points this close to a mapped wall never reach the
    person clustering (wall returns at body height are not people)."""

    max_angle: float = math.radians(3.0)
    max_offset: float = 0.1
    max_gap: float = 0.8
    max_weight: float = 2000.0
    memory: float = 1.0
    lifetime: float = 60.0
    see_through: int = 5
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
        if self.memory <= 0:
            raise ValueError("memory: must be > 0")
        if not isinstance(self.see_through, int):
            raise ValueError(f"see_through: expected an integer >= 0, got {self.see_through!r}")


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
    """Mapped walls in the world frame: ``segments`` (K, 2, 2) [m], ``weights`` (K,)
    (supporting points in the window), ``last_seen`` (K,) [s]; each wall is fitted to its
    pieces (the scan segments merged into it) seen within ``memory`` of its newest one."""

    def __init__(self, params: WallMapParams = WallMapParams()) -> None:
        self.params = params
        self.clear()

    def clear(self) -> None:
        self.segments = np.zeros((0, 2, 2))
        self.weights = np.zeros(0)
        self.last_seen = np.zeros(0)
        self._latest = np.zeros((0, 2, 2))  # each wall as its newest scan alone saw it
        self._pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per wall: (m,2,2), w, t

    def __len__(self) -> int:
        return len(self.segments)

    def merge(self, segments, weights, stamp: float, origin=None) -> None:
        """Fold one scan's world-frame segments (S, 2, 2) with weights (S,) (supporting
        points) seen at ``stamp`` [s] into the map, after dropping walls older than lifetime.
        ``origin`` (2,) [m]: where the sensor was; the walls this scan refits are averaged
        about it (see the module docstring), about their pieces' centroid when None."""
        new = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
        w_new = np.broadcast_to(np.asarray(weights, dtype=float), (len(new),))
        if not np.isfinite(new).all() or not np.isfinite(w_new).all() or (w_new <= 0).any():
            raise ValueError("segments: expected finite segments with positive weights")
        p = self.params
        if origin is not None:
            origin = np.asarray(origin, dtype=float).reshape(2)
            if not np.isfinite(origin).all():
                raise ValueError(f"origin: expected a finite (x, y), got {origin.tolist()}")
        # Expired walls go first: a stale wall must not be revived by what it would absorb.
        keep = stamp - self.last_seen <= p.lifetime
        self._keep(keep)
        for s, w in zip(new, w_new):  # a handful of segments per scan; each vectorized over the map
            match = self._match(s)
            bags = [b for b, m in zip(self._pieces, match) if m]
            bag = tuple(np.concatenate([b[k] for b in bags] + [piece])
                        for k, piece in enumerate((s[None], np.array([min(w, p.max_weight)]),
                                                   np.array([float(stamp)]))))
            # Forget pieces older than the window: odometry has drifted since they were seen.
            recent = bag[2] >= bag[2].max() - p.memory
            bag = tuple(a[recent] for a in bag)
            self._keep(~match)
            seg, weight = _fit(*bag[:2], origin)
            newest = bag[2] == bag[2].max()
            self._latest = np.concatenate([self._latest,
                                           _fit(bag[0][newest], bag[1][newest], origin)[0][None]])
            self.segments = np.concatenate([self.segments, seg[None]])
            self.weights = np.append(self.weights, weight)
            self.last_seen = np.append(self.last_seen, bag[2].max())
            self._pieces.append(bag)

    def clear_seen_through(self, origin, hits, stamp: float) -> int:
        """Drop the walls a scan from ``origin`` (2,) [m] at ``stamp`` [s] did not refit but
        sees through: at least ``see_through`` of its wall-band returns ``hits`` (L, 2)
        (world frame) lie beyond such a wall, by more than ``max_offset``, on rays that cross
        it. Returns how many were dropped."""
        p = self.params
        o = np.asarray(origin, dtype=float).reshape(2)
        q = np.asarray(hits, dtype=float).reshape(-1, 2)
        cand = np.flatnonzero(self.last_seen < stamp)
        if p.see_through < 1 or not len(cand) or len(q) < p.see_through:
            return 0
        a = self.segments[cand, 0]
        e = self.segments[cand, 1] - a  # (C, 2)
        d = q - o  # (L, 2) rays
        cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]  # noqa: E731
        denom = cross(d[:, None], e[None])  # (L, C)
        ao = a[None] - o  # (1, C, 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            along_ray = cross(ao, e[None]) / denom  # where the ray meets the wall's line
            along_wall = cross(ao, d[:, None]) / denom
        n = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
        beyond = np.abs(np.einsum("lcd,cd->lc", q[:, None] - a[None], n))  # hit's distance past it
        through = (np.abs(denom) > 1e-12) & (along_ray > 0) & (along_ray < 1) \
            & (along_wall >= 0) & (along_wall <= 1) & (beyond > p.max_offset)
        drop = np.zeros(len(self), dtype=bool)
        drop[cand] = through.sum(axis=0) >= p.see_through
        self._keep(~drop)
        return int(drop.sum())

    def _keep(self, keep: np.ndarray) -> None:
        self.segments, self.weights = self.segments[keep], self.weights[keep]
        self.last_seen, self._latest = self.last_seen[keep], self._latest[keep]
        self._pieces = [b for b, k in zip(self._pieces, keep) if k]

    def _match(self, s: np.ndarray) -> np.ndarray:
        """(K,) bool: mapped walls collinear with segment ``s`` (2, 2) (module docstring):
        direction and offset against each wall's newest line, gap against its extent."""
        p, seg, line = self.params, self.segments, self._latest
        if not len(seg):
            return np.zeros(0, dtype=bool)
        d_line, _ = _directions(line)
        d_s, _ = _directions(s[None])
        n_line = np.stack([-d_line[:, 1], d_line[:, 0]], axis=1)
        offset = np.abs(np.einsum("kd,kd->k", n_line, s.mean(axis=0) - line[:, 0]))
        d_map, len_map = _directions(seg)
        t = np.einsum("kd,jd->kj", d_map, s) - np.einsum("kd,kd->k", d_map, seg[:, 0])[:, None]
        gap = np.maximum.reduce([t.min(axis=1) - len_map, -t.max(axis=1), np.zeros(len(seg))])
        return (np.abs(d_line @ d_s[0]) >= math.cos(p.max_angle)) & (offset <= p.max_offset) \
            & (gap <= p.max_gap)


def _fit(pieces: np.ndarray, w: np.ndarray, origin=None) -> tuple[np.ndarray, float]:
    """One wall from its pieces (m, 2, 2) with weights (m,): the line of weight-averaged unit
    direction through the weighted mean of the pieces' midpoints - or, given ``origin``
    (2,), at the weighted mean of the pieces' own distances from it -, spanning all their
    endpoints' projections; and the total weight."""
    d, _ = _directions(pieces)
    ref = d[np.argmax(w)]
    d = d * np.where(d @ ref < 0, -1.0, 1.0)[:, None]  # one sense before averaging
    d_avg = (w[:, None] * d).sum(axis=0)
    d_avg /= np.linalg.norm(d_avg)
    n = np.array([-d_avg[1], d_avg[0]])
    mid = pieces.mean(axis=1)
    if origin is None:
        c = float(w @ (mid @ n)) / w.sum()
    else:  # each piece's signed distance from origin along its own normal (sense of n)
        n_i = np.stack([-d[:, 1], d[:, 0]], axis=1)
        c = float(n @ origin) + float(w @ np.einsum("kd,kd->k", n_i, mid - origin)) / w.sum()
    along = pieces.reshape(-1, 2) @ d_avg
    return np.stack([n * c + along.min() * d_avg, n * c + along.max() * d_avg]), float(w.sum())
