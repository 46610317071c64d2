"""The contract between a link's sensor inputs and the perception pipeline.

ZenohLink feeds decoded sensor messages in and reads tracked pedestrians and wall
segments out; ``robot_link.perception.Perception`` implements it with numpy.

Threading: ZenohLink serializes every call into the perception object with its own
lock (updates come from its worker thread, queries from the control loop), so an
implementation needs no locking of its own.  No call ever comes from a zenoh callback.

Time: every ``stamp`` and ``now`` is *monotonic* time [s] on this machine.  For a
sensor frame, ``stamp`` is the frame's sample time: its header stamp mapped onto the
monotonic clock through the odometry stream (both come from the robot's clock), or the
arrival time when that mapping is not available.  ``robot_pose`` is ``(3,)
[x, y, θ]`` of base_link in the world frame ``odom`` at ``stamp``, interpolated
from odometry.  Outputs are in ``odom``.

Cameras: arrays of one ZED ``ObjectsStamped`` (M objects) in that camera's frame
(x forward, y left, z up; extrinsics in robot.toml ``[[cameras]]``):
``positions`` (M, 3) [m], ``velocities`` (M, 3) [m/s], ``confidence`` (M,) in
[0, 100], ``tracking_ok`` (M,) bool (``tracking_state == 1``), ``label_person``
(M,) bool (body-tracking "Body_<id>" or detection "Person").
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Perception(Protocol):
    def update_cameras(self, cam_name: str, positions: np.ndarray, velocities: np.ndarray,
                       confidence: np.ndarray, tracking_ok: np.ndarray, label_person: np.ndarray,
                       stamp: float, robot_pose: np.ndarray) -> None:
        """One ZED frame of camera ``cam_name``."""

    def update_lidar(self, points: np.ndarray, stamp: float, robot_pose: np.ndarray) -> None:
        """One lidar sweep: ``points`` (M, 3) [m], finite only: x, y in base_link (the
        robot.toml ``[lidar]`` mount's x, y, yaw applied), z measured from the sensor
        (whose height is ``[lidar] z``)."""

    def pedestrians(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(ids (N,), pos (N, 2), vel (N, 2), stamp)`` in odom; ``stamp`` = newest frame used."""

    def walls(self, now: float) -> tuple[np.ndarray, float]:
        """``(segments (K, 2, 2), stamp)`` in odom."""

    def reset(self) -> None:
        """Forget every track and mapped wall (a new trial: the link calls it at arm)."""
