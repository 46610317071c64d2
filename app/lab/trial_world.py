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
from robot_link.base import Configured, PedestrianGate, PutBack, ResettableWorld, RobotLink, SettableGoal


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

# How far from the start mark a robot is still "on" it with the goal fixed in odom. The
# scenarios place the robot up to 0.1 m sideways (their jitter); 0.25 m leaves room for a
# placement by teleop while keeping the pass geometry. 10° of heading is turned away in the
# first second of a trial. Beyond either, the trial would start from elsewhere: at the
# last trial's goal it "finished" on its first tick (end_reason goal, no samples).
START_TOLERANCE_M = 0.25  # [m]
START_TOLERANCE_DEG = 10.0  # [°]


def start_offset(pose) -> tuple[float, float, float]:
    """Where ``pose`` (x, y, θ) in odom stands from the start mark (the origin, heading +x):
    (ahead [m], left [m], turned [°], counter-clockwise positive, in (-180, 180])."""
    x, y, theta = (float(v) for v in pose)
    turned = math.degrees(math.atan2(math.sin(theta), math.cos(theta)))
    return x, y, turned


def check_on_start_mark(pose, put_back: bool = False) -> None:
    """ProtocolError naming the offset if ``pose`` is not on the start mark (within
    ``START_TOLERANCE_M`` and ``START_TOLERANCE_DEG``); ``put_back``: the link can put the
    robot back itself (the emulator's reset), which the message then offers."""
    ahead, left, turned = start_offset(pose)
    dist = math.hypot(ahead, left)
    if dist <= START_TOLERANCE_M and abs(turned) <= START_TOLERANCE_DEG:
        return
    how = "drive it back by teleop" + (" or put it back (emulator reset)" if put_back else "")
    raise ProtocolError(
        f"cannot arm: the robot is {dist:.2f} m from the start mark ({ahead:+.2f} m ahead, "
        f"{left:+.2f} m left) and turned {turned:+.0f}° (tolerance {START_TOLERANCE_M:.2f} m, "
        f"{START_TOLERANCE_DEG:.0f}°, in the goal's odom frame): {how}")


def arm_goal(link: RobotLink, scenario_name: str) -> dict | None:
    """Set the goal of a trial being armed on ``link`` (see the module doc); returns what to
    log (``goal`` in odom [m] and the ``pose`` the robot stands at). None, leaving it alone,
    on a link that is reset onto the scenario (``ResettableWorld``: SimLink) or takes no
    goal. ProtocolError if ``"odom"`` finds the robot off the start mark
    (``check_on_start_mark``) or ``"arm"`` finds it moving. The link must have fresh
    odometry (the lab checks its health first)."""
    if isinstance(link, ResettableWorld) or not isinstance(link, SettableGoal):
        return None
    scenario = make_scenario(scenario_name)  # at each arm: the study's scenario may have changed
    r = link.observe().robot
    if goal_mode(link) == "odom":
        check_on_start_mark((r.x, r.y, r.theta), put_back=isinstance(link, PutBack) and link.simulated)
        link.set_goal(scenario.robot_goal)
        return {"goal": scenario.robot_goal.tolist(), "pose": [r.x, r.y, r.theta]}
    if abs(r.v) > STILL_V or abs(r.omega) > STILL_OMEGA:
        raise ProtocolError(f"cannot arm: the robot is still moving (v {r.v:.2f} m/s, ω {r.omega:.2f} rad/s); "
                            "its goal is placed from where it stands: let it stop first")
    goal = anchored_goal(scenario.robot_goal, (r.x, r.y, r.theta))
    link.set_goal(goal)
    return {"goal": goal.tolist(), "pose": [r.x, r.y, r.theta]}
