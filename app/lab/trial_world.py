"""The world a trial is armed in: the simulator reset onto the scenario, or the real
robot's goal placed in its odom frame.

A ``ResettableWorld`` link (SimLink) is put back on the scenario's start at each arm, so the
scenario's goal is right as it stands. A real robot is driven back to the start by teleop
between trials. robot.toml ``[trial] goal`` (``robot_link.config.TrialSettings``) chooses
where its goal sits:

- ``"odom"`` (default): the scenario's goal fixed in the odom frame; the odometry is reset
  with the robot on the start mark when a session begins, and its drift over the drives
  back between trials (30 m ahead in a 3.2 m corridor) is the lab's to watch;
- ``"arm"``: the goal re-anchored to the robot's pose at each arm: the scenario's goal from
  its start mark, turned by the robot's heading. No drift carries over, but the heading the
  robot was parked at does (1° is 0.5 m sideways at 30 m), so only a robot standing still
  is armed.

Every scenario puts the robot's start mark at the origin heading +x (nav_core.scenarios;
its lateral jitter there models the placement), so in the odom frame of a robot reset on
the mark the scenario's goal is right as it stands.
"""

from __future__ import annotations

import math

import numpy as np

from app.study.protocol import ProtocolError
from nav_core.scenarios import make_scenario
from robot_link.base import Configured, PedestrianGate, ResettableWorld, RobotLink, SettableGoal


def reset_world(link: RobotLink, scenario: str, seed: int, participant_seed: int) -> None:
    """A simulated world back on ``scenario``'s start (seed ``seed``, the participant's
    pedestrian traits), pedestrians standing; nothing on a link that is not a ``ResettableWorld``."""
    if not isinstance(link, ResettableWorld):
        return  # a real robot: the experimenter drives it back to the start by teleop
    from nav_core.pedestrian import draw_traits

    traits = draw_traits(np.random.default_rng(participant_seed))
    link.reset(scenario, seed, traits)
    if isinstance(link, PedestrianGate):
        link.set_pedestrians_active(False)


def anchored_goal(goal, pose) -> np.ndarray:
    """A scenario's ``goal`` (2,) [m], given from its start mark (the origin, heading +x),
    placed relative to the robot standing at ``pose`` (x, y, θ) in odom, (2,) [m]."""
    x, y, theta = (float(v) for v in pose)
    dx, dy = (float(v) for v in goal)
    c, s = math.cos(theta), math.sin(theta)
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy])


def goal_mode(link: RobotLink) -> str:
    """robot.toml ``[trial] goal`` of the link's config (``"odom"`` for a link without one)."""
    return link.config.trial.goal if isinstance(link, Configured) else "odom"


# A robot re-anchored at arm must stand still: its pose then is the one the goal assumes.
STILL_V = 0.05  # [m/s]
STILL_OMEGA = 0.05  # [rad/s]


def arm_goal(link: RobotLink, scenario_name: str) -> dict | None:
    """Set the goal of a trial being armed on ``link`` (see the module doc); returns what to
    log (``goal`` in odom [m], with ``"arm"`` the ``pose`` it was anchored to). None, leaving
    it alone, on a link that is reset onto the scenario (``ResettableWorld``: SimLink) or
    takes no goal. ProtocolError if ``"arm"`` finds the robot moving. The link must have
    fresh odometry (the lab checks its health first)."""
    if isinstance(link, ResettableWorld) or not isinstance(link, SettableGoal):
        return None
    scenario = make_scenario(scenario_name)  # at each arm: the study's scenario may have changed
    if goal_mode(link) == "odom":
        link.set_goal(scenario.robot_goal)
        return {"goal": scenario.robot_goal.tolist()}
    r = link.observe().robot
    if abs(r.v) > STILL_V or abs(r.omega) > STILL_OMEGA:
        raise ProtocolError(f"cannot arm: the robot is still moving (v {r.v:.2f} m/s, ω {r.omega:.2f} rad/s); "
                            "its goal is placed from where it stands: let it stop first")
    goal = anchored_goal(scenario.robot_goal, (r.x, r.y, r.theta))
    link.set_goal(goal)
    return {"goal": goal.tolist(), "pose": [r.x, r.y, r.theta]}
