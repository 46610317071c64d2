"""The one interface the control loop uses for every world: simulated or real.

``RobotLink`` is what every link does. What only some links can do is declared as a
capability Protocol here and checked with ``isinstance`` by the layers above, so a link
says what it offers by having the methods and nobody probes for names: ``LatchingEstop``
(both links), ``ResettableWorld`` and ``PedestrianGate`` (SimLink), ``SettableGoal``,
``SimulatedFlag``, ``Configured`` and ``Diagnostics`` (ZenohLink), ``OdometryTrigger``,
``SteppedWorld`` and ``RealtimeThreads`` (how the control loop's thread may run).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from nav_core.state import RobotState

if TYPE_CHECKING:
    from robot_link.config import LinkConfig


class EstopSource(enum.StrEnum):
    """Who latched an E-STOP from this side of the link (the base's own button is reported
    back through ``Health.estop_reason`` instead). The value is the wording of the reason:
    the control loop aborts a trial with ``"E-STOP (<value>)"``."""

    CONSOLE = "console"  # POST /api/estop: the console's button, or anyone who can reach it
    RESTART = "latched before restart"  # the store's latch, from before the server restarted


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


class RealtimeStatus(Protocol):
    def as_dict(self) -> dict[str, Any]: ...


@runtime_checkable
class RealtimeThreads(Protocol):
    """A link that runs its sensor-to-command path at real-time priority (ZenohLink, robot.toml
    ``[realtime]``; SimLink, ``pedsafe serve --realtime``): the control loop's threads join it,
    as they are on that path too (the E-STOP listener runs real-time below it)."""

    realtime: RealtimeStatus  # the priority, the threads at it, why any was refused

    def promote_thread(self, name: str | None = None) -> str | None:
        """Put the calling thread on the link's real-time priority; None if done (or off),
        else why not (``robot_link.realtime.promote``)."""


@runtime_checkable
class LatchingEstop(Protocol):
    """A link with an E-STOP latch of its own, which zeroes a command already on its way
    and holds until cleared (SimLink, ZenohLink)."""

    def estop(self, reason: str = "console") -> None:
        """Latch and send zero now; ``reason`` names the source (an ``EstopSource``)."""

    def clear_estop(self) -> bool:
        """Release the latch; False while the robot still reports its own E-STOP."""


@runtime_checkable
class ResettableWorld(Protocol):
    """A simulated world that is put back on a scenario's start at each arm (SimLink); a
    real robot is driven back by teleop instead."""

    def reset(self, scenario: Any = None, seed: int | None = None, traits: Any = None) -> None:
        """Robot and pedestrians at the start of ``scenario`` (a name; seed ``seed``, the
        participant's pedestrian ``traits``), pedestrians standing, base at rest."""


@runtime_checkable
class PedestrianGate(Protocol):
    """Simulated pedestrians that stand until the trial starts (SimLink)."""

    def set_pedestrians_active(self, active: bool) -> None:
        """Let the pedestrians walk (True: the countdown ended) or hold them."""


@runtime_checkable
class SettableGoal(Protocol):
    """A link that takes the robot's goal from the console (ZenohLink)."""

    def set_goal(self, goal: Any) -> None:
        """Where the robot heads, (2,) [m] in the odom frame."""


@runtime_checkable
class SimulatedFlag(Protocol):
    """A link that knows, live, whether a simulator is at the other end (ZenohLink: the
    liveliness token of ``pedsafe emulate``). A link without it is simulated or not by
    how it was chosen."""

    @property
    def simulated(self) -> bool: ...


@runtime_checkable
class Configured(Protocol):
    """A link set up from robot.toml (``robot_link.config.LinkConfig``): its command
    limits, its safety timeouts and its ``[trial]`` settings apply to the control loop too."""

    config: LinkConfig


@runtime_checkable
class Diagnostics(Protocol):
    """A link that reports on itself for the console and ``pedsafe check`` (ZenohLink)."""

    realtime: RealtimeStatus  # robot.toml [realtime]: the priority, the threads at it, refusals

    def stats(self) -> dict[str, Any]:
        """Counters per input (received, rejected, ...), latency and the real-time report."""

    def latency(self, since: float = ...) -> dict[str, Any]:
        """Sensor-to-command latency percentiles [ms] of the commands since ``since`` [s]."""


@runtime_checkable
class PutBack(SimulatedFlag, Protocol):
    """A link that can put the robot back on the start mark itself (ZenohLink to ``pedsafe
    emulate``: its reset query), so the experimenter need not drive it back by teleop.
    Only while ``simulated``: a real robot is never teleported."""

    def put_back(self, scenario: str) -> dict:
        """Reset the emulated world onto ``scenario``'s start (robot on the mark, odometry
        restarted there, pedestrians standing); the emulator's reply. RuntimeError (or
        TimeoutError) if it refused or did not answer."""
