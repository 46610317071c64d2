"""An emulated trial recorded as a rosbag2 bag, in lockstep, with the metrics it had live.

What a lab's recorder would capture on the robot: the emulator (robot_link.emulator.core:
the Scout Mini, both ZED 2i and the Mid-360, rendering the same simulated world as
``pedsafe emulate``) publishes its messages each 20 ms tick; perception (the robot's own
pipeline, fed as robot_link.zenoh.link feeds it) tracks the pedestrians; the navigator
commands the base. Each message is written with its tick's time as log time, cmd_vel
included, so the bag holds every sensor topic the robot has. No zenoh in between: the same
seed gives the same bag. ``LiveTrial`` keeps what the trial looked like while it ran (the
robot's odometry and the tracked pedestrians at each tick, as the console's series has them,
and the ground truth), to check a scorer of the bag against.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nav_core.navigator import navigate
from nav_core.params import Variant, params_for
from nav_core.state import RobotState
from robot_link.bags.reader import Role
from robot_link.config import LinkConfig, load_config
from robot_link.emulator.core import EmulatorCore
from robot_link.perception.ingest import LIDAR, SensorIngest
from robot_link.perception.pipeline import pipeline_for
from robot_link.ros import msgs
from robot_link.safety import Limits, clamp_command

# Log times start here [ns] (2026-01-01T00:00:00Z), as a recorder's wall clock would.
EPOCH_NS = 1_767_225_600_000_000_000


@dataclass(frozen=True)
class LiveTrial:
    """The trial as it ran: per tick ``t`` (T,) [s] since the first tick, ``robot`` (T, 5)
    odometry x, y, θ, v, ω; ``tracks`` (T, N, 2) and ``track_vel`` (T, N, 2) the tracked
    pedestrians (NaN-padded, by position in perception's answer, as the console's series);
    ``truth_ped`` (T, P, 2) the emulator's true pedestrians; ``start``, ``goal`` (2,);
    ``walls`` (K, 2, 2) the true walls; ``end_reason`` "goal" or "timeout"."""

    t: np.ndarray
    robot: np.ndarray
    tracks: np.ndarray
    track_vel: np.ndarray
    truth_ped: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    walls: np.ndarray
    end_reason: str
    t0: float  # the first tick [s] since the bag's first message


def _pad(rows: list[np.ndarray]) -> np.ndarray:
    n = max([r.shape[0] for r in rows] + [1])
    out = np.full((len(rows), n, 2), np.nan)
    for i, r in enumerate(rows):
        out[i, : r.shape[0]] = r
    return out


def record_trial(paths: list[tuple[str | Path, str]], *, variant: str = "SFM", scenario: str = "facing",
                 seed: int = 0, config: LinkConfig | None = None, timeout_s: float = 30.0,
                 idle_s: float = 1.0, goal_radius: float = 0.5, markers: str | None = None) -> LiveTrial:
    """Run one emulated trial and write it to each ``(path, storage)`` of ``paths``
    (``storage``: ``"sqlite3"`` or ``"mcap"``; the same messages in each). ``idle_s`` [s] of
    zero commands before the trial (the robot standing at the start mark) and after it.
    ``markers``: also write a std_msgs/String topic of that name with ``"start"`` and
    ``"end"`` at the trial's first and last tick."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    cfg = config if config is not None else load_config()
    core = EmulatorCore(cfg, scenario=scenario, seed=seed)
    ingest = SensorIngest(pipeline_for(cfg), cfg.lidar)
    params, var = params_for(Variant(variant)), Variant(variant)
    limits = cfg.limits if isinstance(cfg.limits, Limits) else Limits()
    dt = core.params.dt
    topic_of = {core.keys["odom"]: (cfg.topics.odom, msgs.ODOMETRY),
                core.keys["scout_status"]: (cfg.topics.scout_status, msgs.SCOUT_STATUS),
                core.keys["lidar"]: (cfg.topics.lidar, msgs.POINTCLOUD2)}
    source_of = {core.keys["lidar"]: LIDAR}
    for cam in cfg.cameras:
        topic_of[core.keys[cam.name]] = (cfg.camera_topic(cam), msgs.OBJECTS_STAMPED)
        source_of[core.keys[cam.name]] = cam.name
    writers, conns = [], []
    store = msgs.typestore()
    for path, storage in paths:
        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        w = Writer(Path(path), version=8, storage_plugin=plugin)
        w.open()
        c = {name: w.add_connection(name, typ, typestore=store) for name, typ in
             [*topic_of.values(), (cfg.topics.cmd_vel, msgs.TWIST)]}
        if markers:
            c[markers] = w.add_connection(markers, "std_msgs/msg/String", typestore=store)
        writers.append(w)
        conns.append(c)

    def write(topic: str, now: float, payload: bytes) -> None:
        stamp = EPOCH_NS + int(round(now * 1e9))
        for w, c in zip(writers, conns):
            w.write(c[topic], stamp, payload)

    def marker(now: float, text: str) -> None:
        if markers:
            write(markers, now, msgs.encode_any("std_msgs/msg/String", data=text))

    start, goal, walls = core.scenario.robot_start[:2].copy(), core.world.goal.copy(), core.world.walls.copy()
    rows_t, rows_robot, rows_tracks, rows_vel, rows_truth = [], [], [], [], []
    odom = None
    now, t_trial, running, end_reason, idle_after = 0.0, None, False, "timeout", None
    try:
        for k in range(int((timeout_s + 2 * idle_s) / dt) + 2):
            now = k * dt
            for key, payload in core.tick(now):
                topic = topic_of[key][0]
                write(topic, now, payload)
                if key == core.keys["odom"]:
                    odom = msgs.decode_odometry(payload)
                    ingest.odom(odom.stamp, now, odom.x, odom.y, odom.theta)
                elif key in source_of:
                    ingest.frame(source_of[key], payload, now)
            v = omega = 0.0
            if idle_after is None and now >= idle_s and odom is not None:
                if not running:
                    running, t_trial = True, now
                    marker(now, "start")
                ids, pos, vel, _ = ingest.perception.pedestrians(now)
                pos, vel = np.asarray(pos, float).reshape(-1, 2), np.asarray(vel, float).reshape(-1, 2)
                w_segs, _ = ingest.perception.walls(now)
                state = RobotState(x=odom.x, y=odom.y, theta=odom.theta, v=odom.v, omega=odom.omega)
                nav = navigate(state, pos, vel, np.asarray(w_segs, float).reshape(-1, 2, 2), goal, params, var, dt=dt)
                v, omega = clamp_command(nav.v_cmd, nav.omega_cmd, limits)
                truth = core.world
                rows_t.append(now)
                rows_robot.append((odom.x, odom.y, odom.theta, odom.v, odom.omega))
                rows_tracks.append(pos)
                rows_vel.append(vel)
                rows_truth.append(np.asarray(truth.ped_pos, float).reshape(-1, 2).copy())
                at_goal = float(np.hypot(odom.x - goal[0], odom.y - goal[1])) <= goal_radius
                if at_goal or now - t_trial >= timeout_s:
                    end_reason = "goal" if at_goal else "timeout"
                    idle_after = now
                    v = omega = 0.0
                    marker(now, "end")
            payload = msgs.encode_twist(v, omega)
            write(cfg.topics.cmd_vel, now, payload)
            core.command(payload, now)
            if idle_after is not None and now - idle_after >= idle_s:
                break
    finally:
        for w in writers:
            w.close()
    t = np.asarray(rows_t, float)
    return LiveTrial(t=t - t[0], robot=np.asarray(rows_robot, float), tracks=_pad(rows_tracks),
                     track_vel=_pad(rows_vel), truth_ped=np.stack(rows_truth), start=start, goal=goal,
                     walls=walls, end_reason=end_reason, t0=rows_t[0])


__all__ = ["EPOCH_NS", "LiveTrial", "Role", "record_trial"]
