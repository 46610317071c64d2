"""Plain value types shared by the navigator, the dynamics and the simulator."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotState:
    """Pose and velocity of the robot's centre of rotation in the world (odom) frame.

    ``x``, ``y`` [m]; ``theta`` heading [rad] in (-π, π]; ``v`` forward speed [m/s];
    ``omega`` yaw rate [rad/s] (REP 103: x forward, y left, counter-clockwise positive).
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    v: float = 0.0
    omega: float = 0.0

    @property
    def position(self) -> np.ndarray:
        """(2,) position [m]."""
        return np.array([self.x, self.y])

    @property
    def heading(self) -> np.ndarray:
        """(2,) unit vector e_θ."""
        return np.array([np.cos(self.theta), np.sin(self.theta)])

    @property
    def velocity(self) -> np.ndarray:
        """(2,) world-frame velocity v e_θ [m/s] (no lateral slip)."""
        return self.v * self.heading


def as_points(a, name: str) -> np.ndarray:
    """Coerce to a float (N, 2) array, raising ValueError naming ``name`` otherwise."""
    arr = np.asarray(a, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2), got {arr.shape}")
    return arr


def as_segments(a, name: str = "walls") -> np.ndarray:
    """Coerce to a float (K, 2, 2) array of segments [[x0, y0], [x1, y1]]."""
    arr = np.asarray(a, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 2, 2))
    if arr.ndim == 2 and arr.shape == (2, 2):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (2, 2):
        raise ValueError(f"{name}: expected shape (K, 2, 2), got {arr.shape}")
    return arr
