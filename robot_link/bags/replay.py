"""A bag's messages through the robot's own perception, sampled as the control loop samples.

On the robot, perception is fed each camera and lidar payload as it arrives, odometry places
each frame at its sample time (robot_link.perception.ingest), and the control loop asks for
the tracked pedestrians and the walls once per odometry sample. Replaying a bag does the
same in log-time order, one sample per odometry message taken after every message logged at
that same instant (the loop on the robot had them too), so a bag recorded on the robot
scores what the robot saw. With a recorded ``tracks`` topic (ZED objects already in the
odom frame) perception is skipped and those tracks are used as they are.

Pedestrian columns are aligned by track id (column 0: the track seen longest, the one the
metrics' passing refers to), not by position in each answer: a track that drops out and
comes back under its own id stays in its column.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from robot_link.bags.reader import BagMessages, Role
from robot_link.config import LinkConfig
from robot_link.perception.ingest import LIDAR, SensorIngest
from robot_link.perception.pipeline import pipeline_for
from robot_link.ros import msgs, msgs_sensors


@dataclass(frozen=True)
class Samples:
    """One row per odometry message. ``t`` (T,) log time [s]; ``robot`` (T, 5) x, y, θ, v, ω
    in odom; ``cmd`` (T, 2) the last cmd_vel logged by then (NaN before the first);
    ``ped_xy``, ``ped_vel`` (T, N, 2) the tracked pedestrians by id (NaN: not tracked);
    ``ped_ids`` (N,); ``walls`` list of (K, 2, 2) the wall map at each sample."""

    t: np.ndarray
    robot: np.ndarray
    cmd: np.ndarray
    ped_xy: np.ndarray
    ped_vel: np.ndarray
    ped_ids: np.ndarray
    walls: list[np.ndarray]


@dataclass
class Diagnostics:
    """What each topic delivered: ``times`` log times per topic name, ``rejected`` malformed
    messages per topic (with the first reason), ``unplaced`` sensor frames before odometry."""

    times: dict[str, list[float]] = field(default_factory=dict)
    rejected: Counter = field(default_factory=Counter)
    reasons: dict[str, str] = field(default_factory=dict)
    unplaced: Counter = field(default_factory=Counter)

    def reject(self, topic: str, reason: str) -> None:
        self.rejected[topic] += 1
        self.reasons.setdefault(topic, reason[:200])


class _RecordedTracks:
    """The perception interface over a recorded tracks topic: the newest frame's objects."""

    def __init__(self) -> None:
        self.ids = np.zeros(0, np.int64)
        self.pos = self.vel = np.zeros((0, 2))
        self.stamp = -math.inf

    def take(self, objs: msgs_sensors.CameraObjects, t: float) -> None:
        keep = objs.is_person & objs.tracking_ok
        self.ids = np.asarray(objs.label_id, np.int64)[keep]
        self.pos = np.asarray(objs.position, float)[keep, :2]
        self.vel = np.asarray(objs.velocity, float)[keep, :2]
        self.stamp = t

    def pedestrians(self, now: float):
        return self.ids, self.pos, self.vel, self.stamp

    def walls(self, now: float):
        return np.zeros((0, 2, 2)), -math.inf


def replay(bag: BagMessages, cfg: LinkConfig) -> tuple[Samples, Diagnostics]:
    """Feed ``bag``'s messages in log-time order and sample at each odometry message."""
    recorded = any(m.topic.role == Role.TRACKS for m in bag.messages)
    tracks = _RecordedTracks() if recorded else None
    ingest = None if recorded else SensorIngest(pipeline_for(cfg), cfg.lidar)
    source = tracks if tracks is not None else ingest.perception
    diag = Diagnostics(times={name: [] for name in bag.counts})
    rows_t: list[float] = []
    rows_robot: list[tuple] = []
    rows_cmd: list[tuple] = []
    rows_peds: list[tuple] = []
    rows_walls: list[np.ndarray] = []
    cmd = (math.nan, math.nan)
    pending = None  # the odometry sample waiting for the rest of its instant

    def sample(odom) -> None:
        t, o = odom
        ids, pos, vel, _ = source.pedestrians(t)
        walls, _ = source.walls(t)
        rows_t.append(t)
        rows_robot.append((o.x, o.y, o.theta, o.v, o.omega))
        rows_cmd.append(cmd)
        rows_peds.append((np.asarray(ids).reshape(-1), np.asarray(pos, float).reshape(-1, 2),
                          np.asarray(vel, float).reshape(-1, 2)))
        rows_walls.append(np.asarray(walls, float).reshape(-1, 2, 2))

    for m in bag.messages:
        if pending is not None and m.t > pending[0]:
            sample(pending)
            pending = None
        name, role = m.topic.name, m.topic.role
        diag.times[name].append(m.t)
        try:
            if role == Role.ODOM:
                o = msgs.decode_odometry(m.payload)
                if ingest is not None:
                    ingest.odom(o.stamp, m.t, o.x, o.y, o.theta)
                if pending is not None:
                    sample(pending)
                pending = (m.t, o)
            elif role == Role.CMD_VEL:
                cmd = msgs.decode_twist(m.payload)
            elif role == Role.STATUS:
                msgs.decode_scout_status(m.payload)
            elif role == Role.TRACKS:
                tracks.take(msgs_sensors.decode_objects(m.payload), m.t)
            elif role in (Role.CAMERA, Role.LIDAR) and ingest is not None:
                out = ingest.frame(LIDAR if role == Role.LIDAR else m.topic.source, m.payload, m.t)
                if out.kind == "rejected":
                    diag.reject(name, out.message)
                elif out.kind == "unplaced":
                    diag.unplaced[name] += 1
                elif out.kind == "fault":
                    raise RuntimeError(out.message)
        except msgs.MessageError as exc:
            diag.reject(name, str(exc))
    if pending is not None:
        sample(pending)
    return _columns(rows_t, rows_robot, rows_cmd, rows_peds, rows_walls), diag


def _columns(rows_t, rows_robot, rows_cmd, rows_peds, rows_walls) -> Samples:
    seen = Counter(int(i) for ids, _, _ in rows_peds for i in ids)
    order = [i for i, _ in sorted(seen.items(), key=lambda kv: (-kv[1], kv[0]))]
    col = {i: c for c, i in enumerate(order)}
    n_t, n = len(rows_t), max(len(order), 1)
    xy, vel = np.full((n_t, n, 2), np.nan), np.full((n_t, n, 2), np.nan)
    for r, (ids, pos, v) in enumerate(rows_peds):
        for i, p, u in zip(ids, pos, v):
            if np.isfinite(p).all() and np.isfinite(u).all():
                xy[r, col[int(i)]], vel[r, col[int(i)]] = p, u
    return Samples(t=np.asarray(rows_t, float), robot=np.asarray(rows_robot, float).reshape(-1, 5),
                   cmd=np.asarray(rows_cmd, float).reshape(-1, 2), ped_xy=xy, ped_vel=vel,
                   ped_ids=np.asarray(order, np.int64), walls=rows_walls)
