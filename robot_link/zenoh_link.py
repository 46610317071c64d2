"""ZenohLink: the real robot (Scout Mini, two ZED 2i, Livox Mid-360) over eclipse-zenoh.

Speaks ROS 2 Humble messages as CDR (robot_link.msgs) on the keys robot_link.topics
computes, so it works against a zenoh-bridge-ros2dds router or rmw_zenoh nodes with no
ROS install here.  Threads:

- zenoh callbacks (zenoh's threads): odometry and scout_status are decoded on the spot
  (tiny, latency-critical); camera and lidar payloads are only copied into a bounded
  queue.  Nothing in a callback blocks or calls user code.
- the perception worker: decodes camera/lidar payloads and feeds ``perception``.
- the heartbeat (``safety.heartbeat_hz``, 50 Hz): re-sends the last command while it
  is younger than ``safety.command_timeout`` and every watchdog is happy, else zero.
  A watchdog trip therefore reaches cmd_vel within one heartbeat period.

A malformed payload on any input is counted (``stats()``) and dropped; it never
raises into zenoh or the control loop.
"""

from __future__ import annotations

import collections
import json
import math
import threading
import time
import uuid
from typing import Callable

import numpy as np
import zenoh
from zenoh import ext as zext

from nav_core.state import RobotState
from robot_link import msgs, msgs_sensors
from robot_link.base import Health, Observation
from robot_link.perception_api import Perception
from robot_link.pose_history import PoseHistory
from robot_link.safety import Watchdog, clamp_command
from robot_link.topics import LinkConfig, key_expr, load_config

LIDAR = "lidar"


def zenoh_config(cfg: LinkConfig) -> zenoh.Config:
    """A zenoh.Config from the [zenoh] settings (see ``ZenohSettings``)."""
    z = cfg.zenoh
    try:
        conf = zenoh.Config.from_file(z.config_file) if z.config_file else zenoh.Config()
    except zenoh.ZError as exc:
        raise ValueError(f"zenoh.config_file: {z.config_file}: {exc}") from exc
    # listen is always explicit without a file: a peer would otherwise listen on every interface.
    for key, value in z.resolved().items():
        conf.insert_json5(key, json.dumps(value))
    if json.loads(conf.get_json("scouting/multicast/enabled")) is None:
        conf.insert_json5("scouting/multicast/enabled", "false")  # off unless asked for
    return conf


def open_session(cfg: LinkConfig) -> zenoh.Session:
    try:
        return zenoh.open(zenoh_config(cfg))
    except zenoh.ZError as exc:
        z = cfg.zenoh
        r = z.resolved()
        raise ConnectionError(f"zenoh: cannot open a {r.get('mode', 'configured')} session (connect "
                              f"{r.get('connect/endpoints', 'from ' + z.config_file)}, listen "
                              f"{r.get('listen/endpoints', 'from ' + z.config_file)}): {exc}") from exc


def rmw_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's per-sample attachment: int64 seq, int64 timestamp [ns], 16-byte GID.

    Serialized with zenoh-ext like rmw_zenoh_cpp (std::array -> LEB128 length + bytes):
    8 + 8 + 1 + 16 = 33 bytes.
    """
    if len(gid) != 16:
        raise ValueError(f"gid: expected 16 bytes, got {len(gid)}")
    return zext.z_serialize((zext.Int64(sequence_number), zext.Int64(source_timestamp_ns), bytes(gid))).to_bytes()


class ZenohLink:
    """RobotLink over zenoh. ``perception`` turns camera/lidar messages into pedestrians and walls."""

    def __init__(self, config: LinkConfig | None = None, *, perception: Perception,
                 goal=(0.0, 0.0), clock: Callable[[], float] = time.monotonic) -> None:
        self.config = cfg = config if config is not None else load_config()
        self.perception = perception
        self._clock = clock
        self._goal = np.asarray(goal, dtype=float).reshape(2)
        self._lock = threading.Lock()
        self._pub_lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._closed = False
        cams = tuple(c.name for c in cfg.cameras)
        self._watchdog = Watchdog(cfg.safety, perception_sources=cams + (LIDAR,))
        self._odom: tuple[msgs.OdomSample, float] | None = None
        self._history = PoseHistory()
        self._perception_lock = threading.Lock()
        self._battery: float | None = None
        self._cmd = (0.0, 0.0, -math.inf)  # v, omega, monotonic time of command()
        self._last_pub = (math.nan, math.nan, -math.inf)
        self._queue: collections.deque = collections.deque(maxlen=4 * (len(cams) + 1))
        topics = ["odom", "scout_status", LIDAR, *cams]
        self._received = dict.fromkeys(topics, 0)
        self._rejected = dict.fromkeys(topics, 0)
        self._last_error: dict[str, str] = {}
        self._dropped = 0
        self._published = 0
        self._seq = 0
        self._latency = math.nan
        self._gid = uuid.uuid4().bytes
        self._transports: set[str] = set()

        self._session = open_session(cfg)
        ros, t = cfg.ros, cfg.topics
        try:
            self._events = self._session.info.declare_transport_events_listener(self._on_transport, history=True)
            self._cmd_key = key_expr(t.cmd_vel, msgs.TWIST, ros)
            self._pub = self._session.declare_publisher(self._cmd_key, express=True, priority=zenoh.Priority.REAL_TIME)

            def sub(topic, msgtype, callback):
                return self._session.declare_subscriber(key_expr(topic, msgtype, ros, subscribe=True), callback)

            self._subs = [
                sub(t.odom, msgs.ODOMETRY, self._on_odom),
                sub(t.scout_status, msgs.SCOUT_STATUS, self._on_status),
                sub(t.lidar, msgs.POINTCLOUD2, self._enqueue(LIDAR)),
                *(sub(cfg.camera_topic(c), msgs.OBJECTS_STAMPED, self._enqueue(c)) for c in cams),
            ]
        except Exception:
            self._session.close()
            raise
        self._threads = [threading.Thread(target=self._heartbeat, name="zenoh-link-heartbeat", daemon=True),
                         threading.Thread(target=self._worker, name="zenoh-link-perception", daemon=True)]
        for th in self._threads:
            th.start()

    # ------------------------------------------------------------------ zenoh callbacks
    def _on_transport(self, event) -> None:
        zid = str(event.transport.zid)
        with self._lock:
            if event.kind == zenoh.SampleKind.PUT:
                self._transports.add(zid)
            else:
                self._transports.discard(zid)

    def _reject(self, topic: str, exc: Exception) -> None:
        with self._lock:
            self._rejected[topic] += 1
            self._last_error[topic] = str(exc)[:300]

    def _on_odom(self, sample) -> None:
        now = self._clock()
        try:
            odom = msgs.decode_odometry(sample.payload.to_bytes())
        except Exception as exc:  # never raise into zenoh's thread
            self._reject("odom", exc)
            return
        with self._lock:
            self._received["odom"] += 1
            self._odom = (odom, now)
            self._history.add(odom.stamp, now, odom.x, odom.y, odom.theta)
            self._watchdog.odom_received(now)

    def _on_status(self, sample) -> None:
        try:
            status = msgs.decode_scout_status(sample.payload.to_bytes())
        except Exception as exc:  # never raise into zenoh's thread
            self._reject("scout_status", exc)
            return
        with self._lock:
            self._received["scout_status"] += 1
            self._battery = status.battery_voltage
            self._watchdog.base_status(status.vehicle_state)
        if status.vehicle_state != msgs.VEHICLE_STATE_NORMAL:
            self._publish_gated()  # zero now rather than at the next heartbeat

    def _enqueue(self, source: str):
        def callback(sample) -> None:
            item = (source, sample.payload.to_bytes(), self._clock())
            with self._lock:
                if len(self._queue) == self._queue.maxlen:
                    self._dropped += 1
                self._queue.append(item)
                self._wake.notify()
        return callback

    # ------------------------------------------------------------------ worker
    def _worker(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                while not self._queue and not self._stop.is_set():
                    self._wake.wait(0.1)
                if self._stop.is_set():
                    return
                source, payload, arrived = self._queue.popleft()
            try:
                decode = msgs_sensors.decode_pointcloud if source == LIDAR else msgs_sensors.decode_objects
                data = decode(payload)
            except Exception as exc:  # MessageError, or a decoder bug: the worker must survive
                self._reject(source, exc)
                continue
            with self._lock:
                placed = self._history.at(data.stamp, arrived)
            if placed is None:
                continue  # no pose to place the frame with yet (the odom watchdog already stops us)
            pose, stamp = placed
            try:
                with self._perception_lock:
                    if source == LIDAR:
                        self.perception.update_lidar(self._lidar_to_base(data.points), stamp, pose)
                    else:
                        self.perception.update_cameras(source, data.position, data.velocity, data.confidence,
                                                       data.tracking_ok, data.is_person, stamp, pose)
            except Exception as exc:  # a perception bug must stop the robot, not the link
                with self._lock:  # per source: another source's success must not clear it
                    self._watchdog.set_fault(f"perception:{source}",
                                             f"perception error on {source} ({type(exc).__name__}: {exc})"[:200])
                continue
            with self._lock:
                self._received[source] += 1
                self._watchdog.set_fault(f"perception:{source}", None)
                self._watchdog.perception_received(source, arrived)

    def _lidar_to_base(self, points: np.ndarray) -> np.ndarray:
        """Apply the [lidar] mount's x, y, yaw; z stays measured from the sensor."""
        m = self.config.lidar
        if m.x == 0.0 and m.y == 0.0 and m.yaw == 0.0:
            return points
        c, s = math.cos(m.yaw), math.sin(m.yaw)
        out = points.copy()
        out[:, 0] = c * points[:, 0] - s * points[:, 1] + m.x
        out[:, 1] = s * points[:, 0] + c * points[:, 1] + m.y
        return out

    # ------------------------------------------------------------------ command path
    def _link_up_locked(self) -> bool:
        return not self._closed and not self._session.is_closed() and bool(self._transports)

    def _target_locked(self, now: float) -> tuple[float, float]:
        self._watchdog.set_link_up(self._link_up_locked())
        v, omega, t_cmd = self._cmd
        if now - t_cmd > self.config.safety.command_timeout:
            return 0.0, 0.0
        return self._watchdog.gate(v, omega, self.config.limits, now)

    def _publish(self, v: float, omega: float, now: float) -> None:
        payload = msgs.encode_twist(v, omega)
        with self._pub_lock:
            if self._session.is_closed():
                return
            kwargs = {}
            if self.config.ros.key_format == "rmw_zenoh":
                self._seq += 1
                kwargs["attachment"] = rmw_attachment(self._seq, time.time_ns(), self._gid)
            try:
                self._pub.put(payload, **kwargs)
            except zenoh.ZError:
                return  # session went away under us; link_up already says so
        with self._lock:
            self._published += 1
            self._last_pub = (v, omega, now)

    def _publish_gated(self) -> None:
        now = self._clock()
        with self._lock:
            v, omega = self._target_locked(now)
        self._publish(v, omega, now)

    def _heartbeat(self) -> None:
        period = 1.0 / self.config.safety.heartbeat_hz
        next_t = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            with self._lock:
                target = self._target_locked(now)
                last_v, last_w, last_t = self._last_pub
                due = now - last_t >= 0.9 * period or (target == (0.0, 0.0) and (last_v, last_w) != target)
            if due:
                self._publish(*target, now)
            next_t += period
            self._stop.wait(max(0.0, next_t - self._clock()))
            if self._clock() - next_t > period:
                next_t = self._clock()  # fell behind (suspended?): do not burst

    # ------------------------------------------------------------------ RobotLink
    def command(self, v: float, omega: float) -> None:
        """Clamp, remember for the heartbeat, and publish now (zero while a watchdog is tripped)."""
        now = self._clock()
        v, omega = clamp_command(v, omega, self.config.limits)
        with self._lock:
            self._cmd = (v, omega, now)
            target = self._target_locked(now)
            t_odom = -math.inf if self._odom is None else self._odom[1]
        self._publish(*target, now)
        with self._lock:  # odometry arrival -> this cmd_vel on the wire (the part this machine adds)
            self._latency = self._clock() - t_odom

    def stop(self) -> None:
        now = self._clock()
        with self._lock:
            self._cmd = (0.0, 0.0, now)
        self._publish(0.0, 0.0, now)

    def estop(self, reason: str = "console") -> None:
        """Latch an E-STOP and send zero now."""
        with self._lock:
            self._watchdog.estop(reason)
            self._cmd = (0.0, 0.0, self._clock())
        self._publish(0.0, 0.0, self._clock())

    def clear_estop(self) -> bool:
        """Release the E-STOP latch; False while the base still reports its own E-STOP."""
        with self._lock:
            return self._watchdog.clear_estop()

    def reset_perception(self) -> None:
        """Forget tracks and mapped walls: at arm, so a trial starts from what is seen then
        (no ghost track from the previous trial, no wall map drifted with the odometry
        since)."""
        with self._perception_lock:
            self.perception.reset()

    def set_goal(self, goal) -> None:
        with self._lock:
            self._goal = np.asarray(goal, dtype=float).reshape(2)

    def observe(self) -> Observation:
        now = self._clock()
        with self._lock:
            odom, goal = self._odom, self._goal.copy()
        if odom is None:
            robot, t_odom = RobotState(), -math.inf
        else:
            o = odom[0]
            robot, t_odom = RobotState(x=o.x, y=o.y, theta=o.theta, v=o.v, omega=o.omega), odom[1]
        try:
            with self._perception_lock:
                ids, pos, vel, t_peds = self.perception.pedestrians(now)
                walls, t_walls = self.perception.walls(now)
            pos = np.asarray(pos, dtype=float).reshape(-1, 2)
            vel = np.asarray(vel, dtype=float).reshape(pos.shape)
            ids = np.asarray(ids).reshape(pos.shape[0])
            walls = np.asarray(walls, dtype=float).reshape(-1, 2, 2)
            t_peds, t_walls = float(t_peds), float(t_walls)
            # A non-finite track would poison every force; it is dropped, not navigated.
            keep = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
            pos, vel, ids = pos[keep], vel[keep], ids[keep]
            walls = walls[np.isfinite(walls).all(axis=(1, 2))]
            fault = None
        except Exception as exc:  # a perception bug stops the robot (health) instead of raising
            ids, pos, vel, t_peds = np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2)), -math.inf
            walls, t_walls = np.zeros((0, 2, 2)), -math.inf
            fault = f"perception error on query ({type(exc).__name__}: {exc})"[:200]
        with self._lock:
            self._watchdog.set_fault("perception:query", fault)
        return Observation(t=now, robot=robot, ped_pos=pos, ped_vel=vel, ped_ids=ids, walls=walls, goal=goal,
                           stamp_odom=t_odom, stamp_peds=t_peds, stamp_walls=t_walls)

    def health(self) -> Health:
        now = self._clock()
        with self._lock:
            self._watchdog.set_link_up(self._link_up_locked())
            s = self._watchdog.state(now)
            battery = self._battery
        return Health(ok=s.ok, link_up=s.link_up, estop=s.estop, odom_age=s.odom_age,
                      perception_age=s.perception_age, reasons=s.reasons, battery_voltage=battery)

    def stats(self) -> dict:
        """Counters (received/rejected per input, dropped queue items, published commands),
        the last command and its publish time, and ``latency`` [s]: from the arrival of the
        newest odometry to the publication of the last ``command()``."""
        with self._lock:
            return {"received": dict(self._received), "rejected": dict(self._rejected),
                    "last_error": dict(self._last_error), "dropped": self._dropped,
                    "published": self._published, "last_command": self._last_pub[:2],
                    "last_publish_t": self._last_pub[2], "cmd_key": self._cmd_key,
                    "last_odom_arrival": -math.inf if self._odom is None else self._odom[1],
                    "latency": self._latency}

    def close(self) -> None:
        """Send zero, stop the threads and close the session (idempotent)."""
        if self._closed:
            return
        self._stop.set()
        with self._lock:
            self._wake.notify_all()
        for th in self._threads:
            th.join(timeout=2.0)
        for _ in range(3):
            self._publish(0.0, 0.0, self._clock())
        with self._lock:
            self._closed = True
        self._session.close()

    def __enter__(self) -> "ZenohLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_link(config: LinkConfig | str | None = None, *, zenoh_config_file: str | None = None,
              perception: Perception | None = None, goal=(0.0, 0.0)) -> ZenohLink:
    """The console's factory: robot.toml (path, LinkConfig or the packaged default), an
    optional zenoh config file (``--zenoh-config``), and ``robot_link.perception`` by default."""
    cfg = config if isinstance(config, LinkConfig) else load_config(config)
    if zenoh_config_file:
        cfg = cfg.with_zenoh_file(zenoh_config_file)
    if perception is None:
        from robot_link.perception import Perception as Pipeline
        from robot_link.perception.cameras import as_extrinsics

        perception = Pipeline(cameras=tuple(as_extrinsics(c) for c in cfg.cameras))
    return ZenohLink(cfg, perception=perception, goal=goal)
