"""Perception in the loop of a simulated trial: the robot's sensors rendered, its perception run.

With ``sensing = perception`` (nav_core.sensing.SimModel) the lockstep simulator asks a
``PerceptionObserver`` per trial, once per 50 Hz tick, what the navigator sees. It renders
the true world into each sensor's own frames at the sensor's own rate and phase, with the
emulator's models (robot_link.emulator.sensors: each ZED 2i's body tracker with its field
of view, range, detection dropout, range-dependent noise and occlusion by the other
person; the Livox Mid-360's ray-cast scan with range noise), delivers each frame a
sensor latency after its sample time, and feeds it, with the odometry's pose at that
sample time, to the robot's own ``robot_link.perception.Perception`` (the code that runs
on the robot: camera fusion, the tracker, RANSAC walls and the wall map). The navigator
gets the tracks predicted to now and the mapped walls, in odom.

No zenoh and no CDR in between: the frames go to perception as the decoded arrays the
link would hand it (positions rounded to float32, as on the wire), which saves the
encode and decode (about 4 ms a camera frame here, more than everything else a frame
costs). Deterministic for a seed: the sensors draw from their own stream
(``[seed, 0x5E5]``, as the emulator's) and RANSAC from the trial seed.

All the sensing constants are in ``SensingParams`` (units in its docstring); docs/model.md
lists them with the devices' facts they come from.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from nav_core.sensing import Seen, Sensing, SimModel, Truth
from robot_link.config import LidarExtrinsics, load_config
from robot_link.emulator.sensors import LidarParams, ZedCamera, ZedParams, lidar_scan
from robot_link.perception import Perception, PerceptionParams
from robot_link.perception.ingest import SensorIngest

_SENSOR_STREAM = 0x5E5  # the emulator's sensor-noise stream key


def _robot_cameras() -> tuple:
    return tuple(load_config().cameras)


@dataclass(frozen=True)
class SensingParams:
    """The simulated robot's sensing, in one place (SI units).

    Timing: each camera delivers a frame every ``camera_period`` [s] (ZED 2i body
    tracking: 10 Hz per camera here, the SDK gives 10-15 Hz), the first at its entry of
    ``camera_offsets`` [s] after the trial's start (the two cameras are not synchronised),
    each published ``camera_latency`` [s] after its sample time; the lidar scans every
    ``lidar_period`` [s] (Mid-360: 10 Hz) from ``lidar_offset`` [s], ``lidar_latency``
    [s]. Sensors: ``zed`` (robot_link.emulator.sensors.ZedParams: range, detection and
    dropout, noise, occlusion), ``lidar`` (its LidarParams: rays per scan, elevation,
    range noise, ceiling), the cameras' extrinsics and field of view ``cameras``
    (robot.toml's ``[[cameras]]``: yaw ±33°, 114° each) and the lidar's mount
    ``lidar_mount``. ``perception`` the robot's pipeline constants, but for its
    ``wall_period`` (0.5 s here, 0 on the robot).
    """

    camera_period: float = 0.1
    camera_offsets: tuple[float, ...] = (0.0, 0.04)
    camera_latency: float = 0.06
    lidar_period: float = 0.1
    lidar_offset: float = 0.08
    lidar_latency: float = 0.02
    zed: ZedParams = field(default_factory=ZedParams)
    # 1000 rays a scan, not the emulator's 4000: the ray cast and wall fit then cost about
    # half as much per trial (measured, docs/model.md); walls and people are still found.
    lidar: LidarParams = field(default_factory=lambda: LidarParams(n_rays=1000))
    cameras: tuple = field(default_factory=_robot_cameras)
    lidar_mount: LidarExtrinsics = field(default_factory=LidarExtrinsics)
    # Walls refitted every 0.5 s (every 5th scan), not every scan as on the robot: the fit
    # and the map's merge were ~45 % of a trial's cost; on 40 trials the paired metrics
    # did not change (docs/model.md). Clusters still come from every scan.
    perception: PerceptionParams = field(default_factory=lambda: PerceptionParams(wall_period=0.5))

    def __post_init__(self) -> None:
        for name in ("camera_period", "camera_latency", "lidar_period", "lidar_offset",
                     "lidar_latency"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name}: expected a finite number >= 0 [s], got {value!r}")
        if self.camera_period <= 0 or self.lidar_period <= 0:
            raise ValueError("camera_period, lidar_period: must be > 0 [s]")
        if len(self.camera_offsets) != len(self.cameras) or \
                not all(math.isfinite(o) and o >= 0 for o in self.camera_offsets):
            raise ValueError(f"camera_offsets: expected {len(self.cameras)} times >= 0 [s], "
                             f"got {self.camera_offsets!r}")


def _ticks(period: float, offset: float, dt: float) -> tuple[int, int]:
    """A sensor period and phase in ticks of ``dt`` [s] (at least one tick a period)."""
    every = max(round(period / dt), 1)
    return every, round(offset / dt) % every


def _f32(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float32).astype(float)


class PerceptionObserver:
    """One trial's sensors and perception (implements nav_core.sensing.Observer)."""

    def __init__(self, n_peds: int, seed: int, dt: float,
                 params: SensingParams = SensingParams()) -> None:
        self.params = p = params
        self.dt = float(dt)
        self._rng = np.random.default_rng([int(seed), _SENSOR_STREAM])
        self._cams = [ZedCamera(c, n_peds, p.zed) for c in p.cameras]
        self._cam_ticks = [_ticks(p.camera_period, o, dt) for o in p.camera_offsets]
        self._lidar_ticks = _ticks(p.lidar_period, p.lidar_offset, dt)
        self.perception = Perception(p.cameras, p.perception, seed=int(seed),
                                     lidar_mount=p.lidar_mount)
        self._ingest = SensorIngest(self.perception, p.lidar_mount)  # its lidar_to_base
        self._pending: list = []  # (due [s], sequence, kind, name, data, stamp, odom pose)
        self._seq = 0
        self._k = 0
        self.frames = {"camera": 0, "lidar": 0}

    def observe(self, truth: Truth) -> Seen:
        k, self._k = self._k, self._k + 1
        t, p = float(truth.t), self.params
        for cam, (every, phase) in zip(self._cams, self._cam_ticks):
            if k % every == phase:
                objs = cam.frame(t, truth.ped_pos, truth.ped_vel, truth.pose, self._rng)
                self._defer(t + p.camera_latency, "camera", cam.ext.name, objs, t, truth.odom_pose)
        every, phase = self._lidar_ticks
        if k % every == phase:
            scan = lidar_scan(self._rng, truth.pose, p.lidar_mount, truth.walls, truth.ped_pos,
                              p.lidar)
            self._defer(t + p.lidar_latency, "lidar", "lidar", scan.points, t, truth.odom_pose)
        while self._pending and self._pending[0][0] <= t + 1e-9:
            self._feed(*heapq.heappop(self._pending)[2:])
        _, pos, vel, stamp = self.perception.pedestrians(t)
        walls, _ = self.perception.walls(t)
        return Seen(np.asarray(pos, float).reshape(-1, 2), np.asarray(vel, float).reshape(-1, 2),
                    np.asarray(walls, float).reshape(-1, 2, 2), float(stamp))

    def _defer(self, due: float, kind: str, name: str, data, stamp: float, pose) -> None:
        self._seq += 1
        heapq.heappush(self._pending, (due, self._seq, kind, name, data, stamp, pose))

    def _feed(self, kind: str, name: str, data, stamp: float, pose) -> None:
        self.frames[kind] += 1
        if kind == "lidar":
            self.perception.update_lidar(self._ingest.lidar_to_base(_f32(data)), stamp, pose)
            return
        self.perception.update_cameras(name, _f32(data.position), _f32(data.velocity),
                                       _f32(data.confidence), data.tracking_ok, data.is_person,
                                       stamp, pose)


@dataclass(frozen=True)
class PerceptionObservers:
    """The observer factory nav_core.sim.run_trials takes for ``sensing = perception``:
    ``(scenario, seed, dt) -> PerceptionObserver`` (picklable, for process pools)."""

    params: SensingParams = field(default_factory=SensingParams)

    def __call__(self, scenario, seed: int, dt: float) -> PerceptionObserver:
        return PerceptionObserver(scenario.n_peds, seed, dt, self.params)


def observers_for(sim: SimModel, params: SensingParams | None = None) -> PerceptionObservers | None:
    """The observer factory ``sim`` needs: perception's (with ``params``, default
    ``SensingParams()``), or None for ideal sensing (the simulator's own)."""
    if sim.sensing is not Sensing.PERCEPTION:
        return None
    return PerceptionObservers(params if params is not None else SensingParams())
