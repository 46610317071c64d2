"""ZenohLink: the real robot (Scout Mini, two ZED 2i, Livox Mid-360) over eclipse-zenoh.

Speaks ROS 2 Humble messages as CDR (robot_link.ros.msgs) on the keys robot_link.config
computes (the session itself: robot_link.zenoh.session), so it works against a
zenoh-bridge-ros2dds router or rmw_zenoh nodes with no ROS install here.  Threads:

- zenoh callbacks (zenoh's threads): odometry and scout_status are decoded on the spot
  (tiny, latency-critical); camera and lidar payloads are only copied to the perception
  runner's bounded queue.  Nothing in a callback blocks or calls user code.
- the perception runner (``robot_link.perception.runner``): decodes camera/lidar payloads
  and feeds ``perception``, in a child process by default (robot.toml ``[perception]
  process``) so that lidar processing never holds this process's GIL, else in a thread.
- the heartbeat (``safety.heartbeat_hz``, 50 Hz): re-sends the last command while it
  is younger than ``safety.command_timeout`` and every watchdog is happy, else zero.
  A watchdog trip therefore reaches cmd_vel within one heartbeat period.

zenoh's network threads, the odometry and scout_status callbacks and the heartbeat run
at robot.toml ``[realtime] priority`` (SCHED_FIFO, ``robot_link.realtime``), and so do
the control loop's threads (``promote_thread``): they are the sensor-to-command path.

A malformed payload on any input is counted (``stats()``) and dropped; it never
raises into zenoh or the control loop.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
import warnings
from collections.abc import Callable

import numpy as np
import zenoh

from nav_core.state import RobotState
from robot_link.base import Health, Observation
from robot_link.config import LinkConfig, input_keys, key_expr, load_config
from robot_link.emulator.presence import EmulatorPresence
from robot_link.perception.api import Perception
from robot_link.perception.ingest import LIDAR, Outcome
from robot_link.perception.process import ProcessRunner
from robot_link.perception.runner import PerceptionRunner, ThreadRunner
from robot_link.realtime import RealtimeReport, promote_current, promote_named
from robot_link.ros import msgs
from robot_link.safety import Watchdog, clamp_command
from robot_link.zenoh.latency import LatencyWindow
from robot_link.zenoh.session import open_session, rmw_attachment

LATENCY_WINDOW = 500  # commands (10 s at 50 Hz) behind the latency percentiles in stats()


class ZenohLink:
    """RobotLink over zenoh. ``perception`` turns camera/lidar messages into pedestrians and
    walls; with ``config.perception.process`` it is pickled into the perception process."""

    def __init__(self, config: LinkConfig | None = None, *, perception: Perception,
                 goal=(0.0, 0.0), clock: Callable[[], float] = time.monotonic) -> None:
        self.config = cfg = config if config is not None else load_config()
        self._clock = clock
        self._goal = np.asarray(goal, dtype=float).reshape(2)
        self._lock = threading.Lock()
        self._odom_arrived = threading.Condition(self._lock)
        self._pub_lock = threading.Lock()
        self._stop = threading.Event()
        self._closed = False
        cams = tuple(c.name for c in cfg.cameras)
        self._watchdog = Watchdog(cfg.safety, perception_sources=cams + (LIDAR,))
        self._odom: tuple[msgs.OdomSample, float] | None = None
        self._latencies = LatencyWindow(LATENCY_WINDOW)
        self._battery: float | None = None
        self._cmd = (0.0, 0.0, -math.inf)  # v, omega, monotonic time of command()
        self._last_pub = (math.nan, math.nan, -math.inf)
        topics = ["odom", "scout_status", LIDAR, *cams]
        self._arrived = dict.fromkeys(topics, 0)  # samples on the key, before any decoding
        self._received = dict.fromkeys(topics, 0)
        self._rejected = dict.fromkeys(topics, 0)
        self._unplaced = dict.fromkeys(topics, 0)  # sensor frames before any odometry placed them
        self._last_error: dict[str, str] = {}
        self._published = 0
        self._seq = 0
        self._latency = math.nan
        self._gid = uuid.uuid4().bytes
        self._transports: set[str] = set()
        self.realtime = RealtimeReport(cfg.realtime.priority)  # what runs at real-time priority
        self._promoted: set[str] = set()  # callbacks whose thread was promoted

        self._session = open_session(cfg)
        ros, t = cfg.ros, cfg.topics
        self._runner: PerceptionRunner | None = None
        try:
            queue_len = 4 * (len(cams) + 1)
            self._runner = (ProcessRunner(perception, cfg.lidar, self._on_outcome, queue_len, nice=cfg.perception.nice)
                            if cfg.perception.process else
                            ThreadRunner(perception, cfg.lidar, self._on_outcome, queue_len))
            self._events = self._session.info.declare_transport_events_listener(self._on_transport, history=True)
            self._emulator = EmulatorPresence(self._session)
            self._cmd_key = key_expr(t.cmd_vel, msgs.TWIST, ros)
            self._pub = self._session.declare_publisher(self._cmd_key, express=True, priority=zenoh.Priority.REAL_TIME)

            self.keys = input_keys(cfg, subscribe=True)
            callbacks = {"odom": self._on_odom, "scout_status": self._on_status,
                         **{name: self._enqueue(name) for name in (LIDAR, *cams)}}
            self._subs = [self._session.declare_subscriber(self.keys[name], callbacks[name]) for name in topics]
            promote_named(cfg.realtime.priority, report=self.realtime)
            # Perception real-time only once the path is: a path left ordinary (refused, e.g. an
            # rtprio limit below its priority) must not be preempted by perception either.
            if isinstance(self._runner, ProcessRunner) and cfg.perception_priority and self.realtime.refused is None:
                self.realtime.add(f"perception process (priority {cfg.perception_priority})",
                                  self._runner.promote(cfg.perception_priority))
        except BaseException:  # Ctrl-C while opening too: no session or perception process left behind
            if self._runner is not None:
                self._runner.close()
            self._session.close()
            raise
        self._heartbeat_thread = threading.Thread(target=self._heartbeat, name="zenoh-link-heartbeat", daemon=True)
        self._heartbeat_thread.start()

    # ------------------------------------------------------------------ zenoh callbacks
    def _on_transport(self, event) -> None:
        zid = str(event.transport.zid)
        with self._lock:
            if event.kind == zenoh.SampleKind.PUT:
                self._transports.add(zid)
            else:
                self._transports.discard(zid)

    def _reject(self, topic: str, exc: Exception) -> None:
        """A malformed odom/scout_status (sensor payloads are judged by the runner)."""
        with self._lock:
            self._arrived[topic] += 1
            self._rejected[topic] += 1
            self._last_error[topic] = str(exc)[:300]

    def _promote_callback(self, topic: str) -> None:
        """On a callback's first call: its thread (zenoh-python's, one per subscriber) joins
        the real-time path."""
        if topic not in self._promoted:
            self._promoted.add(topic)
            self.promote_thread(f"{topic} callback")

    def _decode(self, topic: str, sample, decode):
        """``decode`` of a sample's payload on zenoh's callback thread (promoted on its first
        call); None when it is malformed (counted, its error kept): never raise into zenoh's
        thread."""
        self._promote_callback(topic)
        try:
            return decode(sample.payload.to_bytes())
        except Exception as exc:
            self._reject(topic, exc)
            return None

    def _on_odom(self, sample) -> None:
        now = self._clock()
        odom = self._decode("odom", sample, msgs.decode_odometry)
        if odom is None:
            return
        with self._lock:
            self._arrived["odom"] += 1
            self._received["odom"] += 1
            self._latencies.odom(odom.stamp, now)
            self._odom = (odom, now)
            self._watchdog.odom_received(now)
            self._odom_arrived.notify_all()
        self._runner.odom(odom.stamp, now, odom.x, odom.y, odom.theta)

    def _on_status(self, sample) -> None:
        status = self._decode("scout_status", sample, msgs.decode_scout_status)
        if status is None:
            return
        with self._lock:
            self._arrived["scout_status"] += 1
            self._received["scout_status"] += 1
            self._battery = status.battery_voltage
            self._watchdog.base_status(status.vehicle_state)
        if status.vehicle_state != msgs.VEHICLE_STATE_NORMAL:
            self._publish()  # zero now rather than at the next heartbeat

    def _enqueue(self, source: str):
        def callback(sample) -> None:
            with self._lock:
                self._arrived[source] += 1
            self._runner.submit(source, sample.payload.to_bytes(), self._clock())
        return callback

    def _on_outcome(self, outcome: Outcome) -> None:
        """A payload's fate, from the perception runner's thread."""
        source, fault_key = outcome.source, f"perception:{outcome.source}"
        with self._lock:
            if outcome.kind == "rejected":
                self._rejected[source] += 1
                self._last_error[source] = outcome.message
            elif outcome.kind == "unplaced":
                self._unplaced[source] += 1
            elif outcome.kind == "fault":  # per source: another source's success must not clear it
                self._watchdog.set_fault(fault_key, outcome.message)
            elif outcome.kind == "ok":
                self._received[source] += 1
                self._watchdog.set_fault(fault_key, None)
                self._watchdog.perception_received(source, outcome.arrived)

    # ------------------------------------------------------------------ command path
    def _link_up_locked(self) -> bool:
        return not self._closed and not self._session.is_closed() and bool(self._transports)

    def _target_locked(self, now: float) -> tuple[float, float]:
        self._watchdog.set_link_up(self._link_up_locked())
        v, omega, t_cmd = self._cmd
        if now - t_cmd > self.config.safety.command_timeout:
            return 0.0, 0.0
        return self._watchdog.gate(v, omega, self.config.limits, now)

    def _publish(self, heartbeat: bool = False) -> None:
        """Put the gated command (``_target_locked``) on cmd_vel now; a ``heartbeat`` only
        when the last put is getting old, or to turn it into a zero.

        The target is computed under the publisher's lock, so commands go out in the order
        they were decided: a heartbeat that read the previous command can never put it
        after a newer one, nor after an E-STOP's zero."""
        with self._pub_lock:
            now = self._clock()
            with self._lock:
                v, omega = self._target_locked(now)
                if heartbeat:
                    last_v, last_w, last_t = self._last_pub
                    if not (now - last_t >= 0.9 / self.config.safety.heartbeat_hz
                            or ((v, omega) == (0.0, 0.0) and (last_v, last_w) != (v, omega))):
                        return
            if self._session.is_closed():
                return
            kwargs = {}
            if self.config.ros.key_format == "rmw_zenoh":
                self._seq += 1
                kwargs["attachment"] = rmw_attachment(self._seq, time.time_ns(), self._gid)
            try:
                self._pub.put(msgs.encode_twist(v, omega), **kwargs)
            except zenoh.ZError:
                return  # session went away under us; link_up already says so
            with self._lock:
                self._published += 1
                self._last_pub = (v, omega, now)

    def _heartbeat(self) -> None:
        """Every heartbeat period, and also just after an input goes stale (its watchdog's
        threshold: ``Watchdog.next_stale``), so that zero goes out at the threshold and not
        up to a period after it."""
        self.promote_thread()
        period = 1.0 / self.config.safety.heartbeat_hz
        next_t = self._clock()
        while not self._stop.is_set():
            self._publish(heartbeat=True)
            now = self._clock()
            if now >= next_t:
                next_t += period
            with self._lock:
                stale_at = self._watchdog.next_stale(now) + 1e-4  # just past the threshold
            self._stop.wait(max(0.0, min(next_t, stale_at) - self._clock()))
            if self._clock() - next_t > period:
                next_t = self._clock()  # fell behind (suspended?): do not burst

    # ------------------------------------------------------------------ RobotLink
    def command(self, v: float, omega: float) -> None:
        """Clamp, remember for the heartbeat, and publish now (zero while a watchdog is tripped)."""
        v, omega = clamp_command(v, omega, self.config.limits)
        with self._lock:
            self._cmd = (v, omega, self._clock())
            t_odom = -math.inf if self._odom is None else self._odom[1]
        self._publish()
        with self._lock:  # odometry arrival -> this cmd_vel on the wire (the part this machine adds)
            done = self._clock()
            self._latency = done - t_odom
        self._latencies.commanded(done)

    def stop(self) -> None:
        with self._lock:
            self._cmd = (0.0, 0.0, self._clock())
        self._publish()

    def estop(self, reason: str = "console") -> None:
        """Latch an E-STOP and send zero now."""
        with self._lock:
            self._watchdog.estop(reason)
            self._cmd = (0.0, 0.0, self._clock())
        self._publish()

    def clear_estop(self) -> bool:
        """Release the E-STOP latch; False while the base still reports its own E-STOP."""
        with self._lock:
            return self._watchdog.clear_estop()

    def promote_thread(self, name: str | None = None) -> str | None:
        """Put the calling thread on robot.toml ``[realtime] priority`` (SCHED_FIFO); None if
        done or off, else why not (also in ``stats()["realtime"]``)."""
        return promote_current(self.config.realtime.priority, self.realtime, name)

    def reset_perception(self) -> None:
        """Forget tracks and mapped walls: at arm, so a trial starts from what is seen then
        (no ghost track from the previous trial, no wall map drifted with the odometry
        since). RuntimeError with the reason if perception did not confirm it."""
        self._runner.reset()

    @property
    def simulated(self) -> bool:
        """True while ``pedsafe emulate`` is on the other end (its liveliness token is alive):
        the console reads it at each arm, to label the trial."""
        return self._emulator.alive

    def put_back(self, scenario: str) -> dict:
        """The emulator's reset query (robot_link.base.PutBack); refused on a real robot."""
        if not self.simulated:
            raise RuntimeError("only the emulator can be put back: drive the real robot back by teleop")
        # The emulator's side of the link, imported only when it is there.
        from robot_link.emulator.node import control

        return control(self._session, "reset", scenario=scenario)

    def set_goal(self, goal) -> None:
        """Where the robot heads, in the odom frame (the console sets it at each arm)."""
        with self._lock:
            self._goal = np.asarray(goal, dtype=float).reshape(2)

    def observe(self) -> Observation:
        now = self._clock()
        with self._lock:
            odom, goal = self._odom, self._goal.copy()
            if odom is not None:
                self._latencies.observed(odom[0].stamp, odom[1])
        if odom is None:
            robot, t_odom = RobotState(), -math.inf
        else:
            o = odom[0]
            robot, t_odom = RobotState(x=o.x, y=o.y, theta=o.theta, v=o.v, omega=o.omega), odom[1]
        try:
            ids, pos, vel, t_peds = self._runner.pedestrians(now)
            walls, t_walls = self._runner.walls(now)
            pos = np.asarray(pos, dtype=float).reshape(-1, 2)
            vel = np.asarray(vel, dtype=float).reshape(pos.shape)
            ids = np.asarray(ids).reshape(pos.shape[0])
            walls = np.asarray(walls, dtype=float).reshape(-1, 2, 2)
            t_peds, t_walls = float(t_peds), float(t_walls)
            # A non-finite track would poison every force; it is dropped, not navigated.
            # (One check for the usual all-finite case: this is on the path to the command.)
            if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
                keep = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
                pos, vel, ids = pos[keep], vel[keep], ids[keep]
            if not np.isfinite(walls).all():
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
        running = self._runner.alive
        with self._lock:
            self._watchdog.set_link_up(self._link_up_locked())
            self._watchdog.set_fault("perception:runner", None if running else "perception stopped running")
            s = self._watchdog.state(now)
            battery = self._battery
        return Health(ok=s.ok, link_up=s.link_up, estop=s.estop, odom_age=s.odom_age,
                      perception_age=s.perception_age, reasons=s.reasons, battery_voltage=battery,
                      estop_reason=s.estop_reason)

    def stats(self) -> dict:
        """Counters per input (``arrived`` on its key, ``received``: decoded, and for sensors taken
        by perception; ``rejected``: malformed; ``unplaced``: sensor frames before odometry),
        the subscribed ``keys``, dropped queue items, published commands,
        ``alive`` (the heartbeat and perception still run), the sensor-to-command latency
        (``latency()``), ``realtime`` (the priority, the threads at it, why any was refused),
        the last command and its publish time, and ``latency`` [s]: from the arrival of the
        newest odometry to the publication of the last ``command()``."""
        with self._lock:
            stats = {"arrived": dict(self._arrived), "received": dict(self._received),
                     "rejected": dict(self._rejected), "unplaced": dict(self._unplaced), "keys": dict(self.keys),
                     "last_error": dict(self._last_error), "dropped": self._runner.dropped,
                     "alive": self._heartbeat_thread.is_alive() and self._runner.alive,
                     "published": self._published, "last_command": self._last_pub[:2],
                     "last_publish_t": self._last_pub[2], "cmd_key": self._cmd_key,
                     "last_odom_arrival": -math.inf if self._odom is None else self._odom[1],
                     "latency": self._latency, "realtime": self.realtime.as_dict()}
        return {**stats, **self.latency()}

    def latency(self, since: float = -math.inf) -> dict:
        """Sensor-to-command latency of the last ``LATENCY_WINDOW`` commands [ms], of those
        published at ``since`` or later (the link's clock [s], ``time.monotonic`` by default)
        (``robot_link.zenoh.latency``; ``stamp_lags`` the raw figures [s])."""
        return self._latencies.summary(since)

    def stamp_lags(self) -> np.ndarray:
        """Per command: publish time minus its odometry's header stamp [s] (the latency minus
        the robot clock's offset from ours)."""
        return self._latencies.stamp_lags()

    def wait_for_odometry(self, newer_than: float, timeout: float) -> float:
        """Block until odometry that arrived after ``newer_than`` [s, monotonic] is here, or
        ``timeout`` [s] passed; the newest odometry's arrival time (-inf: none yet). The
        control loop ticks on it, so a command follows each sample at once."""
        with self._odom_arrived:
            self._odom_arrived.wait_for(
                lambda: self._odom is not None and self._odom[1] > newer_than or self._closed, timeout)
            return -math.inf if self._odom is None else self._odom[1]

    def close(self) -> None:
        """Send zero, stop the threads and close the session (idempotent)."""
        if self._closed:
            return
        self._stop.set()
        self._heartbeat_thread.join(timeout=2.0)
        with self._lock:
            self._closed = True  # the link is down from here: whatever command() does, zero goes out
            self._odom_arrived.notify_all()
        for _ in range(3):
            self._publish()
        try:
            # With the peer gone silent (a cable pulled, not a process ended), zenoh may take
            # its ~10 s timeout and raise. The zeros are put (a robot out of reach stops on
            # its own command timeout); perception must end all the same.
            self._session.close()
        except zenoh.ZError as exc:
            warnings.warn(f"zenoh session close: {exc}", RuntimeWarning, stacklevel=2)
        finally:
            self._runner.close()

    def __enter__(self) -> ZenohLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_link(config: LinkConfig | str | None = None, *, perception: Perception | None = None,
              goal=(0.0, 0.0)) -> ZenohLink:
    """The console's factory: a LinkConfig (``robot_link.config.link_config`` layers robot.toml,
    a zenoh file and the flags), a robot.toml path or the packaged default; and
    ``robot_link.perception`` unless given."""
    cfg = config if isinstance(config, LinkConfig) else load_config(config)
    if perception is None:
        from robot_link.perception.pipeline import pipeline_for

        perception = pipeline_for(cfg)
    return ZenohLink(cfg, perception=perception, goal=goal)
