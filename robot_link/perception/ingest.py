"""One sensor payload into perception: decode, place at its sample time, feed.

The same steps run in a thread of the link's process or in the perception process
(``robot_link.perception.runner``), so they live here, free of threads and zenoh:
``SensorIngest`` owns the odometry history that places each frame (``PoseHistory``)
and the perception object, and turns each payload into an ``Outcome``.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np

from robot_link.perception.api import Perception
from robot_link.perception.pose_history import PoseHistory
from robot_link.ros import msgs_sensors

LIDAR = "lidar"  # the lidar's source name; every other source is a camera name


@dataclass(frozen=True)
class Outcome:
    """What became of one payload. ``kind``: ``"ok"`` (perception has it), ``"rejected"``
    (malformed: the message says why), ``"unplaced"`` (no odometry yet to place it) or
    ``"fault"`` (perception raised: the message names the exception)."""

    source: str
    arrived: float  # monotonic arrival time [s] of the payload at the link
    kind: str
    message: str = ""


class SensorIngest:
    """Decode camera (ZED ``ObjectsStamped``) and lidar (``PointCloud2``) payloads and feed
    ``perception``. ``lidar_mount``: ``x, y, yaw`` of the lidar in base_link (robot.toml's
    ``[lidar]``); points reach perception in base_link, z still measured from the sensor.
    ``history_lock``: held around every use of the odometry history, for a caller that adds
    odometry from another thread than the one feeding frames."""

    def __init__(self, perception: Perception, lidar_mount=None, history_lock=None) -> None:
        self.perception = perception
        self.history = PoseHistory()
        self._history_lock = history_lock if history_lock is not None else contextlib.nullcontext()
        m = lidar_mount
        self._mount = (0.0, 0.0, 0.0) if m is None else (float(m.x), float(m.y), float(m.yaw))

    def odom(self, header: float, arrival: float, x: float, y: float, theta: float) -> None:
        """One odometry sample: ``header`` its stamp on the robot's clock, ``arrival`` on ours [s]."""
        with self._history_lock:
            self.history.add(header, arrival, x, y, theta)

    def frame(self, source: str, payload: bytes, arrived: float) -> Outcome:
        try:
            decode = msgs_sensors.decode_pointcloud if source == LIDAR else msgs_sensors.decode_objects
            data = decode(payload)
        except Exception as exc:  # MessageError, or a decoder bug: the caller must survive
            return Outcome(source, arrived, "rejected", str(exc)[:300])
        with self._history_lock:
            placed = self.history.at(data.stamp, arrived)
        if placed is None:
            return Outcome(source, arrived, "unplaced")  # the odom watchdog already stops the robot
        pose, stamp = placed
        try:
            if source == LIDAR:
                self.perception.update_lidar(self.lidar_to_base(data.points), stamp, pose)
            else:
                self.perception.update_cameras(source, data.position, data.velocity, data.confidence,
                                               data.tracking_ok, data.is_person, stamp, pose)
        except Exception as exc:  # a perception bug must stop the robot, not the link
            return Outcome(source, arrived, "fault",
                           f"perception error on {source} ({type(exc).__name__}: {exc})"[:200])
        return Outcome(source, arrived, "ok")

    def lidar_to_base(self, points: np.ndarray) -> np.ndarray:
        """Apply the mount's x, y, yaw; z stays measured from the sensor."""
        x, y, yaw = self._mount
        if x == 0.0 and y == 0.0 and yaw == 0.0:
            return points
        c, s = math.cos(yaw), math.sin(yaw)
        out = points.copy()
        out[:, 0] = c * points[:, 0] - s * points[:, 1] + x
        out[:, 1] = s * points[:, 0] + c * points[:, 1] + y
        return out
