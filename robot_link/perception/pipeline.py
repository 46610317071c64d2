"""Perception: camera and LiDAR frames in, tracked pedestrians and walls in the world out.

Every frame comes with the robot pose (x, y, θ) in the odom frame at the frame's sample
time (the link interpolates odometry to it); detections go to the world frame at once, so
the tracker's velocities are over ground whatever the robot does meanwhile.

Cameras are not synchronized: by default (``camera_sync = 0``) each camera frame updates
the tracker as it arrives. A person in the overlap then updates one track twice - the
sequential Kalman update is the variance-weighted fusion of the two duplicates - and the
association, which includes tentative tracks, keeps a person first seen by both cameras
from being born twice. With ``camera_sync > 0`` frames of different cameras whose stamps
lie within that window are fused first by ``merge_duplicates`` (confidence-weighted mean),
at the price of up to that much latency; use it for synchronized cameras.

The LiDAR gives walls (RANSAC, folded into a persistent world-frame ``WallMap``: the
sensor loses the band above heads within ~1.1 m of a wall, so the wall beside the robot
is known from earlier scans) and, where no camera looks, person clusters that feed the
same tracker; body-height points on a mapped wall never become clusters.

World frame = odom, so it drifts from the real world with the wheel odometry; what the
navigator needs is the geometry relative to the robot now. Every frame is placed with the
pose of its own instant, so it is right relative to the robot then. Mapped walls average
the scans of the last ``wall_map.memory`` (1 s) about the sensor's position and are
dropped when a newer scan sees through them, so relative to the robot now they are off by
the odometry's error over that window only (see wall_map; ~2 cm at 2°/s heading drift,
3 % scale error, 1 m/s); walls not seen again keep their odom place until
``wall_map.lifetime``. Tracks inherit the drift rate: a heading drifting at ω_e places a
person standing r away on an arc, i.e. moving at ω_e·r (0.17 m/s at 2°/s, 5 m), plus the
odometry's speed error s·v.
``reset()`` at each trial's arm starts afresh.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .cameras import (
    DEFAULT_CAMERAS,
    CameraParams,
    as_extrinsics,
    as_pose,
    covered,
    detections_in_robot,
    merge_duplicates,
    robot_to_world,
    rotation_2d,
)
from .lidar import Clusters, LidarParams, WallFit, as_points3, detect_clusters, fit_walls
from .tracking import Tracker, TrackerParams
from .wall_map import WallMap, WallMapParams, near_walls

NEVER = -math.inf  # stamp of a source that has not reported yet: its age is infinite


@dataclass(frozen=True)
class PerceptionParams:
    """Constants of the whole pipeline; ``lidar_std`` [m] position std of a LiDAR cluster;
    ``coverage_margin`` [rad] a camera covers only the inside of its FOV narrowed by this on
    each side (people at the image border are often missed), LiDAR clusters elsewhere feed
    the tracker; ``camera_sync`` [s] see the module docstring; ``wall_map`` the wall
    memory (``wall_map.lifetime = 0`` for walls from the newest scan only);
    ``wall_period`` [s] the walls are refitted from a scan at most this often (0: every
    scan), the scans between only feed person clusters, masked by the mapped walls."""

    camera: CameraParams = CameraParams()
    tracker: TrackerParams = TrackerParams()
    lidar: LidarParams = LidarParams()
    lidar_std: float = 0.12
    coverage_margin: float = math.radians(5.0)
    camera_sync: float = 0.0
    wall_map: WallMapParams = WallMapParams()
    wall_period: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lidar_std", "coverage_margin", "camera_sync", "wall_period"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if self.lidar_std <= 0:
            raise ValueError("lidar_std: must be > 0")
        if not isinstance(self.wall_map, WallMapParams):
            raise ValueError(f"wall_map: expected WallMapParams, got {type(self.wall_map).__name__}")
        if self.wall_period > self.wall_map.memory:
            # The map refits each wall from the pieces of the last ``memory``: a longer period
            # leaves one piece per wall, and a wall the robot passes by loses its side part.
            raise ValueError(f"wall_period: must not exceed wall_map.memory "
                             f"({self.wall_map.memory} s), got {self.wall_period!r}")


class Perception:
    """Stateful perception pipeline (implements ``robot_link.perception.api.Perception``).

    ``cameras``: ``CameraExtrinsics`` or any objects with ``name, yaw, x, y, z[, fov]``
    (robot.toml's ``[[cameras]]``). ``lidar_mount``: an object with ``x, y, z, yaw`` (robot.toml's
    ``[lidar]``) or None for a lidar at the centre of rotation; its ``z`` is taken as the
    sensor's height above the floor (base_link on the ground, as base_footprint) and
    overrides ``params.lidar.lidar_height``. ``seed`` seeds RANSAC.
    """

    def __init__(self, cameras=DEFAULT_CAMERAS, params: PerceptionParams = PerceptionParams(),
                 seed: int = 0, lidar_mount=None) -> None:
        cams = tuple(as_extrinsics(c) for c in cameras)
        names = [c.name for c in cams]
        if len(set(names)) != len(names) or not names:
            raise ValueError(f"cameras: expected distinct camera names, got {names}")
        if lidar_mount is not None:
            try:
                mount = tuple(float(getattr(lidar_mount, k)) for k in ("x", "y", "z", "yaw"))
            except AttributeError as exc:
                raise ValueError(f"lidar_mount: lacks {exc.name}") from None
            if not all(math.isfinite(v) for v in mount) or mount[2] < 0:
                raise ValueError(f"lidar_mount: expected finite x, y, z >= 0, yaw; got {mount}")
            params = dataclasses.replace(
                params, lidar=dataclasses.replace(params.lidar, lidar_height=mount[2]))
        else:
            mount = (0.0, 0.0, params.lidar.lidar_height, 0.0)
        self.cameras = cams
        self.params = params
        self._lidar_r = rotation_2d(mount[3])
        self._lidar_t = np.array(mount[:2])
        self._cam = {c.name: i for i, c in enumerate(self.cameras)}
        margin = params.coverage_margin
        self._coverage = tuple(
            dataclasses.replace(c, fov=max(c.fov - 2 * margin, 1e-3)) for c in self.cameras)
        self._rng = np.random.default_rng(seed)
        self.wall_map = WallMap(params.wall_map)
        self.reset()

    def reset(self) -> None:
        """Forget everything seen (tracks, pending camera frames, mapped walls): a new trial
        or a robot put down elsewhere (the odom frame may have moved)."""
        self.tracker = Tracker(self.params.tracker)
        self.wall_map.clear()
        self._walls_stamp = NEVER
        self._wall_fit_stamp = NEVER  # the newest scan the walls were refitted from
        self._pending: dict[str, tuple[float, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.last_wall_fit: WallFit | None = None  # lidar frame, for views and debugging
        self.last_clusters: Clusters | None = None  # lidar frame, all person-like clusters
        self.last_blind_clusters = np.zeros((0, 2))  # world frame, the ones fed to the tracker

    # -- inputs ---------------------------------------------------------------------

    def update_cameras(self, cam_name: str, positions, velocities, confidence, tracking_ok,
                       label_person, stamp: float, robot_pose) -> None:
        """One ZED frame: objects (M, 3) [m] / (M, 3) [m/s] in ``cam_name``'s frame,
        ``confidence`` (M,) [0-100], ``tracking_ok`` / ``label_person`` (M,) bool, sampled at
        ``stamp`` [s] while the robot was at ``robot_pose`` = (x, y, θ) in odom."""
        if cam_name not in self._cam:
            raise ValueError(f"cam_name: unknown camera {cam_name!r}; known: {sorted(self._cam)}")
        stamp = _stamp(stamp)
        pose = as_pose(robot_pose)
        if self.params.camera_sync <= 0 and np.size(positions) == 0:
            self.tracker.update(np.zeros((0, 2)), stamp)  # an empty frame still ages the tracks
            return
        ext = self.cameras[self._cam[cam_name]]
        det = detections_in_robot(ext, positions, velocities, confidence, tracking_ok,
                                  label_person, self.params.camera)
        xy, _ = robot_to_world(pose, det.pos[:, :2])
        if self.params.camera_sync <= 0:
            self.tracker.update(xy, stamp, det.std)
            return
        self._flush_due(stamp)
        if cam_name in self._pending:  # that camera's next frame: its previous cycle is over
            self._flush()
        self._pending[cam_name] = (stamp, xy, det.std, np.maximum(det.confidence, 1e-3))
        if len(self._pending) == len(self.cameras):
            self._flush()

    def update_lidar(self, points, stamp: float, robot_pose) -> None:
        """One scan (M, 3) [m] in the lidar frame (at the centre of rotation), sampled at
        ``stamp`` [s] with the robot at ``robot_pose`` = (x, y, θ): merges the scan's walls
        into the wall map, and feeds person clusters no camera covers to the tracker."""
        stamp = _stamp(stamp)
        pose = as_pose(robot_pose)
        self._flush_due(stamp)
        points = as_points3(points)
        # lidar -> robot (mount) -> world (pose), in one rotation and offset.
        r_w = rotation_2d(pose[2])
        r = r_w @ self._lidar_r
        t = r_w @ self._lidar_t + np.array(pose[:2])
        lp = self.params.lidar
        # Walls do not move: a scan within wall_period of the last refit only feeds clusters
        # (the fit and the map's merge are most of a scan's cost). 1e-6 s: a 10 Hz stamp
        # sequence hits the period exactly, not one scan late.
        if stamp - self._wall_fit_stamp >= self.params.wall_period - 1e-6 or stamp < self._wall_fit_stamp:
            fit = fit_walls(points, lp, self._rng)
            self.wall_map.merge(fit.segments @ r.T + t, fit.inliers, stamp, origin=t)
            self.wall_map.clear_seen_through(t, _band_rays(points, fit.ceiling, lp) @ r.T + t, stamp)
            self._wall_fit_stamp = stamp
            self.last_wall_fit = fit
            mapped = (self.wall_map.segments - t) @ r  # world -> lidar frame: Rᵀ (p - t)
            on_wall = near_walls(points[:, :2], mapped, self.params.wall_map.cluster_margin)
            clusters = detect_clusters(points[~on_wall], fit.segments, lp)
        else:
            # The mapped walls, extended and with detect_clusters' wider margin, cover what
            # near_walls would take away with the cluster margin.
            clusters = detect_clusters(points, (self.wall_map.segments - t) @ r, lp)
        # The scan is in: the walls as mapped are current to it (the watchdog's lidar age).
        self._walls_stamp = max(stamp, self._walls_stamp)
        self.last_clusters = clusters
        centres = clusters.centres @ self._lidar_r.T + self._lidar_t
        xy = centres[~covered(self._coverage, centres)] @ r_w.T + np.array(pose[:2])
        self.last_blind_clusters = xy
        self.tracker.update(xy, stamp, self.params.lidar_std)

    # -- outputs --------------------------------------------------------------------

    def pedestrians(self, now: float):
        """Tracked people at ``now`` [s]: ``(ids (N,) int, pos (N, 2) [m], vel (N, 2) [m/s],
        stamp)``, world frame, predicted to ``now``; ``stamp`` [s] is the sample time of the
        newest frame ingested (-inf before the first)."""
        now = _stamp(now, "now")
        self._flush_due(now)
        ids, pos, vel = self.tracker.tracks(now)
        return ids, pos, vel, (NEVER if self.tracker.stamp is None else self.tracker.stamp)

    def walls(self, now: float):
        """Mapped walls: ``((K, 2, 2) world [m], stamp [s])``, ``stamp`` the newest scan
        merged (-inf before the first). Walls do not move, so they are returned as mapped;
        the caller judges the age ``now - stamp``."""
        _stamp(now, "now")
        return self.wall_map.segments.copy(), self._walls_stamp

    # -- camera synchronization -------------------------------------------------------

    def _flush_due(self, t: float) -> None:
        if self._pending and t - min(v[0] for v in self._pending.values()) > \
                self.params.camera_sync:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        frames = list(self._pending.values())
        self._pending = {}
        stamps = np.array([f[0] for f in frames])
        xy = np.concatenate([f[1] for f in frames])
        std = np.concatenate([f[2] for f in frames])
        conf = np.concatenate([f[3] for f in frames])
        src = np.concatenate([np.full(len(f[1]), k) for k, f in enumerate(frames)])
        merged = merge_duplicates(xy, conf, src, self.params.camera.merge_gate)
        # Std of a weighted mean of independent errors: sqrt(Σ w² σ²) / Σ w.
        var = np.bincount(merged.index, weights=(conf * std) ** 2, minlength=len(merged.pos))
        std_m = np.sqrt(var) / np.maximum(merged.weight, 1e-12) if len(merged.pos) else std[:0]
        self.tracker.update(merged.pos, float(stamps.mean()), std_m)


def _band_rays(points: np.ndarray, ceiling, lp: LidarParams) -> np.ndarray:
    """The wall-band returns the fit used (lidar.wall_band, with the ceiling it found), one
    per ``voxel`` cell: (L, 2) in the lidar frame. Cheaper than wall_band + thin: the ceiling
    is known, and any return of a cell serves as a ray end."""
    zf = points[:, 2] + lp.lidar_height
    top = lp.wall_z_max if ceiling is None else min(ceiling - lp.ceiling_margin, lp.wall_z_max)
    xy = points[(zf >= lp.wall_z_min) & (zf <= top), :2]
    xy = xy[np.einsum("ld,ld->l", xy, xy) <= lp.max_range ** 2]
    cell = np.floor(xy / lp.voxel).astype(np.int64)
    _, first = np.unique((cell[:, 0] << 32) + (cell[:, 1] & 0xFFFFFFFF), return_index=True)
    return xy[first]


def _stamp(value, name: str = "stamp") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(float(value)):
        raise ValueError(f"{name}: expected a finite time [s], got {value!r}")
    return float(value)


def pipeline_for(config) -> Perception:
    """The pipeline a robot.toml config asks for (``robot_link.config.LinkConfig``: its
    ``[[cameras]]`` and the lidar's height ``[lidar] z``; the link applies the mount's x, y,
    yaw itself). One home for the live link, the bag replay and the bag recorder."""
    from .cameras import as_extrinsics

    params = PerceptionParams()
    params = dataclasses.replace(params, lidar=dataclasses.replace(params.lidar, lidar_height=config.lidar.z))
    return Perception(cameras=tuple(as_extrinsics(c) for c in config.cameras), params=params)
