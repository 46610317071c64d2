"""Sensor models of the emulated robot: two ZED 2i body trackers and a Livox Mid-360.

Pure numpy on the emulator's ground truth (``nav_core.sim.World``), vectorized over
pedestrians and rays. Frames follow REP 103 (x forward, y left, z up) everywhere,
including the ZED's ``<cam>_left_camera_frame``, so a camera's pose in base_link is a yaw
plus an offset (``robot_link.config.CameraExtrinsics``).

ZED (one ``ZedCamera`` per camera, it holds the SDK-like track state):

- a person is in view when its bearing lies within the camera's horizontal FOV (114°)
  and its horizontal range within [``min_range``, ``max_range``]; the two cameras, yawed
  ±33°, overlap in front, so a person there is reported by both (the duplicates
  perception merges);
- each camera numbers the people it tracks itself (``label_id``, "Body_<id>"), never
  reusing an id; a person missed in view is reported ``SEARCHING`` (at a predicted
  position) for up to ``max_search`` frames, one leaving the view ``TERMINATE`` once,
  then dropped; re-found while searching it keeps its id;
- a person hidden behind another, nearer one (their bearings closer than the nearer
  body's angular half-width ``body_half_width`` / range) is not detected (``occlusion``);
- detections are missed more often near the image border and far away; position noise
  grows with range (stereo depth), mostly along the line of sight; confidence (0-99)
  falls with range and toward the border;
- ``velocity`` is the velocity over ground expressed in the camera's axes (the SDK
  removes the camera's own motion with its positional tracking).

Mid-360: ``n_rays`` random directions per scan (azimuth over 360°, elevation −7°..52°,
as its non-repetitive pattern covers), cast against the floor, a flat ceiling, the
walls (vertical, floor to ceiling) and each pedestrian's body (a vertical cylinder);
Gaussian range noise; no returns beyond ``max_range``. Points are in the sensor frame
(``livox_frame``, at the mount), all taken at the scan's instant (no motion distortion;
the per-point ``timestamp`` spreads over the 100 ms scan as the driver stamps them).

Wheel odometry (``OdomDrift``, ``wheel_odometry``): what the base reports of its own motion.
A skid-steer's wheel speeds misjudge its motion: its yaw rate most (the tyres scrub
sideways in a turn), by a scale error, plus a heading-rate bias that also turns a
straight drive (unequal tyre radii or grip). The published odometry is the exact-arc
integral of these wheel velocities from the reset pose, as the base computes it; the
cameras and the lidar sense the true world from the true pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nav_core.actuation import OdomDrift, odom_step, wheel_odometry  # noqa: F401 (re-exported)
from robot_link.ros.msgs_sensors import (
    TRACKING_OK,
    TRACKING_SEARCHING,
    TRACKING_TERMINATE,
    CameraObjects,
    make_camera_objects,
)

_ID_SPAN = 1 << 15  # ZED object ids go out as int16 (zed_msgs/Object label_id)


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def world_to_camera(ped_pos: np.ndarray, pose, cam) -> np.ndarray:
    """(N, 2) world points -> (N, 2) in camera ``cam`` (``x, y, yaw``) on a robot at
    ``pose`` = (x, y, θ): p_c = R(yaw)ᵀ (R(θ)ᵀ (p - r) - o)."""
    x, y, theta = (float(v) for v in pose)
    p_r = (np.asarray(ped_pos, float).reshape(-1, 2) - (x, y)) @ _rot(theta)
    return (p_r - (cam.x, cam.y)) @ _rot(cam.yaw)


# ---------------------------------------------------------------- wheel odometry
# OdomDrift, wheel_odometry and odom_step live in nav_core.actuation (the lockstep
# simulator's base uses them too); imported above, so they are importable from here.


# ---------------------------------------------------------------- ZED body tracking

@dataclass(frozen=True)
class ZedParams:
    """Body-tracking model constants (SI units; confidence on the ZED's 0-99 scale).

    In view: horizontal range ``min_range``..``max_range`` [m] and the FOV of the camera's
    extrinsics. Detection probability ``p_detect`` in the image centre, lowered by
    ``edge_miss`` at the border (linearly over the outer ``edge_band`` [rad]) and by
    ``far_miss`` per metre beyond ``far_range``. Position noise std: ``std_range0`` +
    ``std_range_per_m`` x range along the line of sight, ``std_lateral0`` +
    ``std_lateral_per_m`` x range across it, ``std_z`` vertically [m]; velocity noise
    ``std_velocity`` [m/s]. ``centroid_height`` [m] above the floor of the reported body
    centroid; ``dimensions`` (width, height, length) [m]. ``max_search`` frames a missed
    person stays SEARCHING before TERMINATE. ``occlusion``: a person behind another
    within the nearer one's half-width ``body_half_width`` [m] (seen from the camera) is
    not detected.
    """

    min_range: float = 0.5
    max_range: float = 15.0
    p_detect: float = 0.97
    edge_band: float = math.radians(8.0)
    edge_miss: float = 0.45
    far_range: float = 8.0
    far_miss: float = 0.03
    std_range0: float = 0.02
    std_range_per_m: float = 0.012
    std_lateral0: float = 0.015
    std_lateral_per_m: float = 0.004
    std_z: float = 0.03
    std_velocity: float = 0.08
    centroid_height: float = 0.95
    dimensions: tuple[float, float, float] = (0.55, 1.75, 0.35)
    max_search: int = 5
    confidence_max: float = 96.0
    confidence_per_m: float = 2.5
    confidence_edge: float = 15.0
    confidence_std: float = 3.0
    occlusion: bool = True
    body_half_width: float = 0.25


class ZedCamera:
    """One ZED 2i's body tracker: ``frame(...)`` -> ``CameraObjects`` in its own frame."""

    def __init__(self, extrinsics, n_peds: int, params: ZedParams = ZedParams()) -> None:
        self.ext = extrinsics
        self.params = params
        self.frame_id = f"{extrinsics.name}_left_camera_frame"
        self.reset(n_peds)

    def reset(self, n_peds: int) -> None:
        """Forget every track (the SDK restarted); ids keep counting up."""
        self._id = np.full(n_peds, -1, dtype=np.int64)
        self._lost = np.zeros(n_peds, dtype=np.int64)
        self._next_id = getattr(self, "_next_id", 0)

    def geometry(self, ped_pos, pose) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Ground truth per pedestrian: camera-frame (N, 2) points, bearing (N,) [rad],
        horizontal range (N,) [m], in_view (N,) bool."""
        pc = world_to_camera(ped_pos, pose, self.ext)
        bearing = np.arctan2(pc[:, 1], pc[:, 0])
        rng_h = np.hypot(pc[:, 0], pc[:, 1])
        p = self.params
        in_view = (np.abs(bearing) <= 0.5 * self.ext.fov) & (rng_h >= p.min_range) & (rng_h <= p.max_range)
        return pc, bearing, rng_h, in_view

    def occluded(self, bearing: np.ndarray, rng_h: np.ndarray) -> np.ndarray:
        """(N,) bool: a nearer person's body covers this one's centre, as the camera sees
        them (bearing [rad] and horizontal range [m] per person)."""
        n = len(bearing)
        if not self.params.occlusion or n < 2:
            return np.zeros(n, dtype=bool)
        half = np.arctan2(self.params.body_half_width, np.maximum(rng_h, 1e-9))  # (N,) nearer's
        sep = np.abs(np.angle(np.exp(1j * (bearing[:, None] - bearing[None, :]))))  # (N, N)
        behind = rng_h[:, None] > rng_h[None, :]  # [j, i]: j farther than i
        return (behind & (sep < half[None, :])).any(axis=1)

    def frame(self, stamp: float, ped_pos, ped_vel, pose, rng: np.random.Generator) -> CameraObjects:
        """The ObjectsStamped content at ``stamp`` for pedestrians at ``ped_pos`` / ``ped_vel``
        (N, 2) world [m], [m/s], the robot at ``pose`` = (x, y, θ)."""
        p = self.params
        ped_vel = np.asarray(ped_vel, float).reshape(-1, 2)
        pc, bearing, rng_h, in_view = self.geometry(ped_pos, pose)
        n = len(pc)
        edge = np.clip((np.abs(bearing) - (0.5 * self.ext.fov - p.edge_band)) / p.edge_band, 0.0, 1.0)
        p_det = p.p_detect - p.edge_miss * edge - p.far_miss * np.maximum(rng_h - p.far_range, 0.0)
        detected = in_view & ~self.occluded(bearing, rng_h) & (rng.random(n) < p_det)
        tracked = self._id >= 0
        # SDK-like lifecycle: born on detection; missed in view -> SEARCHING for a while;
        # out of view or searched too long -> TERMINATE once, then dropped.
        born = detected & ~tracked
        # label_id is an int16 on the wire: ids wrap there (after 32768 births, long before
        # which the first holder is gone) instead of failing to encode.
        self._id[born] = (self._next_id + np.arange(int(born.sum()))) % _ID_SPAN
        self._next_id = (self._next_id + int(born.sum())) % _ID_SPAN
        self._lost[detected] = 0
        missed = tracked & ~detected
        self._lost[missed] += 1
        searching = missed & in_view & (self._lost <= p.max_search)
        terminate = missed & ~searching
        report = detected | searching | terminate
        state = np.where(detected, TRACKING_OK, np.where(searching, TRACKING_SEARCHING, TRACKING_TERMINATE))
        idx = np.flatnonzero(report)
        idx = idx[np.argsort(self._id[idx], kind="stable")]
        ids = self._id[idx].copy()
        self._id[terminate] = -1
        self._lost[terminate] = 0

        m = len(idx)
        if not m:  # nobody to report (most frames of a trial): the draws below are all empty
            return make_camera_objects(stamp, self.frame_id, np.zeros((0, 3)))
        los = pc[idx] / np.maximum(rng_h[idx], 1e-9)[:, None]  # unit line of sight
        across = np.column_stack([-los[:, 1], los[:, 0]])
        scale = np.where(state[idx] == TRACKING_OK, 1.0, 2.0)[:, None]  # predicted, not measured
        e_r = rng.normal(0.0, 1.0, m) * (p.std_range0 + p.std_range_per_m * rng_h[idx])
        e_l = rng.normal(0.0, 1.0, m) * (p.std_lateral0 + p.std_lateral_per_m * rng_h[idx])
        xy = pc[idx] + scale * (e_r[:, None] * los + e_l[:, None] * across)
        z = p.centroid_height - self.ext.z + rng.normal(0.0, p.std_z, m)
        position = np.column_stack([xy, z])
        # velocity over ground in the camera's axes: rotate by the camera's world yaw.
        yaw_w = float(pose[2]) + self.ext.yaw
        v_cam = ped_vel[idx] @ _rot(yaw_w) + rng.normal(0.0, p.std_velocity, (m, 2))
        velocity = np.column_stack([v_cam, np.zeros(m)])
        conf = p.confidence_max - p.confidence_per_m * rng_h[idx] - p.confidence_edge * edge[idx] \
            + rng.normal(0.0, p.confidence_std, m)
        return make_camera_objects(
            stamp, self.frame_id, position, velocity=velocity, label_id=ids,
            confidence=np.clip(np.round(conf, 1), 1.0, 99.0), tracking_state=state[idx],
            dimensions=np.broadcast_to(np.asarray(p.dimensions, float), (m, 3)))


# ---------------------------------------------------------------- Livox Mid-360

SURFACE_NONE, SURFACE_FLOOR, SURFACE_CEILING, SURFACE_WALL, SURFACE_PERSON = range(5)
_INTENSITY = np.array([0.0, 12.0, 25.0, 45.0, 30.0])  # mean reflectivity per surface (0-255)


@dataclass(frozen=True)
class LidarParams:
    """Mid-360 model: ``n_rays`` per scan, elevation ``el_min``..``el_max`` [rad],
    ``max_range`` [m], ``range_std`` [m]; the room: ``ceiling_height`` [m] above the floor;
    bodies: cylinders of ``body_radius`` [m] and ``body_height`` [m]; ``scan_period`` [s]."""

    n_rays: int = 4000
    el_min: float = math.radians(-7.0)
    el_max: float = math.radians(52.0)
    max_range: float = 40.0
    range_std: float = 0.02
    ceiling_height: float = 3.0
    body_radius: float = 0.2
    body_height: float = 1.75
    scan_period: float = 0.1
    lines: int = 4


@dataclass(frozen=True)
class Scan:
    """One scan: ``points`` (M, 3) [m] in the sensor frame, ``intensity`` (M,), ``line`` (M,)
    laser line 0..3, ``offset`` (M,) [s] of each point after the scan's stamp, ``surface``
    (M,) what each ray hit (SURFACE_*; ground truth for tests)."""

    points: np.ndarray
    intensity: np.ndarray
    line: np.ndarray
    offset: np.ndarray
    surface: np.ndarray


def lidar_scan(rng: np.random.Generator, pose, mount, walls, ped_pos,
               params: LidarParams = LidarParams()) -> Scan:
    """Ray-cast one scan from a sensor at ``mount`` (``x, y, z, yaw`` in base_link; ``z``
    its height above the floor) on a robot at ``pose`` (x, y, θ), against the floor, the
    ceiling, ``walls`` (K, 2, 2) and pedestrians at ``ped_pos`` (N, 2), world frame."""
    p = params
    n = int(p.n_rays)
    x, y, theta = (float(v) for v in pose)
    h = float(mount.z)
    az = rng.uniform(-math.pi, math.pi, n)
    el = rng.uniform(p.el_min, p.el_max, n)
    ce, dz = np.cos(el), np.sin(el)
    d_s = np.column_stack([ce * np.cos(az), ce * np.sin(az), dz])  # sensor frame
    c, s = math.cos(theta + float(mount.yaw)), math.sin(theta + float(mount.yaw))
    dx, dy = c * d_s[:, 0] - s * d_s[:, 1], s * d_s[:, 0] + c * d_s[:, 1]  # world frame
    o = np.array([x, y]) + _rot(theta) @ np.array([float(mount.x), float(mount.y)])

    # Written per surface on (n,) arrays (a few walls and people): this runs 10 times per
    # simulated second in every perception trial, and (n, K) temporaries cost more.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dz < 0, -h / dz, np.where(dz > 0, (p.ceiling_height - h) / dz, np.inf))
    surface = np.where(dz < 0, SURFACE_FLOOR, SURFACE_CEILING)

    def take(cand: np.ndarray, kind: int) -> None:
        better = cand < t
        t[better] = cand[better]
        surface[better] = kind

    with np.errstate(divide="ignore", invalid="ignore"):
        for (ax, ay), (bx, by) in np.asarray(walls, float).reshape(-1, 2, 2):
            # o + t d_xy = a + s (b - a): Cramer's rule for every ray.
            ex, ey, aox, aoy = bx - ax, by - ay, ax - o[0], ay - o[1]
            denom = dx * ey - dy * ex
            t_w = (aox * ey - aoy * ex) / denom
            s_w = (aox * dy - aoy * dx) / denom
            z_w = h + t_w * dz
            ok = (np.abs(denom) > 1e-12) & (t_w > 0) & (s_w >= 0) & (s_w <= 1) \
                & (z_w >= 0) & (z_w <= p.ceiling_height)
            take(np.where(ok, t_w, np.inf), SURFACE_WALL)
        qa = dx * dx + dy * dy
        r2 = p.body_radius ** 2
        for cx, cy in np.asarray(ped_pos, float).reshape(-1, 2):
            ocx, ocy = o[0] - cx, o[1] - cy
            qb = 2.0 * (dx * ocx + dy * ocy)
            disc = qb * qb - 4.0 * qa * (ocx * ocx + ocy * ocy - r2)
            t_c = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa)
            z_c = h + t_c * dz
            ok = (disc > 0) & (t_c > 0) & (z_c >= 0) & (z_c <= p.body_height)
            take(np.where(ok, t_c, np.inf), SURFACE_PERSON)

    hit = np.isfinite(t) & (t <= p.max_range)
    r = t[hit] + rng.normal(0.0, p.range_std, int(hit.sum()))
    pts = d_s[hit] * r[:, None]
    surf = surface[hit]
    intensity = np.clip(_INTENSITY[surf] + rng.normal(0.0, 4.0, len(surf)), 0.0, 255.0)
    order = np.argsort(az[hit], kind="stable")  # the driver streams points in scan order
    m = len(order)
    offset = np.linspace(0.0, p.scan_period, m, endpoint=False) if m else np.zeros(0)
    return Scan(points=pts[order], intensity=intensity[order],
                line=(np.arange(m) % p.lines).astype(np.uint8), offset=offset, surface=surf[order])
