"""ZED 2i person detections: camera frame -> robot frame -> world (odom) frame.

Frames follow REP 103: every frame is x forward, y left, z up. The ZED ROS 2 wrapper
publishes ``ObjectsStamped`` positions in ``<cam>_left_camera_frame``, which uses that
convention, so a camera's extrinsics reduce to a yaw about z plus an offset.

The robot carries two cameras yawed ±33° with a 114° horizontal field of view each; their
views overlap in front of the robot (|bearing| < 24°), where one person is reported twice.
``merge_duplicates`` fuses such pairs; the rear half-plane is a blind spot the LiDAR covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

# ZED SDK tracking_state values (sl::OBJECT_TRACKING_STATE): OFF, OK, SEARCHING, TERMINATE.
ZED_TRACKING_OK = 1


@dataclass(frozen=True)
class CameraExtrinsics:
    """Pose of one camera in the robot frame (base at the centre of rotation).

    ``yaw`` [rad] of the camera's optical (x) axis, counter-clockwise from the robot's x;
    ``x``, ``y``, ``z`` [m] the camera frame's origin in the robot frame; ``fov`` [rad]
    horizontal field of view; ``min_range`` / ``max_range`` [m] horizontal distance from
    the camera within which the body tracker's detections are trusted.
    """

    name: str
    yaw: float
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    fov: float = math.radians(114.0)
    min_range: float = 0.3
    # ZED 2i depth reaches 20 m; body tracking of a walking person degrades past ~10 m.
    max_range: float = 10.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        for field in ("yaw", "x", "y", "z", "fov", "min_range", "max_range"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"{field}: expected a finite number, got {value!r}")
            object.__setattr__(self, field, float(value))
        if not 0.0 < self.fov < 2.0 * math.pi:
            raise ValueError(f"fov: must lie in (0, 2π), got {self.fov!r}")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(
                f"max_range: must exceed min_range >= 0, "
                f"got {self.min_range!r}..{self.max_range!r}")

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation camera -> robot (a yaw about z)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def offset(self) -> np.ndarray:
        """(3,) camera origin in the robot frame [m]."""
        return np.array([self.x, self.y, self.z])


#: The paper's rig: two ZED 2i yawed ±33° on the Scout Mini (offsets as robot.toml's defaults).
DEFAULT_CAMERAS = (
    CameraExtrinsics("zed_left", math.radians(33.0), x=0.20, y=0.06, z=0.80),
    CameraExtrinsics("zed_right", math.radians(-33.0), x=0.20, y=-0.06, z=0.80),
)


def as_extrinsics(camera) -> CameraExtrinsics:
    """A ``CameraExtrinsics`` from any object with ``name, yaw, x, y, z`` (and optionally
    ``fov``, ``min_range``, ``max_range``) attributes, e.g. ``robot_link.config``' config."""
    if isinstance(camera, CameraExtrinsics):
        return camera
    try:
        extra = {k: getattr(camera, k) for k in ("fov", "min_range", "max_range")
                 if hasattr(camera, k)}
        return CameraExtrinsics(camera.name, camera.yaw, x=camera.x, y=camera.y, z=camera.z,
                                **extra)
    except AttributeError as exc:
        raise ValueError(f"cameras: {camera!r} lacks {exc.name or 'an extrinsic'}") from None


@dataclass(frozen=True)
class CameraParams:
    """Detection filtering and fusion constants.

    ``min_confidence`` on the ZED scale [0, 100]; ``merge_gate`` [m] the largest distance at
    which two cameras' detections are taken for one person (calibration error plus the
    shoulder-to-centroid spread between two viewpoints stays well below it, while two people
    walking side by side are ~0.6 m apart); ``meas_std0`` [m] + ``meas_std_per_m`` x range
    the standard deviation of a detection's position (stereo depth error grows with range).
    """

    min_confidence: float = 40.0
    merge_gate: float = 0.5
    meas_std0: float = 0.05
    meas_std_per_m: float = 0.015

    def __post_init__(self) -> None:
        for field in ("min_confidence", "merge_gate", "meas_std0", "meas_std_per_m"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{field}: expected a finite number >= 0, got {value!r}")
        if self.merge_gate <= 0 or self.meas_std0 <= 0:
            raise ValueError("merge_gate, meas_std0: must be > 0")


def as_array(a, name: str, cols: int | None) -> np.ndarray:
    """Coerce to float (M, cols) (or (M,) when ``cols`` is None); ValueError naming ``name``."""
    arr = np.asarray(a, dtype=float)
    if cols is None:
        arr = arr.reshape(-1) if arr.ndim == 0 and arr.size == 1 else arr
        if arr.ndim != 1:
            raise ValueError(f"{name}: expected shape (M,), got {arr.shape}")
        return arr
    if arr.size == 0:
        return np.zeros((0, cols))
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise ValueError(f"{name}: expected shape (M, {cols}), got {arr.shape}")
    return arr


def as_mask(a, name: str, m: int) -> np.ndarray:
    """Coerce to a bool (m,) array; ValueError naming ``name`` on a wrong length."""
    arr = np.asarray(a)
    if arr.shape != (m,):
        raise ValueError(f"{name}: expected shape ({m},), got {arr.shape}")
    if arr.dtype != bool and not np.isin(arr, (0, 1)).all():
        # e.g. raw ZED tracking_state (2 = SEARCHING) passed where a flag is expected
        raise ValueError(f"{name}: expected booleans, got values {np.unique(arr)[:5]}")
    return arr.astype(bool)


def rotation_2d(theta: float) -> np.ndarray:
    """(2, 2) counter-clockwise rotation by ``theta`` [rad]."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def camera_to_robot(ext: CameraExtrinsics, positions, velocities=None):
    """Camera-frame positions (M, 3) [m] (and velocities (M, 3) [m/s]) -> robot frame.

    p_robot = R_z(yaw) p_cam + offset; velocities only rotate. Returns ``(pos, vel)``,
    ``vel`` None when not given.
    """
    p = as_array(positions, "positions", 3)
    r = ext.rotation
    pos = p @ r.T + ext.offset
    if velocities is None:
        return pos, None
    v = as_array(velocities, "velocities", 3)
    if v.shape != p.shape:
        raise ValueError(f"velocities: expected shape {p.shape}, got {v.shape}")
    return pos, v @ r.T


def robot_to_camera(ext: CameraExtrinsics, positions) -> np.ndarray:
    """Robot-frame points (M, 2) or (M, 3) -> camera frame (same shape); inverse of the above."""
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"positions: expected shape (M, 2) or (M, 3), got {p.shape}")
    d = p.shape[1]
    return (p - ext.offset[:d]) @ ext.rotation[:d, :d]


def in_fov(ext: CameraExtrinsics, positions_cam) -> np.ndarray:
    """(M,) bool: camera-frame points (M, 2|3) inside the camera's horizontal FOV and range."""
    p = np.asarray(positions_cam, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"positions: expected shape (M, 2) or (M, 3), got {p.shape}")
    bearing = np.arctan2(p[:, 1], p[:, 0])
    rng = np.hypot(p[:, 0], p[:, 1])
    return (np.abs(bearing) <= 0.5 * ext.fov) & (rng >= ext.min_range) & (rng <= ext.max_range)


def covered(cameras, positions_robot) -> np.ndarray:
    """(M,) bool: robot-frame points (M, 2) that at least one camera sees."""
    p = np.asarray(positions_robot, dtype=float).reshape(-1, 2)
    seen = np.zeros(len(p), dtype=bool)
    for ext in cameras:  # a handful of cameras, vectorized over points
        seen |= in_fov(ext, robot_to_camera(ext, p))
    return seen


def person_mask(confidence, tracking_ok, label_person, min_confidence: float) -> np.ndarray:
    """(M,) bool: detections that are persons, tracked, and at least ``min_confidence``."""
    conf = as_array(confidence, "confidence", None)
    ok = as_mask(tracking_ok, "tracking_ok", len(conf))
    person = as_mask(label_person, "label_person", len(conf))
    return ok & person & np.isfinite(conf) & (conf >= min_confidence)


@dataclass(frozen=True)
class CameraDetections:
    """One camera frame's accepted detections in the robot frame.

    ``pos`` (K, 3) [m], ``vel`` (K, 3) [m/s] (ZED's estimate, rotated only: its reference
    depends on the SDK's positional-tracking setting, so the tracker does not fuse it),
    ``confidence`` (K,), ``std`` (K,) position standard deviation [m], ``index`` (K,) rows
    of the input they came from.
    """

    pos: np.ndarray
    vel: np.ndarray
    confidence: np.ndarray
    std: np.ndarray
    index: np.ndarray


def detections_in_robot(ext: CameraExtrinsics, positions, velocities, confidence, tracking_ok,
                        label_person, params: CameraParams = CameraParams()) -> CameraDetections:
    """Filter one camera's ZED objects and express the survivors in the robot frame.

    Keeps tracked persons above the confidence threshold with finite positions inside the
    camera's FOV and range (the SDK occasionally reports objects at the image border whose
    depth is extrapolated); returns them as ``CameraDetections``.
    """
    p = as_array(positions, "positions", 3)
    m = len(p)
    v = np.zeros((m, 3)) if velocities is None else as_array(velocities, "velocities", 3)
    if len(v) != m:
        raise ValueError(f"velocities: expected shape ({m}, 3), got {v.shape}")
    conf = as_array(confidence, "confidence", None)
    if len(conf) != m:
        raise ValueError(f"confidence: expected shape ({m},), got {conf.shape}")
    keep = person_mask(conf, tracking_ok, label_person, params.min_confidence)
    keep &= np.isfinite(p).all(axis=1)
    keep[keep] = in_fov(ext, p[keep])
    idx = np.flatnonzero(keep)
    pos, vel = camera_to_robot(ext, p[idx], np.nan_to_num(v[idx]))
    std = params.meas_std0 + params.meas_std_per_m * np.hypot(p[idx, 0], p[idx, 1])
    return CameraDetections(pos, vel, conf[idx], std, idx)


def robot_to_world(pose, positions, velocities=None):
    """Robot-frame points (M, 2|3) (and velocities) -> world, given ``pose`` = (x, y, θ).

    Only x, y are transformed (z passes through). Velocities are rotated only: they are
    taken to be already relative to the ground, not to the moving robot.
    """
    x, y, theta = as_pose(pose)
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"positions: expected shape (M, 2) or (M, 3), got {p.shape}")
    r = rotation_2d(theta)
    out = p.copy()
    out[:, :2] = p[:, :2] @ r.T + np.array([x, y])
    if velocities is None:
        return out, None
    v = np.asarray(velocities, dtype=float)
    if v.shape != p.shape:
        raise ValueError(f"velocities: expected shape {p.shape}, got {v.shape}")
    vout = v.copy()
    vout[:, :2] = v[:, :2] @ r.T
    return out, vout


def as_pose(pose) -> tuple[float, float, float]:
    """``(x, y, θ)`` as floats; ValueError naming ``robot_pose`` otherwise."""
    try:
        arr = np.asarray(pose, dtype=float)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"robot_pose: expected finite (x, y, theta), got {pose!r}")
    return float(arr[0]), float(arr[1]), float(arr[2])


@dataclass(frozen=True)
class Merged:
    """Fused detections: ``pos`` (K, D), ``vel`` (K, D) or None, ``confidence`` (K,) (the
    best of each group), ``weight`` (K,) summed confidence, ``index`` (M,) output row of each
    input row."""

    pos: np.ndarray
    vel: np.ndarray | None
    confidence: np.ndarray
    weight: np.ndarray
    index: np.ndarray


def merge_duplicates(positions, confidence, source, gate: float = 0.5,
                     velocities=None) -> Merged:
    """Fuse detections of one person reported by several cameras.

    ``positions`` (M, D) in a common frame, ``confidence`` (M,) > 0, ``source`` (M,) camera
    index. A camera never reports one person twice, so duplicates are matched one-to-one
    between cameras: each camera's detections are assigned to the groups formed so far by
    a minimum-distance assignment (Hungarian) on the pairwise distance matrix, pairs farther
    than ``gate`` [m] staying apart. One-to-one matching, unlike distance clustering, never
    chains two nearby people through a third detection. Each group's position (and velocity)
    is the confidence-weighted mean of its members.
    """
    p = np.asarray(positions, dtype=float)
    if p.size == 0:
        p = p.reshape(0, p.shape[-1] if p.ndim == 2 else 2)
    if p.ndim != 2:
        raise ValueError(f"positions: expected shape (M, D), got {p.shape}")
    m = len(p)
    w = as_array(confidence, "confidence", None)
    src = np.asarray(source).reshape(-1)
    if len(w) != m or len(src) != m:
        raise ValueError(f"confidence, source: expected shape ({m},), got {w.shape}, {src.shape}")
    if (w <= 0).any() or not np.isfinite(w).all():
        raise ValueError("confidence: weights must be finite and > 0")
    v = None if velocities is None else np.asarray(velocities, dtype=float)
    if v is not None and v.shape != p.shape:
        raise ValueError(f"velocities: expected shape {p.shape}, got {v.shape}")
    index = np.full(m, -1, dtype=int)
    wsum = np.zeros(0)
    psum = np.zeros((0, p.shape[1]))
    n_groups = 0
    for s in np.unique(src):  # loop over cameras, vectorized over detections
        rows = np.flatnonzero(src == s)
        if n_groups:
            centre = psum / wsum[:, None]
            dist = np.linalg.norm(p[rows, None, :] - centre[None, :, :], axis=2)
            # Gated pairs priced out of the assignment instead of removed, so the solver
            # always has a feasible answer; they are rejected afterwards.
            big = gate * 1e3 + 1.0
            r, c = linear_sum_assignment(np.where(dist <= gate, dist, big))
            ok = dist[r, c] <= gate
            index[rows[r[ok]]] = c[ok]
        new = rows[index[rows] < 0]
        index[new] = n_groups + np.arange(len(new))
        n_groups += len(new)
        wsum = np.bincount(index[index >= 0], weights=w[index >= 0], minlength=n_groups)
        psum = np.stack([np.bincount(index[index >= 0], weights=p[index >= 0, k] * w[index >= 0],
                                     minlength=n_groups) for k in range(p.shape[1])], axis=1)
    if m == 0:
        return Merged(np.zeros((0, p.shape[1])), None if v is None else np.zeros((0, p.shape[1])),
                      np.zeros(0), np.zeros(0), index)
    pos = psum / wsum[:, None]
    vel = None
    if v is not None:
        vel = np.stack([np.bincount(index, weights=v[:, k] * w, minlength=n_groups)
                        for k in range(p.shape[1])], axis=1) / wsum[:, None]
    best = np.zeros(n_groups)
    np.maximum.at(best, index, w)
    return Merged(pos, vel, best, wsum, index)
