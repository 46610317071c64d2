"""What a simulated robot knows of its world, and how its base moves: the trial's ``SimModel``.

A simulated trial used to hand the navigator the pedestrians' exact state at every
50 Hz tick, and its base realised every command exactly. ``SimModel`` says how close to
the paper's robot a trial is instead:

- ``sensing``: ``ideal`` (the exact relative geometry, every tick) or ``perception``
  (the pedestrians and walls as the robot's own perception makes them of rendered
  sensor frames). nav_core stays pure numpy and knows no sensor: the lockstep simulator
  (nav_core.sim) takes an injected ``Observer`` per trial, and robot_link provides the
  perception-in-the-loop one (robot_link.sim_sensing);
- ``base``: None (``ideal``: exact tracking) or a ``nav_core.actuation.BaseResponse``
  (``scout``: first-order lag, acceleration limits and wheel-odometry drift).

Frames: an observer reports in the odom frame, which starts on the world at the trial's
start and drifts from it with the odometry; the navigator works in it (its pose is the
odometry's, its goal fixed in odom as the robot's ``[trial] goal = odom``); the metrics
use the true world.

The tracks' error against the true pedestrians (``tracking_error``) is what the issue's
"must show" asks: position and velocity RMSE, the data's age and the track's lag, and
the share of encounter ticks with the pedestrian unseen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np

from nav_core.actuation import BaseResponse


class Sensing(StrEnum):
    """How the navigator sees the pedestrians and the walls."""

    IDEAL = "ideal"
    PERCEPTION = "perception"


class BaseKind(StrEnum):
    """How the base realises the command: ``ideal`` exactly, ``scout`` as ``BaseResponse()``."""

    IDEAL = "ideal"
    SCOUT = "scout"


@dataclass(frozen=True)
class SimModel:
    """A simulated trial's sensing and base (see the module docstring). The default is
    today's exact simulation, kept for the paper-replication runs."""

    sensing: Sensing = Sensing.IDEAL
    base: BaseResponse | None = None

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "sensing", Sensing(self.sensing))
        except ValueError:
            raise ValueError(f"sensing: expected one of {[s.value for s in Sensing]}, "
                             f"got {self.sensing!r}") from None
        if self.base is not None and not isinstance(self.base, BaseResponse):
            raise ValueError(f"base: expected a BaseResponse or None, got {type(self.base).__name__}")

    @classmethod
    def named(cls, sensing: str = "ideal", base: str = "ideal") -> SimModel:
        """From the CLI's / a sweep spec's names (``--sensing``, ``--base``)."""
        try:
            kind = BaseKind(base)
        except ValueError:
            raise ValueError(f"base: expected one of {[b.value for b in BaseKind]}, got {base!r}") from None
        return cls(sensing=sensing, base=BaseResponse() if kind is BaseKind.SCOUT else None)

    @property
    def base_name(self) -> str:
        """``ideal``, ``scout`` (the default response) or ``custom``."""
        if self.base is None:
            return BaseKind.IDEAL.value
        return BaseKind.SCOUT.value if self.base == BaseResponse() else "custom"

    @property
    def exact(self) -> bool:
        """Today's simulation: ideal sensing on an ideal base."""
        return self.sensing is Sensing.IDEAL and self.base is None

    def label(self) -> str:
        return f"sensing={self.sensing.value}, base={self.base_name}"


#: Today's exact simulation (the default everywhere).
EXACT = SimModel()


@dataclass(frozen=True, eq=False)
class Truth:
    """The world at one tick: true robot ``pose`` (x, y, θ) [m, m, rad], the pedestrians'
    ``ped_pos`` / ``ped_vel`` (N, 2) [m], [m/s] and the ``walls`` (K, 2, 2) [m], world frame;
    ``odom_pose`` (x, y, θ) what the odometry says the robot's pose is."""

    t: float
    pose: tuple[float, float, float]
    ped_pos: np.ndarray
    ped_vel: np.ndarray
    walls: np.ndarray
    odom_pose: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class Seen:
    """What the navigator gets at one tick, odom frame: ``ped_pos`` / ``ped_vel`` (M, 2)
    [m], [m/s] (M tracks: any number, unseen pedestrians absent), ``walls`` (K, 2, 2) [m],
    ``stamp`` [s] the sample time of the newest sensor frame behind the tracks."""

    ped_pos: np.ndarray
    ped_vel: np.ndarray
    walls: np.ndarray
    stamp: float


@runtime_checkable
class Observer(Protocol):
    """One trial's sensing: called once per tick, in tick order, with the world then."""

    def observe(self, truth: Truth) -> Seen: ...


def world_to_odom(truth: Truth):
    """(rotation (2, 2), offset (2,)) mapping world points p to odom: R p + o, so the
    pedestrians sit where they truly are relative to the robot, on its odom pose."""
    x, y, th = truth.pose
    xo, yo, tho = truth.odom_pose
    d = tho - th
    c, s = math.cos(d), math.sin(d)
    rot = np.array([[c, -s], [s, c]])
    return rot, np.array([xo, yo]) - rot @ np.array([x, y])


class IdealObserver:
    """Exact relative geometry every tick (``sensing = ideal``), in the odom frame: with
    exact odometry the world's own arrays (copies), bit for bit today's simulation."""

    def observe(self, truth: Truth) -> Seen:
        if truth.pose == truth.odom_pose:
            return Seen(truth.ped_pos.copy(), truth.ped_vel.copy(), truth.walls, truth.t)
        rot, off = world_to_odom(truth)
        return Seen(truth.ped_pos @ rot.T + off, truth.ped_vel @ rot.T,
                    truth.walls @ rot.T + off, truth.t)


def match_tracks(track_pos: np.ndarray, true_pos: np.ndarray, gate: float = 1.0) -> np.ndarray:
    """(N,) index of the track (rows of ``track_pos`` (M, 2)) taken for each true pedestrian
    (``true_pos`` (N, 2)), -1 where none lies within ``gate`` [m]: closest pairs first, each
    track used once (greedy; N and M are a handful)."""
    n, m = len(true_pos), len(track_pos)
    out = np.full(n, -1, dtype=np.int64)
    if n == 0 or m == 0:
        return out
    d = np.hypot(*(true_pos[:, None, :] - track_pos[None, :, :]).transpose(2, 0, 1))
    for flat in np.argsort(d, axis=None):
        j, i = divmod(int(flat), m)
        if d[j, i] > gate:
            break
        if out[j] < 0 and i not in out:
            out[j] = i
    return out


@dataclass(frozen=True)
class TrackingError:
    """Tracks against the true pedestrian over the encounter (first tick within ``radius``
    of the robot until it passes, along the start→goal axis): ``position_rmse`` [m] and
    ``velocity_rmse`` [m/s] over the seen ticks; ``data_age`` [s] mean age of the newest
    frame behind the tracks; ``lag`` [s] the time shift of the truth that best fits the
    track (least squares over 0..0.5 s); ``unseen_share`` of the encounter's ticks with no
    track on the pedestrian; ``ticks`` in the encounter."""

    position_rmse: float
    velocity_rmse: float
    data_age: float
    lag: float
    unseen_share: float
    ticks: int

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def tracking_error(result, ped: int = 0, radius: float = 8.0) -> TrackingError:
    """``TrackingError`` of pedestrian ``ped`` in a ``nav_core.sim.TrialResult`` run with an
    observer (``result.track_pos`` set); world frame."""
    if result.track_pos is None:
        raise ValueError("result: has no tracks (a trial simulated with ideal sensing)")
    t = result.t
    true = result.ped_pos[:, ped]
    rel = true - result.robot_xy
    near = np.hypot(rel[:, 0], rel[:, 1]) <= radius
    axis = result.goal - result.robot_xy[0]
    axis = axis / max(float(np.hypot(*axis)), 1e-12)
    ahead = rel @ axis > 0
    if not near.any():
        return TrackingError(math.nan, math.nan, math.nan, math.nan, math.nan, 0)
    first = int(np.argmax(near))
    behind = np.flatnonzero(~ahead[first:])
    last = first + (int(behind[0]) if len(behind) else len(t) - first)
    window = slice(first, last)
    tp, tv = result.track_pos[window, ped], result.track_vel[window, ped]
    seen = np.isfinite(tp).all(axis=1)
    if not seen.any():
        return TrackingError(math.nan, math.nan, math.nan, math.nan, 1.0, last - first)
    e_p = tp[seen] - true[window][seen]
    e_v = tv[seen] - result.ped_vel[window, ped][seen]
    ts = t[window][seen]
    lags = np.arange(0.0, 0.501, 0.01)
    cost = [np.mean((tp[seen] - np.column_stack([np.interp(ts - lag, t, true[:, c])
                                                 for c in (0, 1)])) ** 2) for lag in lags]
    return TrackingError(
        position_rmse=float(np.sqrt(np.mean((e_p ** 2).sum(axis=1)))),
        velocity_rmse=float(np.sqrt(np.mean((e_v ** 2).sum(axis=1)))),
        data_age=float(np.mean(result.track_age[window][seen])),
        lag=float(lags[int(np.argmin(cost))]),
        unseen_share=float(1.0 - seen.mean()), ticks=last - first)
