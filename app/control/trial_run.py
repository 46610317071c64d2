"""One trial inside the control loop: its plan, its phase, the countdown and the end checks.

Why a module of its own: the control loop (app/control/loop.py) decides *what to command*
each tick; this is *where a trial stands* (armed -> countdown -> running) and *when it is
over*, which the loop asks once a tick. No locks, no I/O: the loop holds its lock while
it changes an ``ActiveTrial``, and hands it the observation to judge.

Phases: ``armed`` (the robot held still, the pedestrian waiting), ``countdown`` (the
audible 3-2-1, counted in control ticks so it follows the loop's ``time_scale``) and
``running`` (trial time is the link's clock since then). A running trial ends by itself
as ``finished`` with reason ``goal`` once the robot has passed every pedestrian and is
in the goal zone (or never had one ahead), or ``timeout`` after ``timeout_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from app.control.ticks import TrialInfo
from app.study.protocol import EndReason, TrialState
from nav_core.navigators import Navigator, SocialForce
from nav_core.params import Params, Variant
from robot_link.base import Observation

COUNTDOWN_S = 3.0  # the audible 3-2-1 before the pedestrian and the robot start


@dataclass(frozen=True)
class TrialPlan:
    """What the loop needs to run one trial. ``timeout_s`` and ``goal_radius`` [s], [m].

    ``variant`` the paper's (a Variant) or a study navigator's name; ``navigator`` what
    the loop steps (nav_core.navigators): by default the paper's ``variant`` with ``params``.
    """

    trial_id: int
    info: TrialInfo
    variant: Variant | str
    params: Params
    timeout_s: float = 30.0
    goal_radius: float = 0.5
    navigator: Navigator | None = None

    def __post_init__(self) -> None:
        if self.navigator is None:
            object.__setattr__(self, "navigator", SocialForce(Variant(self.variant), self.params))


class TrialPhase(StrEnum):
    """Where the trial the loop holds is: armed, counting down, or running."""

    ARMED = "armed"
    COUNTDOWN = "countdown"
    RUNNING = "running"


@dataclass
class ActiveTrial:
    """The trial the loop holds: ``phase`` armed | countdown | running; ``t0`` [s] the link's
    clock when it went running, ``start_xy`` (2,) [m] the robot there, ``elapsed`` [s]."""

    plan: TrialPlan
    phase: TrialPhase = TrialPhase.ARMED
    countdown_left: int = 0  # control ticks
    t0: float = 0.0
    start_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    ahead_seen: bool = False
    passed: bool = False
    elapsed: float = 0.0

    def begin_countdown(self, dt: float) -> None:
        """armed -> countdown of ``COUNTDOWN_S`` in ticks of ``dt`` [s] of world time."""
        self.phase = TrialPhase.COUNTDOWN
        self.countdown_left = max(1, round(COUNTDOWN_S / dt))

    def count_down(self, obs: Observation) -> bool:
        """One countdown tick; True when it reached zero and the trial went running
        (trial time and the pass axis start from ``obs``)."""
        self.countdown_left -= 1
        if self.countdown_left > 0:
            return False
        self.phase = TrialPhase.RUNNING
        self.t0 = obs.t
        self.start_xy = obs.robot.position
        return True

    def live(self, dt: float, time_scale: float) -> dict[str, Any]:
        """Where the trial stands, for ``ControlLoop.status`` (countdown in wall seconds)."""
        return {"id": self.plan.trial_id, "phase": self.phase, "elapsed": self.elapsed,
                "countdown_s": self.countdown_left * dt / time_scale
                if self.phase == TrialPhase.COUNTDOWN else None}

    def check_end(self, obs: Observation) -> tuple[str, str] | None:
        """(state, reason) when the running trial is over, else None.

        "Passed" is judged along the start -> goal axis: a pedestrian is ahead while its
        projection on the axis is beyond the robot's. Ground truth where the link has it
        (the simulator), else the tracks; a pedestrian that was ahead and then left the
        field of view counts as passed."""
        p = self.plan
        peds = obs.truth_ped_pos if obs.truth_ped_pos is not None else obs.ped_pos
        peds = np.asarray(peds, dtype=float).reshape(-1, 2)
        robot = obs.robot.position
        axis = np.asarray(obs.goal, dtype=float) - self.start_xy
        norm = float(np.hypot(*axis))
        if peds.shape[0] and norm > 1e-9:
            ahead = (peds - robot) @ (axis / norm) > 0.0
            self.ahead_seen = self.ahead_seen or bool(ahead.any())
            self.passed = self.ahead_seen and not bool(ahead.any())
        elif self.ahead_seen:
            self.passed = True  # the pedestrian left the field of view behind the robot
        at_goal = float(np.hypot(*(robot - np.asarray(obs.goal, dtype=float)))) <= p.goal_radius
        if at_goal and (self.passed or not self.ahead_seen):
            return TrialState.FINISHED, EndReason.GOAL
        if self.elapsed >= p.timeout_s:
            return TrialState.FINISHED, EndReason.TIMEOUT
        return None
