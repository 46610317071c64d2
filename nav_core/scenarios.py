"""Corridor scenarios: geometry, start poses and goals of one simulated trial.

World frame ``odom`` (REP 103): the robot starts near the origin heading +x.

* ``facing`` — the paper's experiment (§V-A): a 3.2 m wide hall, robot and
  pedestrian start ~30 m apart at the same time and walk toward each other.
  Seeded jitter: robot lateral start U(−0.1, 0.1) m, pedestrian U(−0.3, 0.3) m.
* ``overtaking`` — the paper's free run (supplementary video): same hall, the
  pedestrian starts 4–5 m ahead walking the same way, slower (0.7–0.9 m/s); the robot
  keeps the default ``v_max`` = 2.0 m/s.
* ``crossing`` — a 6 m wide hall; the pedestrian waits at one wall near x = 15 m and
  starts walking across after 4–6 s, timed to cross the robot's path.  (A junction with
  side corridors or doorways measured the geometry instead: an SFM robot pushed aside
  escaped through the opening or stalled in a corner, a local minimum of the wall
  forces.)
* ``crowd`` — a 5 m wide, 40 m hall with ``n_peds`` pedestrians (default 6), about
  half walking toward the robot and the rest in its direction, started on a jittered
  grid so no two bodies overlap.

Pedestrian goals lie beyond the far end of their walk, so they keep walking through
the encounter; the robot's goal is reached within ``goal_radius``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nav_core.state import RobotState, as_points, as_segments

SCENARIOS = ("facing", "overtaking", "crossing", "crowd")
HALL_WIDTH = 3.2  # [m], the paper's corridor
WIDE_HALL = 5.0   # [m], crowd
CROSSING_HALL = 6.0  # [m]
CROWD_DEFAULT = 6
_CROWD_YS = np.arange(-1.5, 1.51, 1.0)
CROWD_MAX = 2 * 11 * len(_CROWD_YS)  # the same-direction start area holds 11 x 4 cells


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Scenario:
    """One trial's world. ``walls`` (K, 2, 2) segments [m]; ``robot_start`` (3,)
    x [m], y [m], θ [rad]; ``robot_goal`` (2,) [m]; ``ped_start``, ``ped_goal`` (N, 2) [m];
    ``duration`` time limit [s]; ``goal_radius`` [m]; ``ped_speed`` (N,) desired speeds
    [m/s] that override the participants' own, or None; ``ped_start_time`` (N,) [s]
    when each pedestrian starts walking (None: all at t = 0)."""

    name: str
    walls: np.ndarray
    robot_start: np.ndarray
    robot_goal: np.ndarray
    ped_start: np.ndarray
    ped_goal: np.ndarray
    duration: float = 60.0
    goal_radius: float = 0.5
    ped_speed: np.ndarray | None = None
    ped_start_time: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("walls", _frozen(as_segments(self.walls, "walls")))
        start = np.asarray(self.robot_start, float)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError(f"robot_start: expected finite (x, y, theta), got shape {start.shape}")
        set_("robot_start", _frozen(start))
        goal = np.asarray(self.robot_goal, float)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"robot_goal: expected a finite (2,) point, got shape {goal.shape}")
        set_("robot_goal", _frozen(goal))
        set_("ped_start", _frozen(as_points(self.ped_start, "ped_start")))
        set_("ped_goal", _frozen(as_points(self.ped_goal, "ped_goal")))
        if self.ped_goal.shape != self.ped_start.shape:
            raise ValueError(f"ped_goal: expected shape {self.ped_start.shape}, "
                             f"got {self.ped_goal.shape}")
        for name in ("duration", "goal_radius"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
            set_(name, float(value))
        if self.ped_speed is not None:
            speed = np.asarray(self.ped_speed, float).reshape(-1)
            if speed.shape != (self.n_peds,) or not np.all(speed > 0):
                raise ValueError(f"ped_speed: expected {self.n_peds} positive speeds")
            set_("ped_speed", _frozen(speed))
        if self.ped_start_time is not None:
            start_time = np.asarray(self.ped_start_time, float).reshape(-1)
            if start_time.shape != (self.n_peds,) or not np.all(np.isfinite(start_time)) \
                    or np.any(start_time < 0):
                raise ValueError(f"ped_start_time: expected {self.n_peds} finite times >= 0")
            set_("ped_start_time", _frozen(start_time))

    @property
    def n_peds(self) -> int:
        return len(self.ped_start)

    @property
    def robot_state(self) -> RobotState:
        """The robot at rest at its start pose."""
        x, y, theta = self.robot_start
        return RobotState(x=float(x), y=float(y), theta=float(theta))


def hall(x0: float, x1: float, width: float) -> np.ndarray:
    """Two long walls at y = ±width/2 from x0 to x1 (open ends), (2, 2, 2)."""
    h = width / 2
    return np.array([[[x0, -h], [x1, -h]], [[x0, h], [x1, h]]])


def _rng(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, (int, np.integer)) and not isinstance(rng, bool)):
        return np.random.default_rng(rng)
    raise ValueError(f"rng: expected a numpy Generator, an int seed or None, got {rng!r}")


def facing(rng) -> Scenario:
    y_robot = rng.uniform(-0.1, 0.1)
    y_ped = rng.uniform(-0.3, 0.3)
    return Scenario("facing", hall(-5.0, 35.0, HALL_WIDTH), (0.0, y_robot, 0.0), (30.0, 0.0),
                    [[30.0, y_ped]], [[-3.0, y_ped]], duration=60.0, goal_radius=0.5)


def overtaking(rng) -> Scenario:
    y_robot = rng.uniform(-0.1, 0.1)
    y_ped = rng.uniform(-0.3, 0.3)
    x_ped = rng.uniform(4.0, 5.0)
    speed = rng.uniform(0.7, 0.9)
    return Scenario("overtaking", hall(-5.0, 48.0, HALL_WIDTH), (0.0, y_robot, 0.0), (35.0, 0.0),
                    [[x_ped, y_ped]], [[46.0, y_ped]], duration=60.0, goal_radius=0.5,
                    ped_speed=[speed])


def crossing(rng) -> Scenario:
    # Timed so that an unimpeded robot (2 m/s) and pedestrian (1.3 m/s) meet near x_c.
    x_c = 15.0
    h = CROSSING_HALL / 2
    x_ped = x_c + rng.uniform(-0.5, 0.5)
    return Scenario("crossing", hall(-5.0, 35.0, CROSSING_HALL),
                    (0.0, rng.uniform(-0.1, 0.1), 0.0), (30.0, 0.0),
                    [[x_ped, -h + 0.4]], [[x_ped, h - 0.4]], duration=60.0, goal_radius=0.5,
                    ped_start_time=[rng.uniform(4.0, 6.0)])


def crowd(rng, n_peds: int) -> Scenario:
    if n_peds > CROWD_MAX:
        raise ValueError(f"n_peds: at most {CROWD_MAX} fit in the crowd hall, got {n_peds}")
    n_toward = (n_peds + 1) // 2
    n_along = n_peds - n_toward

    def place(n: int, x_lo: float, x_hi: float) -> np.ndarray:
        # Jittered grid: 1 m cells, ±0.2 m jitter keeps every pair ≥ 0.6 m apart.
        xs = np.arange(x_lo, x_hi + 1e-9, 1.0)
        cells = np.stack(np.meshgrid(xs, _CROWD_YS, indexing="ij"), axis=-1).reshape(-1, 2)
        pick = cells[rng.choice(len(cells), size=n, replace=False)]
        return pick + rng.uniform(-0.2, 0.2, size=pick.shape)

    toward = place(n_toward, 18.0, 36.0)
    along = place(n_along, 4.0, 14.0)
    start = np.concatenate([toward, along])
    goal = np.concatenate([np.column_stack([np.full(n_toward, -4.0), toward[:, 1]]),
                           np.column_stack([np.full(n_along, 44.0), along[:, 1]])])
    return Scenario("crowd", hall(-6.0, 46.0, WIDE_HALL), (0.0, rng.uniform(-0.1, 0.1), 0.0),
                    (36.0, 0.0), start, goal, duration=80.0, goal_radius=0.5)


def make_scenario(name: str, rng=None, n_peds: int | None = None) -> Scenario:
    """Build scenario ``name`` (one of ``SCENARIOS``) with jitter drawn from ``rng``
    (a Generator, an int seed, or None for seed 0 — deterministic either way).

    ``n_peds`` applies to ``crowd`` (default 6); the other scenarios have one pedestrian.
    """
    if name not in SCENARIOS:
        raise ValueError(f"scenario: unknown scenario {name!r}; expected one of {SCENARIOS}")
    rng = _rng(0 if rng is None else rng)
    if name == "crowd":
        n = CROWD_DEFAULT if n_peds is None else n_peds
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_peds: must be an integer >= 1, got {n_peds!r}")
        return crowd(rng, int(n))
    if n_peds not in (None, 1):
        raise ValueError(f"n_peds: scenario {name!r} has exactly 1 pedestrian, got {n_peds!r}")
    return {"facing": facing, "overtaking": overtaking, "crossing": crossing}[name](rng)
