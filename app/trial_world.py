"""The world a trial is armed in: the simulator reset onto the scenario, or the real
robot's goal placed where it now stands.

A link with ``reset`` (SimLink) is put back on the scenario's start at each arm, so the
scenario's goal is right as it stands. A real robot is driven back to the start by teleop
between trials: wheel odometry drifts and the robot is never put back exactly, so over a
study a goal fixed in the odom frame (30 m ahead in a 3.2 m corridor) slides sideways of
the robot. robot.toml ``[trial] goal`` (``robot_link.topics.TrialSettings``) chooses:

- ``"arm"`` (default): the goal is re-anchored to the robot's pose at arm, where it stands
  on the start mark: the scenario's goal from its start mark, turned by the robot's
  heading;
- ``"odom"``: the scenario's goal fixed in the odom frame, for a lab that resets the
  odometry at the start mark before each trial.

Every scenario puts the robot's start mark at the origin heading +x (nav_core.scenarios;
its lateral jitter there models the placement, which on a real robot is whatever it is),
so the goal taken relative to the robot is the scenario's goal as it stands.
``pedsafe emulate`` resets its odometry onto its world's start at each of its resets: at
arm the robot stands there, at its placement jitter (|y| ≤ 0.1 m), which the goal takes on.
"""

from __future__ import annotations

import math

import numpy as np

from nav_core.scenarios import make_scenario


def reset_world(link, scenario: str, seed: int, participant_seed: int) -> None:
    """A simulated world back on ``scenario``'s start (seed ``seed``, the participant's
    pedestrian traits), pedestrians standing; nothing on a link without ``reset``."""
    reset = getattr(link, "reset", None)
    if reset is None:
        return  # a real robot: the experimenter drives it back to the start by teleop
    from nav_core.pedestrian import draw_traits

    traits = draw_traits(np.random.default_rng(participant_seed))
    reset(scenario, seed, traits)
    activate = getattr(link, "set_pedestrians_active", None)
    if activate is not None:
        activate(False)


def anchored_goal(goal, pose) -> np.ndarray:
    """A scenario's ``goal`` (2,) [m], given from its start mark (the origin, heading +x),
    placed relative to the robot standing at ``pose`` (x, y, θ) in odom, (2,) [m]."""
    x, y, theta = (float(v) for v in pose)
    dx, dy = (float(v) for v in goal)
    c, s = math.cos(theta), math.sin(theta)
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy])


def goal_mode(link) -> str:
    """robot.toml ``[trial] goal`` of the link's config (``"arm"`` for a link without one)."""
    return getattr(getattr(getattr(link, "config", None), "trial", None), "goal", "arm")


def arm_goal(link, scenario_name: str) -> np.ndarray | None:
    """Set the goal of a trial being armed on ``link`` (see the module doc) and return it;
    None, leaving it alone, on a link that is reset onto the scenario (``reset``: SimLink)
    or takes no goal. The link must have fresh odometry (the lab checks its health first)."""
    set_goal = getattr(link, "set_goal", None)
    if getattr(link, "reset", None) is not None or set_goal is None:
        return None
    scenario = make_scenario(scenario_name)  # at each arm: the study's scenario may have changed
    if goal_mode(link) == "odom":
        goal = scenario.robot_goal.copy()
    else:
        r = link.observe().robot
        goal = anchored_goal(scenario.robot_goal, (r.x, r.y, r.theta))
    set_goal(goal)
    return goal
