"""A tiny robot for the app tests: kinematic unicycle + one scripted pedestrian.

It stands in for the physical boundary only (same RobotLink protocol as SimLink
and ZenohLink). World time advances ``dt`` per ``command``/``stop`` call, so a
test that calls ``ControlLoop.tick`` by hand is deterministic.
"""

from __future__ import annotations

import threading

import numpy as np

from nav_core.dynamics import step_pose
from nav_core.state import RobotState
from robot_link.base import Health, Observation

CORRIDOR = np.array([[[-1.0, -1.5], [13.0, -1.5]], [[-1.0, 1.5], [13.0, 1.5]]])


class FakeLink:
    """Robot starts at (0, 0) heading +x toward goal (10, 0); pedestrian walks from (10, 0.4) to -x."""

    def __init__(self, dt: float = 0.02, ped_speed: float = 1.2) -> None:
        self.dt = dt
        self.ped_speed = ped_speed
        self.lock = threading.Lock()
        self.estop_button = False
        self.link_up = True
        self.stale_perception = False
        self.commands: list[tuple[float, float]] = []
        self.stops = 0
        self.resets: list[tuple] = []
        self.perception_resets = 0
        self.perception_reset_error: Exception | None = None  # raised by reset_perception if set
        self.reset("facing", 0, None)

    def reset(self, scenario, seed, traits) -> None:
        with self.lock:
            self.t = 100.0
            self.robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0)
            self.ped = np.array([10.0, 0.4])
            self.active = False
            self.resets.append((scenario, seed, traits))

    def set_pedestrians_active(self, active: bool) -> None:
        with self.lock:
            self.active = bool(active)

    def _advance(self, v: float, omega: float) -> None:
        r = self.robot
        x, y, th = step_pose(r.x, r.y, r.theta, v, omega, self.dt)
        self.robot = RobotState(x, y, th, v, omega)
        if self.active:
            self.ped = self.ped + np.array([-self.ped_speed, 0.0]) * self.dt
        self.t += self.dt

    def observe(self) -> Observation:
        with self.lock:
            vel = np.array([[-self.ped_speed if self.active else 0.0, 0.0]])
            stamp_p = self.t - (5.0 if self.stale_perception else 0.0)
            return Observation(t=self.t, robot=self.robot, ped_pos=self.ped[None].copy(), ped_vel=vel,
                               ped_ids=np.array([1]), walls=CORRIDOR, goal=np.array([10.0, 0.0]),
                               stamp_odom=self.t, stamp_peds=stamp_p, stamp_walls=stamp_p,
                               truth_ped_pos=self.ped[None].copy(), truth_ped_vel=vel)

    def command(self, v: float, omega: float) -> None:
        with self.lock:
            self.commands.append((v, omega))
            self._advance(v, omega)

    def stop(self) -> None:
        with self.lock:
            self.stops += 1
            self.commands.append((0.0, 0.0))
            self._advance(0.0, 0.0)

    def health(self) -> Health:
        with self.lock:
            reasons = []
            if self.stale_perception:
                reasons.append("perception stale")
            if not self.link_up:
                reasons.append("link down")
            if self.estop_button:
                reasons.append("robot e-stop")
            return Health(ok=not reasons, link_up=self.link_up, estop=self.estop_button,
                          odom_age=0.0, perception_age=5.0 if self.stale_perception else 0.0,
                          reasons=tuple(reasons), estop_reason="robot e-stop" if self.estop_button else None)

    def reset_perception(self) -> None:
        """Counts the calls (the pedestrian is scripted: there is no track to forget)."""
        with self.lock:
            self.perception_resets += 1
            if self.perception_reset_error is not None:
                raise self.perception_reset_error

    def close(self) -> None:
        pass
