"""The contract between a link's sensor inputs and the perception pipeline.

ZenohLink (and the emulator's tests) feed decoded sensor messages in and read tracked
pedestrians and wall segments out; ``robot_link.perception`` implements it with numpy.

Threading: ZenohLink calls ``update_*`` from one worker thread (never from a zenoh
callback) and ``pedestrians`` / ``walls`` from the control loop, so an implementation
guards its state with a lock.

Time: every ``stamp`` and ``now`` here is *monotonic* time [s] on this machine — the
arrival time of the message (the sensor's own header time is kept in
``CameraObjects.stamp`` / ``Cloud.stamp``, wall-clock, for latency bookkeeping).
Frames: ``robot_pose`` is ``(3,) [x, y, θ]`` of base_link in the world frame ``odom``
at the message's arrival; outputs are in ``odom``.

Optional: an implementation may also define ``update_odometry(robot_pose (3,), stamp)``;
ZenohLink then calls it (from its worker thread) with the latest odometry sample
(pose and its arrival time) right before each camera or lidar update.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from robot_link.msgs import CameraObjects


@runtime_checkable
class Perception(Protocol):
    def update_cameras(self, cam_name: str, objects: CameraObjects, stamp: float, robot_pose: np.ndarray) -> None:
        """One ZED ObjectsStamped from camera ``cam_name`` (its frame, see robot.toml extrinsics)."""

    def update_lidar(self, points: np.ndarray, stamp: float) -> None:
        """One lidar sweep: ``points`` (M, 3) [m] in the lidar frame (finite points only).

        The robot pose at the sweep is the one of the latest ``update_odometry`` call
        (if implemented) or of the latest ``update_cameras`` call.
        """

    def pedestrians(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(ids (N,), pos (N, 2), vel (N, 2), stamp)`` in odom; ``stamp`` = time of the estimate."""

    def walls(self, now: float) -> tuple[np.ndarray, float]:
        """``(segments (K, 2, 2), stamp)`` in odom."""
