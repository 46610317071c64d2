"""The one interface the control loop uses for every world: simulated or real."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from nav_core.state import RobotState


@dataclass(frozen=True)
class Observation:
    """What the robot knows at one instant, in the world (odom) frame.

    ``t`` monotonic time [s] of the observation; ``robot`` pose/velocity;
    ``ped_pos`` / ``ped_vel`` (N, 2) tracked pedestrians [m], [m/s] with ``ped_ids`` (N,);
    ``walls`` (K, 2, 2) wall segments [m]; ``stamp_*`` the monotonic time each source
    was last sampled (its age is ``t - stamp``); ``goal`` (2,) where the robot heads.
    """

    t: float
    robot: RobotState
    ped_pos: np.ndarray
    ped_vel: np.ndarray
    ped_ids: np.ndarray
    walls: np.ndarray
    goal: np.ndarray
    stamp_odom: float
    stamp_peds: float
    stamp_walls: float
    # Ground truth the simulator knows (for metrics/recording); None on a real robot.
    truth_ped_pos: np.ndarray | None = None
    truth_ped_vel: np.ndarray | None = None


@dataclass(frozen=True)
class Health:
    """Link health: ``ok`` only if every source is fresh, the link is up and no E-STOP;
    ``estop_reason`` which E-STOP latched first (e.g. the base's own, or the console's)."""

    ok: bool
    link_up: bool
    estop: bool
    odom_age: float
    perception_age: float
    reasons: tuple[str, ...] = field(default_factory=tuple)
    battery_voltage: float | None = None
    estop_reason: str | None = None


@runtime_checkable
class RobotLink(Protocol):
    """A robot plus its sensors. Implementations: ``SimLink`` and ``ZenohLink``."""

    def observe(self) -> Observation: ...

    def command(self, v: float, omega: float) -> None:
        """Send a velocity command (already clamped by the caller; clamp again anyway)."""

    def stop(self) -> None:
        """Zero command now."""

    def health(self) -> Health: ...

    def reset_perception(self) -> None:
        """A trial is being armed: forget tracked pedestrians and mapped walls, so the trial
        starts from what the sensors see now (no ghost tracks from the previous trial, no
        wall map drifted with the odometry since). Raises if the link cannot."""

    def close(self) -> None: ...


@runtime_checkable
class OdometryTrigger(Protocol):
    """A link whose odometry can pace the control loop (ZenohLink): ticking as each sample
    arrives keeps the sensor-to-command latency at the processing time, instead of adding
    up to a period of phase between the robot's clock and the loop's."""

    def wait_for_odometry(self, newer_than: float, timeout: float) -> float:
        """Block until odometry that arrived after ``newer_than`` [s] is here or ``timeout``
        [s] passed; return the newest arrival time (-inf: none yet), on the control loop's
        clock (``time.monotonic``): the loop locks its ticks onto these arrivals."""


@runtime_checkable
class SteppedWorld(Protocol):
    """A simulated world that steps once per command of its driver (SimLink): the control
    loop ticks on each step (``wait_for_odometry``) with no phase grid, one tick per step,
    so the two run in lockstep at whatever rate the machine manages."""

    lockstep: bool


@runtime_checkable
class RealtimeThreads(Protocol):
    """A link that runs its sensor-to-command path at real-time priority (ZenohLink, robot.toml
    ``[realtime]``): the control loop's threads join it, as the loop is on that path too."""

    def promote_thread(self, name: str | None = None) -> str | None:
        """Put the calling thread on the link's real-time priority; None if done (or off),
        else why not (``robot_link.zenoh.realtime.promote``)."""


@runtime_checkable
class PutBack(Protocol):
    """A link that can put the robot back on the start mark itself (ZenohLink to ``pedsafe
    emulate``: its reset query), so the experimenter need not drive it back by teleop.
    Only while ``simulated``: a real robot is never teleported."""

    @property
    def simulated(self) -> bool: ...

    def put_back(self, scenario: str) -> dict:
        """Reset the emulated world onto ``scenario``'s start (robot on the mark, odometry
        restarted there, pedestrians standing); the emulator's reply. RuntimeError (or
        TimeoutError) if it refused or did not answer."""
