"""The robot this machine lacks: a Scout Mini with two ZED 2i and a Livox Mid-360 on zenoh.

``pedsafe emulate`` runs an ``Emulator`` (robot_link.emulator.node: this core on a zenoh
session): a zenoh router (by default) listening where
``pedsafe serve --link zenoh`` looks for zenoh-bridge-ros2dds, speaking the same keys
and CDR payloads (robot_link.config, robot_link.ros.msgs) as the real robot:

- in: ``cmd_vel`` (geometry_msgs/Twist; linear.x, angular.z). The base clamps it to its
  limits (nav_core.params: 3.0 m/s, 2.52 rad/s), ramps toward it at its acceleration
  limits (2.0 m/s², 6.0 rad/s²) and falls back to zero 500 ms after the last command,
  as the Scout Mini's controller does. A malformed Twist is counted and ignored.
- out: ``odom`` (nav_msgs/Odometry, every 20 ms tick = 50 Hz), ``scout_status``
  (10 Hz; E-STOP and battery), each camera's ObjectsStamped (10 Hz each, unsynchronized,
  in the camera's own frame, published ``camera_latency`` after their sample time) and
  the lidar's PointCloud2 (10 Hz, Livox xfer_format 0 layout); sensor models in
  robot_link.emulator.sensors.

Odometry is exact by default (the odom frame is the world frame, the published pose the
true one). ``EmulatorParams.odom`` (``OdomDrift``; ``pedsafe emulate --odom-heading-bias
DEG_PER_S --odom-yaw-scale F --odom-scale F``) makes it drift as a skid-steer's wheel
odometry does: ``odom`` (pose and twist) and scout_status' speeds are then the integral
of the biased wheel velocities from the reset pose, while the cameras and the lidar
still sense the true world from the true pose - so what perception maps in odom drifts
away from the world as it would on the real robot. ``truth`` carries both poses.

The world is nav_core's: ``nav_core.sim.make_world`` / ``world_step`` with the same seed
streams as SimLink (``trial_streams``), so the pedestrian behaves as in a SimLink trial of
that seed; sensor noise has its own stream.

When the trial starts (emulator only, a real robot has none of this): the pedestrians
stand until the first non-zero cmd_vel after a reset (``start_on="motion"``). The console
keeps the robot at zero through the arming and the 3-2-1 countdown, so its first
navigation command is the trial's first tick - the instant SimLink's
``set_pedestrians_active(True)`` fires - and ``pedsafe serve --link zenoh`` needs no
emulator knowledge. Control keys, outside the ROS key space so a real robot never sees
them (queries; JSON replies):

- ``pedsafe/emulator/reset``: payload ``{"scenario": ..., "seed": ...}`` (both optional):
  robot at rest at the start pose, pedestrians standing, trigger re-armed (the frames
  the sensors already took still go out);
- ``pedsafe/emulator/start``: pedestrians walk now (``start_on="query"`` waits for it);
- ``pedsafe/emulator/estop``: payload ``{"on": bool}``: the base's E-STOP button;
- ``pedsafe/emulator/state``: ground truth now, counters, cmd_vel-after-odom latencies;
- ``pedsafe/emulator/truth``: the ground-truth trajectory since the pedestrians started;

and a liveliness token ``pedsafe/emulator/alive``, so a console can tell that the robot it
drives is emulated and label its trials simulated (``ZenohLink.simulated``, watched by
robot_link.emulator.presence).
"""

from __future__ import annotations

import collections
import dataclasses
import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from nav_core.params import Params
from nav_core.scenarios import make_scenario
from nav_core.sim import make_world, trial_streams, world_step
from robot_link.config import LinkConfig, input_keys, key_expr, load_config
from robot_link.emulator.sensors import LidarParams, OdomDrift, ZedCamera, ZedParams, lidar_scan, odom_step
from robot_link.ros import msgs, msgs_sensors

CONTROL_PREFIX = "pedsafe/emulator"
START_MODES = ("motion", "query", "immediately")
# Steps waiting for ``sense`` at most [ticks]: a renderer further behind loses their frames,
# as an overloaded sensor drops them.
SENSE_BACKLOG = 5
_P = Params()


@dataclass(frozen=True)
class BaseParams:
    """The Scout Mini's controller: velocity limits [m/s], [rad/s], acceleration limits
    [m/s²], [rad/s²] (nav_core.params), and the command timeout [s] after which it stops."""

    v_max: float = _P.v_limit
    v_min: float = -_P.v_limit
    omega_max: float = _P.omega_limit
    accel: float = _P.accel_limit
    alpha: float = _P.alpha_limit
    command_timeout: float = 0.5


def base_step(v: float, omega: float, target_v: float, target_omega: float, dt: float,
              base: BaseParams = BaseParams()) -> tuple[float, float]:
    """One controller step: the target clamped to the limits, approached at most
    ``accel·dt`` / ``alpha·dt`` from the current ``v``, ``omega``."""
    tv = min(max(target_v, base.v_min), base.v_max)
    tw = min(max(target_omega, -base.omega_max), base.omega_max)
    dv, dw = base.accel * dt, base.alpha * dt
    return v + min(max(tv - v, -dv), dv), omega + min(max(tw - omega, -dw), dw)


@dataclass(frozen=True)
class EmulatorParams:
    """Rates and latencies. ``dt`` [s] the tick (odometry period); sensors fire every
    ``camera_every`` / ``lidar_every`` / ``status_every`` ticks at the given tick
    ``*_phase``s (cameras unsynchronized); ``camera_latency`` / ``lidar_latency`` [s] from
    a frame's sample time to its publication; ``battery`` [V] at reset, draining
    ``battery_drain`` [V/s]; ``odom`` the wheel odometry's errors (default exact)."""

    dt: float = 0.02
    camera_every: int = 5
    camera_phases: tuple[int, ...] = (0, 2)
    lidar_every: int = 5
    lidar_phase: int = 4
    status_every: int = 5
    camera_latency: float = 0.06
    lidar_latency: float = 0.02
    battery: float = 26.4
    battery_drain: float = 2e-4
    base: BaseParams = field(default_factory=BaseParams)
    zed: ZedParams = field(default_factory=ZedParams)
    lidar: LidarParams = field(default_factory=LidarParams)
    odom: OdomDrift = field(default_factory=OdomDrift)


class EmulatorCore:
    """The emulated robot without I/O: ``command(payload, now)`` feeds a cmd_vel,
    ``tick(now)`` advances one ``dt`` and returns ``[(key, payload)]`` to publish now.
    ``now`` is the robot's monotonic clock [s]; header stamps are ``now + epoch_offset``.

    ``tick`` is ``step`` (the base and its odometry), ``advance`` (the world, once after
    each step) then ``sense`` (the sensors). The sensors may run on another thread, as the
    base and its sensors are different devices: ``advance`` queues each new state for
    ``sense`` (``SENSE_BACKLOG`` at most), and the sensors' state (cameras, their noise,
    frames in flight) is touched only by ``sense`` (a reset reaches them through a queue).
    The caller keeps ``step``, ``advance``, ``command`` and ``reset`` apart (one lock)."""

    def __init__(self, config: LinkConfig | None = None, scenario: str = "facing", seed: int = 0,
                 params: EmulatorParams = EmulatorParams(), start_on: str = "motion",
                 epoch_offset: float = 0.0) -> None:
        if start_on not in START_MODES:
            raise ValueError(f"start_on: expected one of {START_MODES}, got {start_on!r}")
        self.config = cfg = config if config is not None else load_config()
        msgs.typestore()  # built once here (~1 s), not in the first tick
        self.params = params
        self.start_on = start_on
        self.epoch_offset = float(epoch_offset)
        ros, t = cfg.ros, cfg.topics
        self.keys = input_keys(cfg, subscribe=False)
        self.cmd_key = key_expr(t.cmd_vel, msgs.TWIST, ros, subscribe=True)
        self.counters = {"cmd_vel": 0, "cmd_vel_rejected": 0, "ticks": 0, "resets": 0, "unsensed": 0,
                         "sense_errors": 0}
        self.last_error = ""
        self._cameras: list[ZedCamera] = []
        # (tick index, sample time, world) of each step not yet sensed; frames in flight
        # (due time, sequence number, key, payload). Both outlive a reset: see ``reset``.
        self._to_sense: collections.deque = collections.deque(maxlen=SENSE_BACKLOG)
        self._pending: list[tuple[float, int, str, bytes]] = []
        self._seq = 0
        # (first tick, pedestrians, seed) of each reset the sensors have yet to take up
        self._sensor_resets: collections.deque = collections.deque()
        self._base: tuple | None = None  # the step the world has yet to follow (see ``advance``)
        self._cmd_latency: list[tuple[float, float]] = []
        self._last_odom_pub = self._last_odom_sample = self._stepped = -math.inf
        self.estop = False
        self.reset(scenario, seed)
        self._reset_sensors()  # the cameras exist from the start

    # ------------------------------------------------------------------ trials
    def reset(self, scenario: str | None = None, seed: int | None = None) -> dict:
        """Robot at rest at the start of ``scenario`` (jitter, traits and pedestrian noise
        from ``seed`` as SimLink), pedestrians standing until the trial starts.

        The sensors do not notice: the frames they already took (states queued for
        ``sense``, frames in flight) still go out, of the world before the reset, and they
        keep their rhythm; they take up the new world (camera tracks, noise stream) from its
        first state on, in ``sense``, so a reset never waits for a render. Dropping those
        frames would leave each sensor a frame period short at every reset, close to the
        link's 300 ms perception watchdog."""
        self.advance()  # a step whose world has yet to follow belongs to the old world
        scenario = getattr(self, "scenario_name", "facing") if scenario is None else scenario
        seed = getattr(self, "seed", 0) if seed is None else seed
        trait_rng, noise_rng, scen_rng = trial_streams(seed)
        scen = make_scenario(scenario, scen_rng)
        world = make_world(scen, None, trait_rng, peds_active=self.start_on == "immediately")
        self.scenario_name, self.seed, self.scenario, self.world = scenario, int(seed), scen, world
        self._ped_rng = noise_rng
        self._sensor_resets.append((self.counters["ticks"], scen.n_peds, int(seed)))
        r = self.world.robot
        self._odom = (r.x, r.y, r.theta)  # the odom frame starts on the world at each reset
        self._wheel = (0.0, 0.0)
        self._cmd = (0.0, 0.0)
        self._cmd_t = -math.inf
        self._start_requested = False
        self._truth: list[tuple] = []
        self.counters["resets"] += 1
        return self.summary()

    def start_pedestrians(self) -> None:
        """The trial starts: pedestrians walk from the next tick, their clock from 0."""
        self._start_requested = True

    def set_estop(self, on: bool) -> None:
        self.estop = bool(on)

    # ------------------------------------------------------------------ inputs
    def command(self, payload: bytes, now: float) -> bool:
        """A cmd_vel payload arriving at ``now``; False (counted) if malformed."""
        try:
            v, omega = msgs.decode_twist(payload)
        except msgs.MessageError as exc:
            self.counters["cmd_vel_rejected"] += 1
            self.last_error = str(exc)[:300]
            return False
        self.counters["cmd_vel"] += 1
        self._cmd, self._cmd_t = (v, omega), now
        if math.isfinite(self._last_odom_pub):
            self._cmd_latency.append((now - self._last_odom_pub, now - self._last_odom_sample))
            del self._cmd_latency[:-5000]
        if self.start_on == "motion" and not self.world.peds_active and (v != 0.0 or omega != 0.0):
            self._start_requested = True
        return True

    # ------------------------------------------------------------------ the tick
    def tick(self, now: float) -> list[tuple[str, bytes]]:
        """``step``, ``advance`` then ``sense``: every message due at ``now``, odometry first."""
        out = self.step(now)
        self.advance()
        return out + self.sense(now)

    def step(self, now: float) -> list[tuple[str, bytes]]:
        """The base at ``now``: its velocity after one ``dt`` with the command in force, and
        its messages, the odometry and (every ``status_every`` ticks) scout_status. The
        world follows in ``advance``, after they are on the wire: the base's own driver
        sends its odometry as soon as it has sampled it, and the pedestrians' step is not
        the base's to wait for.

        The command that arrived during the last tick drives it whole, as the base's own
        controller (running far faster than 50 Hz) applies it on arrival; so one command
        acts on the robot exactly as SimLink's does: over the 20 ms after it was computed.
        """
        p = self.params
        r = self.world.robot
        fresh = now - self._cmd_t <= p.base.command_timeout
        tv, tw = self._cmd if fresh and not self.estop else (0.0, 0.0)
        v, omega = base_step(r.v, r.omega, tv, tw, p.dt, p.base)
        self.counters["ticks"] += 1
        k = self.counters["ticks"] - 1
        self._odom, self._wheel = odom_step(self._odom, v, omega, p.dt, p.odom)
        self._stepped = now  # the sample time of the odometry about to go out
        # A trial start is taken with the command that caused it (start_on="motion").
        self._base = (k, now, v, omega, self._start_requested)
        self._start_requested = False
        stamp = now + self.epoch_offset
        out = [(self.keys["odom"], msgs.encode_odometry(msgs.OdomSample(stamp, *self._odom, *self._wheel)))]
        if k % p.status_every == 0:
            out.append((self.keys["scout_status"], msgs.encode_scout_status(msgs.ScoutStatusSample(
                stamp, msgs.VEHICLE_STATE_ESTOP if self.estop else msgs.VEHICLE_STATE_NORMAL, 1, 0,
                p.battery - p.battery_drain * k * p.dt, *self._wheel))))
        return out

    def advance(self) -> None:
        """The world moves by ``dt`` with the base's last ``step`` (none since a reset: it
        stays), and the new state is queued for ``sense``."""
        if self._base is None:
            return
        k, now, v, omega, start = self._base
        self._base = None
        w = self.world
        if start and not w.peds_active:
            w = dataclasses.replace(w, peds_active=True, t=0.0)
        self.world = w = world_step(w, v, omega, self.params.dt, self._ped_rng)
        r, o = w.robot, self._odom
        if w.peds_active:
            self._truth.append((w.t, now, r.x, r.y, r.theta, r.v, r.omega,
                                w.ped_pos.ravel().tolist(), w.ped_vel.ravel().tolist(), *o))
        if len(self._to_sense) == self._to_sense.maxlen:
            # The oldest state goes unrendered (give or take one: sense may pop it meanwhile).
            self.counters["unsensed"] += 1
        self._to_sense.append((k, now, w))

    def sense(self, now: float) -> list[tuple[str, bytes]]:
        """The camera and lidar frames of each state ``advance`` queued (each frame queued for
        its latency from that state's sample time), and the frames due by ``now``."""
        for _ in range(len(self._to_sense)):  # not those queued meanwhile: the frames due must go out
            k, t, w = self._to_sense.popleft()
            while self._sensor_resets and k >= self._sensor_resets[0][0]:
                self._reset_sensors()  # the first state after a reset
            self._render(k, t, w)
        out: list[tuple[str, bytes]] = []
        while self._pending and self._pending[0][0] <= now + 1e-9:
            _, _, key, payload = heapq.heappop(self._pending)
            out.append((key, payload))
        return out

    def _reset_sensors(self) -> None:
        """The sensors take up the oldest reset not yet taken up: new tracks, noise stream."""
        _, n_peds, seed = self._sensor_resets.popleft()
        self._sensor_rng = np.random.default_rng([seed, 0x5E5])
        if self._cameras:
            for cam in self._cameras:
                cam.reset(n_peds)
        else:
            self._cameras = [ZedCamera(c, n_peds, self.params.zed) for c in self.config.cameras]

    def _render(self, k: int, t: float, w) -> None:
        """The frames the sensors take of world ``w``, tick ``k``, sampled at ``t``."""
        p, r = self.params, w.robot
        stamp = t + self.epoch_offset
        pose = (r.x, r.y, r.theta)
        for cam, phase in zip(self._cameras, p.camera_phases * len(self._cameras)):
            if k % p.camera_every == phase % p.camera_every:
                objs = cam.frame(stamp, w.ped_pos, w.ped_vel, pose, self._sensor_rng)
                self._defer(t + p.camera_latency, self.keys[cam.ext.name], msgs_sensors.encode_objects(objs))
        if k % p.lidar_every == p.lidar_phase % p.lidar_every:
            scan = lidar_scan(self._sensor_rng, pose, self.config.lidar, w.walls, w.ped_pos, p.lidar)
            self._defer(t + p.lidar_latency, self.keys["lidar"], msgs_sensors.encode_pointcloud(
                stamp, "livox_frame", scan.points, intensity=scan.intensity, line=scan.line,
                timestamp=stamp * 1e9 + scan.offset * 1e9))

    def odom_published(self, t: float) -> None:
        """The node's clock when the last odometry went on the wire (for latencies); both
        latencies then refer to that one sample."""
        self._last_odom_pub, self._last_odom_sample = t, self._stepped

    def _defer(self, due: float, key: str, payload: bytes) -> None:
        self._seq += 1
        heapq.heappush(self._pending, (due, self._seq, key, payload))

    # ------------------------------------------------------------------ views
    def summary(self) -> dict:
        w = self.world
        r = w.robot
        return {"scenario": self.scenario_name, "seed": self.seed, "t": w.t, "peds_active": w.peds_active,
                "robot": [r.x, r.y, r.theta, r.v, r.omega], "odom": list(self._odom), "ped_pos": w.ped_pos.tolist(),
                "ped_vel": w.ped_vel.tolist(), "goal": w.goal.tolist(), "walls": w.walls.tolist(),
                "estop": self.estop, "cmd": list(self._cmd), "counters": dict(self.counters),
                "last_error": self.last_error, "start_on": self.start_on}

    def latencies(self, since: str = "publish") -> list[float]:
        """cmd_vel arrival minus the latest odometry's publication (``since="publish"``) or
        its sample time (``"sample"``: the whole loop as the robot sees it) [s], per command."""
        if since not in ("publish", "sample"):
            raise ValueError(f"since: expected 'publish' or 'sample', got {since!r}")
        return [c[since == "sample"] for c in self._cmd_latency]

    def truth(self) -> dict:
        """Trajectory since the pedestrians started: ``t`` pedestrian clock, ``clock`` the
        robot's, robot x, y, θ, v, ω (T,), ``ped_pos`` / ``ped_vel`` (T, N, 2), and the pose
        the odometry published ``odom_x``, ``odom_y``, ``odom_theta`` (T,) (= x, y, θ unless
        ``params.odom`` drifts)."""
        rows = self._truth
        n = self.scenario.n_peds
        cols = list(zip(*rows)) if rows else [()] * 12
        return {"t": list(cols[0]), "clock": list(cols[1]), "x": list(cols[2]), "y": list(cols[3]),
                "theta": list(cols[4]), "v": list(cols[5]), "omega": list(cols[6]),
                "ped_pos": [np.reshape(r, (n, 2)).tolist() for r in cols[7]],
                "ped_vel": [np.reshape(r, (n, 2)).tolist() for r in cols[8]],
                "odom_x": list(cols[9]), "odom_y": list(cols[10]), "odom_theta": list(cols[11]),
                "start": self.scenario.robot_start[:2].tolist(), "goal": self.scenario.robot_goal.tolist(),
                "walls": self.scenario.walls.tolist()}
