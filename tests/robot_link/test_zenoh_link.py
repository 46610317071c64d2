"""ZenohLink against a real zenoh peer on loopback playing the robot side.

The test's "robot" session listens on tcp/127.0.0.1:<free port>; the link connects to
it in peer mode, multicast scouting off.  Messages are real CDR bytes.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from robot_link.base import RobotLink
from robot_link.config import LidarExtrinsics, LinkConfig, PerceptionSettings, key_expr, load_config
from robot_link.perception.api import Perception
from robot_link.ros import msgs, msgs_sensors
from robot_link.zenoh.link import ZenohLink, open_link
from robot_link.zenoh.session import rmw_attachment, zenoh_config
from tests.robot_link.linktest_support import commanding, free_port, listening_peer, wait_for

DECLARE_WAIT = 0.3


class PassThrough:
    """Trivial perception: camera objects -> world points with the robot pose; lidar ignored."""

    def __init__(self) -> None:
        self.frames: dict[str, tuple[np.ndarray, float, np.ndarray]] = {}
        self.lidar: tuple[np.ndarray, float, np.ndarray] | None = None
        self.fail = False
        self.query_fail = False
        self.nan_track = False

    def update_cameras(self, cam_name, positions, velocities, confidence, tracking_ok, label_person,
                       stamp, robot_pose):
        if self.fail:
            raise RuntimeError("perception exploded")
        keep = tracking_ok & label_person
        x, y, th = robot_pose
        c, s = math.cos(th), math.sin(th)
        p = positions[keep, :2]
        world = np.stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]], axis=1)
        self.frames[cam_name] = (world, stamp, np.asarray(robot_pose))

    def update_lidar(self, points, stamp, robot_pose):
        self.lidar = (points, stamp, np.asarray(robot_pose))

    def reset(self):
        self.frames.clear()
        self.lidar = None

    def pedestrians(self, now):
        if self.query_fail:
            raise ValueError("tracker state corrupt")
        if self.nan_track:
            return np.array([1, 2]), np.array([[1.0, 2.0], [math.nan, 0.0]]), np.zeros((2, 2)), now
        if not self.frames:
            return np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)), -math.inf
        pos = np.concatenate([f[0] for f in self.frames.values()])
        return np.arange(len(pos)), pos, np.zeros_like(pos), max(f[1] for f in self.frames.values())

    def walls(self, now):
        if self.lidar is None:
            return np.zeros((0, 2, 2)), -math.inf
        return np.array([[[0.0, 1.0], [5.0, 1.0]]]), self.lidar[1]


class Robot:
    """The robot side: publishes sensor messages, records every cmd_vel it receives."""

    def __init__(self, port: int, cfg: LinkConfig) -> None:
        self.session = listening_peer(port)
        self.cfg = cfg
        ros, t = cfg.ros, cfg.topics
        self.cmds: list[tuple[float, float, float, bytes | None, str]] = []
        self._lock = threading.Lock()

        def on_cmd(sample):
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            v, w = msgs.decode_twist(sample.payload.to_bytes())
            with self._lock:
                self.cmds.append((time.monotonic(), v, w, att, str(sample.key_expr)))

        self.cmd_key = key_expr(t.cmd_vel, msgs.TWIST, ros)
        self._sub = self.session.declare_subscriber(self.cmd_key, on_cmd)
        self.pubs = {
            "odom": self.session.declare_publisher(key_expr(t.odom, msgs.ODOMETRY, ros)),
            "scout_status": self.session.declare_publisher(key_expr(t.scout_status, msgs.SCOUT_STATUS, ros)),
            "lidar": self.session.declare_publisher(key_expr(t.lidar, msgs.POINTCLOUD2, ros)),
        }
        for cam in cfg.cameras:
            self.pubs[cam.name] = self.session.declare_publisher(
                key_expr(cfg.camera_topic(cam), msgs.OBJECTS_STAMPED, ros))
        self.pose = [0.0, 0.0, 0.0]
        self.people = np.array([[2.0, 0.5, 0.0]])  # in each camera's frame (or a dict per camera)
        self.cloud = np.ones((10, 3))
        self.send_odom = True
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def put(self, source: str, payload: bytes) -> None:
        kwargs = {}
        if self.cfg.ros.key_format == "rmw_zenoh":
            kwargs["attachment"] = rmw_attachment(1, time.time_ns(), bytes(16))
        self.pubs[source].put(payload, **kwargs)

    def odom(self, x=None, y=None, theta=None, v=0.0, omega=0.0) -> None:
        x, y, theta = (self.pose[0] if x is None else x, self.pose[1] if y is None else y,
                       self.pose[2] if theta is None else theta)
        self.put("odom", msgs.encode_odometry(msgs.OdomSample(time.time(), x, y, theta, v, omega)))

    def status(self, vehicle_state: int, battery=24.6) -> None:
        self.put("scout_status", msgs.encode_scout_status(
            msgs.ScoutStatusSample(time.time(), vehicle_state, 1, 0, battery, 0.0, 0.0)))

    def perception(self) -> None:
        now = time.time()
        for cam in self.cfg.cameras:
            people = self.people.get(cam.name, np.zeros((0, 3))) if isinstance(self.people, dict) else self.people
            self.put(cam.name, msgs_sensors.encode_objects(
                msgs_sensors.make_camera_objects(now, f"{cam.name}_left_camera_frame", people)))
        self.put("lidar", msgs_sensors.encode_pointcloud(now, "livox_frame", self.cloud))

    def start_feeding(self, rate=50.0) -> None:
        def run():
            k = 0
            while not self._stop.is_set():
                if self.send_odom:
                    self.odom()
                if k % 5 == 0:
                    self.perception()
                k += 1
                self._stop.wait(1.0 / rate)
        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def commands(self):
        with self._lock:
            return list(self.cmds)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if not self.session.is_closed():
            self.session.close()


def link_config(port: int, process: bool = False, **ros) -> LinkConfig:
    """Perception in a thread by default: the tests' PassThrough is inspected and broken in place."""
    cfg = load_config().with_zenoh(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), listen=(),
                                   multicast_scouting=False)
    cfg = replace(cfg, perception=PerceptionSettings(process=process))
    return cfg.with_ros(**ros) if ros else cfg


@pytest.fixture
def rig(request):
    """(robot, link, perception) wired over loopback; pass ros settings via indirect params."""
    ros = getattr(request, "param", {}) or {}
    port = free_port()
    cfg = link_config(port, **ros)
    robot = Robot(port, cfg)
    perception = PassThrough()
    link = ZenohLink(cfg, perception=perception, goal=(8.0, 0.0))
    time.sleep(DECLARE_WAIT)
    yield robot, link, perception
    link.close()
    robot.close()


def healthy(link) -> bool:
    return link.health().ok


def zero_arrived(robot) -> float:
    """Wait for a zero cmd_vel sent from now on; its arrival time (samples in flight before are skipped)."""
    t = time.monotonic()
    got = wait_for(lambda: [c for c in robot.commands() if c[0] > t and c[1:3] == (0.0, 0.0)])
    assert got, "no zero command arrived"
    return got[0][0]


# An E-STOP's zero is due on cmd_vel within 200 ms (the issue). Measured from just before the
# E-STOP is given (the console's call, the base's scout_status put) to the zero's arrival in
# the robot's own cmd_vel callback: the whole path, on one clock, so no margin is added for
# measurement. The link puts the zero synchronously (estop(), the scout_status callback),
# a few ms on this rig; a loaded machine's scheduling delays fit in the rest.
ESTOP_BOUND = 0.2


def zero_within(robot, t0: float, bound: float):
    """The first zero cmd_vel that arrived after ``t0`` [s, monotonic], if it arrived within
    ``bound`` [s] of it (waiting past the bound, so a late one is seen and fails)."""
    wait_for(lambda: [c for c in robot.commands() if c[0] > t0 and c[1:3] == (0.0, 0.0)], timeout=bound + 1.0)
    zeros = [c for c in robot.commands() if c[0] > t0 and c[1:3] == (0.0, 0.0)]
    assert zeros, "no zero command arrived"
    delay = zeros[0][0] - t0
    assert delay < bound, f"zero arrived {delay * 1e3:.0f} ms after the E-STOP (bound {bound * 1e3:.0f} ms)"
    return zeros[0]


def only_zeros_after(robot, t0: float, link, duration=0.15) -> None:
    """Keep asking to move for ``duration``; every cmd_vel after t0 must be zero."""
    end = time.monotonic() + duration
    while time.monotonic() < end:
        link.command(0.5, 0.0)
        time.sleep(0.02)
    after = [c for c in robot.commands() if c[0] > t0]
    assert after and all(c[1:3] == (0.0, 0.0) for c in after)


def test_zenoh_link_is_a_robot_link_and_perception_protocol_fits():
    assert issubclass(ZenohLink, RobotLink)
    assert isinstance(PassThrough(), Perception)


def test_command_arrives_decoded_on_cmd_vel(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link)), link.health().reasons
    link.command(0.7, -0.2)
    got = wait_for(lambda: [c for c in robot.commands() if c[1:3] == (0.7, -0.2)])
    assert got and got[0][4] == "cmd_vel"
    st = link.stats()
    assert 0.0 < st["latency"] < 1.0 and st["published"] >= 1 and st["last_command"] == (0.7, -0.2)


def test_commands_are_clamped_to_the_limits(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    link.command(10.0, -10.0)
    lim = link.config.limits
    assert wait_for(lambda: [c for c in robot.commands() if c[1:3] == (lim.v_max, -lim.omega_max)])
    assert all(abs(c[1]) <= lim.v_max and abs(c[2]) <= lim.omega_max for c in robot.commands())


def test_odometry_and_perception_show_up_in_observe(rig):
    robot, link, perception = rig
    robot.odom(x=1.5, y=-2.0, theta=0.3, v=0.4, omega=0.1)
    obs = wait_for(lambda: (o := link.observe()).stamp_odom > -math.inf and o)
    assert (obs.robot.x, obs.robot.y, obs.robot.v, obs.robot.omega) == (1.5, -2.0, 0.4, 0.1)
    assert obs.robot.theta == pytest.approx(0.3, abs=1e-12)
    assert 0.0 <= obs.t - obs.stamp_odom < 1.0
    np.testing.assert_array_equal(obs.goal, [8.0, 0.0])
    robot.pose = [1.5, -2.0, 0.3]
    robot.perception()
    obs = wait_for(lambda: (o := link.observe()).ped_pos.shape[0] == 2 and o.walls.shape[0] == 1 and o)
    # Both cameras see the person at (2, 0.5) in their frame; the pass-through applies the pose.
    c, s = math.cos(0.3), math.sin(0.3)
    expected = [1.5 + 2 * c - 0.5 * s, -2.0 + 2 * s + 0.5 * c]
    np.testing.assert_allclose(obs.ped_pos, [expected, expected], atol=1e-6)
    assert obs.walls.shape == (1, 2, 2) and obs.stamp_walls > -math.inf
    np.testing.assert_allclose(perception.frames["zed_left"][2], [1.5, -2.0, 0.3], atol=1e-9)


def test_reset_perception_forgets_tracks_and_walls(rig):
    robot, link, perception = rig
    robot.odom()
    assert wait_for(lambda: link.stats()["received"]["odom"] > 0)
    robot.perception()
    assert wait_for(lambda: (o := link.observe()).ped_pos.shape[0] == 2 and o.walls.shape[0] == 1)
    link.reset_perception()
    obs = link.observe()
    assert obs.ped_pos.shape == (0, 2) and obs.walls.shape == (0, 2, 2)
    assert obs.stamp_peds == -math.inf and obs.stamp_walls == -math.inf


def test_no_odometry_yet_means_not_ok_and_zero(rig):
    robot, link, _ = rig
    h = link.health()
    assert not h.ok and "no odometry" in h.reasons and math.isinf(h.odom_age)
    link.command(1.0, 0.0)
    assert wait_for(lambda: len(robot.commands()) >= 3)
    assert all(c[1:3] == (0.0, 0.0) for c in robot.commands())


def test_stale_odometry_sends_zero_within_200_ms(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    stop = threading.Event()

    def control_loop():  # a 50 Hz loop that keeps asking for 1 m/s
        while not stop.is_set():
            link.command(1.0, 0.0)
            stop.wait(0.02)

    loop = threading.Thread(target=control_loop, daemon=True)
    loop.start()
    try:
        assert wait_for(lambda: any(c[1] == 1.0 for c in robot.commands()))
        robot.send_odom = False
        # Staleness counts from the link's last odometry *arrival* (a loaded machine may
        # deliver the last samples late), read once odometry has surely stopped.
        assert wait_for(lambda: link.health().odom_age > 0.3)
        t_last = link.stats()["last_odom_arrival"]
        zero = [c for c in robot.commands() if c[0] > t_last and c[1:3] == (0.0, 0.0)]
        assert zero, "no zero command after odometry stopped"
        delay = zero[0][0] - (t_last + link.config.safety.odom_timeout)
        assert delay < 0.2, f"zero arrived {delay * 1e3:.0f} ms after odometry went stale"
        h = link.health()
        assert not h.ok and any(r.startswith("stale odometry") for r in h.reasons)
        only_zeros_after(robot, zero_arrived(robot), link, duration=0.2)  # the loop's 1 m/s is gated
        robot.send_odom = True  # fresh odometry again: not latched, the loop drives again
        t_back = time.monotonic()
        assert wait_for(lambda: [c for c in robot.commands() if c[0] > t_back and c[1] == 1.0])
    finally:
        stop.set()
        loop.join()


def test_base_estop_zeroes_and_stays_latched(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    with commanding(link, 0.5):  # a control loop asking for 0.5 m/s throughout
        assert wait_for(lambda: any(c[1] == 0.5 for c in robot.commands()))
        t_estop = time.monotonic()
        robot.status(msgs.VEHICLE_STATE_ESTOP)
        assert zero_within(robot, t_estop, ESTOP_BOUND), "no zero within 200 ms of the base's E-STOP"
        assert wait_for(lambda: link.health().estop)
    only_zeros_after(robot, zero_arrived(robot), link)
    assert not link.clear_estop()  # the base still reports it
    robot.status(msgs.VEHICLE_STATE_NORMAL)
    assert wait_for(lambda: link.stats()["received"]["scout_status"] >= 2)
    h = link.health()
    assert h.estop and not h.ok and h.battery_voltage == 24.6  # latched
    only_zeros_after(robot, zero_arrived(robot), link)
    assert link.clear_estop()
    assert wait_for(lambda: healthy(link))
    t2 = time.monotonic()
    link.command(0.5, 0.0)
    assert wait_for(lambda: [c for c in robot.commands() if c[0] > t2 and c[1] == 0.5])


def test_console_estop(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    with commanding(link, 0.5):
        assert wait_for(lambda: any(c[1] == 0.5 for c in robot.commands()))
        t_estop = time.monotonic()
        link.estop("console")
        assert zero_within(robot, t_estop, ESTOP_BOUND), "no zero within 200 ms of the console's E-STOP"
    only_zeros_after(robot, zero_arrived(robot), link)
    h = link.health()
    assert h.estop and "e-stop (console)" in h.reasons


def test_heartbeat_repeats_the_last_command_then_times_out(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    t0 = time.monotonic()
    link.command(0.3, 0.1)
    time.sleep(0.6)
    after = [c for c in robot.commands() if c[0] >= t0]
    moving = [c for c in after if c[1:3] == (0.3, 0.1)]
    assert len(moving) >= 5  # repeated by the heartbeat, not only the one command() put
    assert all(c[1:3] in ((0.3, 0.1), (0.0, 0.0)) for c in after)
    # Too old after command_timeout: zero from then on. (A watchdog's zero before it, on a
    # loaded machine, may come between repeats: that is the watchdog, not the timeout.)
    timeout = link.config.safety.command_timeout
    assert max(c[0] for c in moving) - t0 < timeout + 0.1, "repeated past the command timeout"
    late = [c for c in after if c[0] - t0 > timeout + 0.2]
    assert late and all(c[1:3] == (0.0, 0.0) for c in late)  # command too old: zero


def test_a_command_is_never_overtaken_by_an_older_heartbeat(rig, monkeypatch):
    """The heartbeat re-sends the last command; slowed down between deciding what to send
    and sending it, it must still never put an older command after a newer one."""
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    encode = msgs.encode_twist

    def slow_on_the_heartbeat(v, omega):
        if threading.current_thread().name == "zenoh-link-heartbeat":
            time.sleep(0.012)  # (less than its period: it still keeps its rhythm)
        return encode(v, omega)

    monkeypatch.setattr(msgs, "encode_twist", slow_on_the_heartbeat)
    t0 = time.monotonic()
    sent = [0.30 + 0.01 * i for i in range(12)]
    for v in sent:
        link.command(v, 0.0)
        time.sleep(0.025)  # past the heartbeat's 18 ms: it re-sends in between
    assert wait_for(lambda: any(c[1] == sent[-1] for c in robot.commands() if c[0] >= t0))
    got = [c[1] for c in robot.commands() if c[0] >= t0]
    got = got[:got.index(sent[-1]) + 1]  # (then the heartbeat goes on, and times out to zero)
    assert len(got) > len(sent)  # the heartbeat did put some in between
    assert got[0] == sent[0], got  # nothing decided before the first command went out after it
    moving = [v for v in got if v]  # (a watchdog that a stall on this machine trips puts zeros)
    assert moving == sorted(moving), got  # each command larger than the last: none went out of order


@pytest.mark.parametrize("source", ["odom", "scout_status", "zed_left", "zed_right", "lidar"])
def test_malformed_payloads_are_counted_and_the_link_keeps_running(rig, source):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    good = {"odom": msgs.encode_odometry(msgs.OdomSample(0.0, 0, 0, 0, 0, 0)),
            "scout_status": msgs.encode_scout_status(msgs.ScoutStatusSample(0.0, 0, 1, 0, 24.0, 0, 0)),
            "zed_left": msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(0.0, "c", [[1, 0, 0]])),
            "zed_right": msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(0.0, "c", [[1, 0, 0]])),
            "lidar": msgs_sensors.encode_pointcloud(0.0, "l", np.ones((3, 3)))}[source]
    garbage = [b"", b"\x00\x01\x00\x00", b"\xde\xad\xbe\xef" * 9, good[:-7], good + b"\x01" * 12,
               b"\x00\x00\x00\x00" + good[4:], bytes(np.random.default_rng(1).integers(0, 256, 300, np.uint8))]
    for payload in garbage:
        robot.put(source, payload)
    assert wait_for(lambda: link.stats()["rejected"][source] == len(garbage)), link.stats()
    assert link.stats()["last_error"][source]
    # Everything still flows: fresh inputs, commands delivered, threads alive.
    assert wait_for(lambda: healthy(link)), link.health().reasons
    t0 = time.monotonic()
    link.command(0.25, 0.0)
    assert wait_for(lambda: [c for c in robot.commands() if c[0] > t0 and c[1] == 0.25])
    assert link.stats()["alive"]


def test_perception_exception_stops_the_robot(rig):
    robot, link, perception = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    perception.fail = True
    h = wait_for(lambda: (h := link.health()) and not h.ok and h)
    assert any("perception exploded" in r for r in h.reasons)
    only_zeros_after(robot, zero_arrived(robot), link)
    perception.fail = False
    assert wait_for(lambda: healthy(link))


def test_observe_drops_non_finite_tracks_and_survives_a_failing_query(rig):
    robot, link, perception = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    perception.nan_track = True
    obs = link.observe()
    np.testing.assert_array_equal(obs.ped_ids, [1])
    np.testing.assert_array_equal(obs.ped_pos, [[1.0, 2.0]])
    perception.query_fail = True
    obs = link.observe()
    assert obs.ped_pos.shape == (0, 2) and math.isinf(obs.stamp_peds)
    h = link.health()
    assert not h.ok and any("tracker state corrupt" in r for r in h.reasons)
    perception.query_fail = False
    link.observe()
    assert wait_for(lambda: healthy(link))


def test_lost_peer_means_link_down(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    robot.close()  # the robot's zenoh session disappears
    h = wait_for(lambda: (h := link.health()) and not h.link_up and h)
    assert h and not h.ok and "link down" in h.reasons


def test_close_sends_zero_and_reports_link_down(rig):
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    link.command(0.4, 0.0)
    t0 = time.monotonic()
    link.close()
    assert wait_for(lambda: [c for c in robot.commands() if c[0] >= t0 and c[1:3] == (0.0, 0.0)])
    h = link.health()
    assert not h.link_up and not h.ok
    link.close()  # idempotent


def test_close_sends_only_zeros_even_with_a_command_racing_it(rig):
    """A control loop not stopped first commands while close() puts its zeros: they stay zeros."""
    robot, link, _ = rig
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    link.command(0.4, 0.0)
    real, put = link._pub, []  # what close() and the racing command() put, decoded

    class RacingPublisher:
        def put(self, payload, **kwargs):
            if link._stop.is_set():  # close() has begun
                put.append(msgs.decode_twist(payload))
                if len(put) == 1:  # the loop's next command lands between close's zeros
                    racer = threading.Thread(target=link.command, args=(0.4, 0.0), daemon=True)
                    racer.start()
                    time.sleep(0.02)
            real.put(payload, **kwargs)

    link._pub = RacingPublisher()
    link.close()
    time.sleep(0.05)
    assert len(put) >= 3 and all(c == (0.0, 0.0) for c in put), put


@pytest.mark.parametrize("rig", [{"key_format": "rmw_zenoh", "domain_id": 7}], indirect=True)
def test_rmw_zenoh_keys_and_attachment(rig):
    robot, link, _ = rig
    assert robot.cmd_key == "7/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"
    robot.start_feeding()
    assert wait_for(lambda: healthy(link)), link.health().reasons  # odom etc. arrive on rmw keys
    before_ns = time.time_ns()
    link.command(0.6, 0.0)
    got = wait_for(lambda: [c for c in robot.commands() if c[1] == 0.6])
    att = [c[3] for c in robot.commands()]
    assert all(a is not None and len(a) == 33 for a in att)
    seqs = [int.from_bytes(a[:8], "little", signed=True) for a in att]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # one increasing sequence
    ts = int.from_bytes(got[0][3][8:16], "little", signed=True)
    assert before_ns <= ts <= time.time_ns()
    assert got[0][3][16] == 16 and len({a[17:] for a in att}) == 1  # LEB128 length, one stable GID


@pytest.mark.parametrize("rig", [{"namespace": "/robot1"}], indirect=True)
def test_bridge_namespace_prefix(rig):
    robot, link, _ = rig
    assert robot.cmd_key == "robot1/cmd_vel" and link.stats()["cmd_key"] == "robot1/cmd_vel"
    robot.start_feeding()
    assert wait_for(lambda: healthy(link))
    link.command(0.2, 0.0)
    assert wait_for(lambda: any(c[1] == 0.2 for c in robot.commands()))


def test_unreachable_router_is_a_clear_error():
    cfg = load_config().with_zenoh(connect=(f"tcp/127.0.0.1:{free_port()}",))
    with pytest.raises(ConnectionError, match="zenoh: cannot open a client session"):
        ZenohLink(cfg, perception=PassThrough())


def test_rmw_attachment_layout():
    gid = bytes(range(16))
    att = rmw_attachment(5, 1_700_000_000_123_456_789, gid)
    assert att == (5).to_bytes(8, "little") + (1_700_000_000_123_456_789).to_bytes(8, "little") + b"\x10" + gid
    with pytest.raises(ValueError, match="gid"):
        rmw_attachment(1, 1, b"short")


def test_zenoh_config_from_settings_and_file(tmp_path):
    get = lambda conf, key: json.loads(conf.get_json(key))  # noqa: E731
    conf = zenoh_config(load_config())
    assert get(conf, "mode") == "client" and get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(conf, "listen/endpoints") == [] and get(conf, "scouting/multicast/enabled") is False
    f = tmp_path / "zenoh.json5"
    f.write_text('{ mode: "peer", metadata: { name: "lab" }, connect: { endpoints: ["tcp/10.0.0.2:7447"] } }')
    conf = zenoh_config(load_config().with_zenoh_file(f))  # the file rules
    assert get(conf, "mode") == "peer" and get(conf, "connect/endpoints") == ["tcp/10.0.0.2:7447"]
    assert get(conf, "metadata") == {"name": "lab"}
    assert get(conf, "scouting/multicast/enabled") is False  # not asked for in the file
    conf = zenoh_config(load_config().with_zenoh(config_file=str(f)))  # robot.toml keys override
    assert get(conf, "mode") == "client" and get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    with pytest.raises(ValueError, match="config_file"):
        load_config().with_zenoh_file(tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="config_file"):
        zenoh_config(load_config().with_zenoh(config_file=str(bad)))


def test_lidar_mount_is_applied_in_the_plane():
    port = free_port()
    cfg = replace(link_config(port), lidar=LidarExtrinsics(x=0.1, y=-0.2, z=0.45, yaw=math.pi / 2))
    robot, perception = Robot(port, cfg), PassThrough()
    link = ZenohLink(cfg, perception=perception)
    try:
        time.sleep(DECLARE_WAIT)
        robot.cloud = np.array([[1.0, 0.0, 0.3], [0.0, 2.0, -0.1]])
        robot.odom()
        assert wait_for(lambda: link.stats()["received"]["odom"] > 0)
        robot.perception()
        assert wait_for(lambda: perception.lidar is not None)
        # yaw 90°: (x, y) -> (-y, x), then + (0.1, -0.2); z untouched (measured from the sensor)
        np.testing.assert_allclose(perception.lidar[0], [[0.1, 0.8, 0.3], [-1.9, -0.2, -0.1]], atol=1e-6)
    finally:
        link.close()
        robot.close()


@pytest.mark.parametrize("process", [True, False], ids=["perception-process", "perception-thread"])
def test_open_link_with_the_perception_pipeline_tracks_a_person(process):
    port = free_port()
    cfg = link_config(port, process=process)
    robot = Robot(port, cfg)
    link = open_link(cfg)
    try:
        time.sleep(DECLARE_WAIT)
        robot.people = {"zed_left": np.array([[3.0, 0.2, 0.0]])}
        robot.start_feeding()
        assert wait_for(lambda: healthy(link)), link.health().reasons
        left = cfg.cameras[0]
        c, s = math.cos(left.yaw), math.sin(left.yaw)
        expected = np.array([left.x + c * 3.0 - s * 0.2, left.y + s * 3.0 + c * 0.2])  # robot at the origin
        obs = wait_for(lambda: (o := link.observe()).ped_pos.shape[0] >= 1 and o, timeout=5.0)
        assert obs, "no track from the pipeline"
        assert np.min(np.linalg.norm(obs.ped_pos - expected, axis=1)) < 0.2
    finally:
        link.close()
        robot.close()


def test_a_dead_perception_process_stops_the_robot():
    port = free_port()
    cfg = link_config(port, process=True)
    robot = Robot(port, cfg)
    link = open_link(cfg)
    try:
        time.sleep(DECLARE_WAIT)
        robot.start_feeding()
        assert wait_for(lambda: healthy(link), timeout=10.0), link.health().reasons
        link.command(0.3, 0.0)
        assert wait_for(lambda: link.stats()["last_command"] == (0.3, 0.0))
        link._runner.process.kill()
        # (A frame lost with the process can also make a sensor go stale meanwhile: the reason
        # looked for is the death, whatever else the health says.)
        dead = ("perception process exited", "perception stopped running")
        h = wait_for(lambda: (h := link.health()) and any(r.startswith(dead) for r in h.reasons) and h, timeout=10.0)
        assert h and not h.ok, link.health().reasons
        assert not link.stats()["alive"]
        only_zeros_after(robot, zero_arrived(robot), link)
    finally:
        link.close()
        robot.close()


def test_wait_for_odometry_returns_on_the_next_sample(rig):
    robot, link, _ = rig
    t0 = time.monotonic()
    assert link.wait_for_odometry(-math.inf, 0.1) == -math.inf  # nothing yet: the timeout
    assert time.monotonic() - t0 >= 0.09
    robot.odom()
    first = link.wait_for_odometry(-math.inf, 3.0)
    assert math.isfinite(first) and first == link.stats()["last_odom_arrival"]
    assert link.wait_for_odometry(first, 0.05) == first  # no newer sample: the same arrival back
    threading.Timer(0.1, robot.odom).start()
    second = link.wait_for_odometry(first, 3.0)
    assert second > first
    # close() wakes a waiter at once
    threading.Timer(0.1, link.close).start()
    t0 = time.monotonic()
    link.wait_for_odometry(second, 5.0)
    assert time.monotonic() - t0 < 3.0


def test_latency_runs_from_the_observed_samples_time_to_the_publication(rig):
    robot, link, _ = rig
    assert link.latency() == {"latency_n": 0}
    link.command(0.1, 0.0)  # nothing observed yet: not counted
    assert link.latency()["latency_n"] == 0
    robot.odom()
    assert wait_for(lambda: link.stats()["received"]["odom"] > 0)
    time.sleep(0.05)  # the command comes >= 50 ms after the sample arrived
    for _ in range(5):
        link.observe()
        link.command(0.1, 0.0)
    lat = link.latency()
    assert lat["latency_n"] == 5
    assert 50.0 <= lat["arrival_to_cmd_p50_ms"] < 1000.0
    # The sample time is mapped no later than its arrival: never a shorter latency.
    assert lat["sample_to_cmd_p50_ms"] >= lat["arrival_to_cmd_p50_ms"]
    assert lat["sample_to_cmd_p99_ms"] >= lat["arrival_to_cmd_p99_ms"]
    assert {k: link.stats()[k] for k in lat}.keys() == lat.keys()


def test_stats_count_what_arrived_on_each_key_apart_from_what_was_taken(rig):
    robot, link, perception = rig
    st = link.stats()
    assert st["keys"]["odom"] == key_expr("/odom", msgs.ODOMETRY, link.config.ros, subscribe=True)
    assert set(st["keys"]) == set(st["arrived"]) == {"odom", "scout_status", "lidar", "zed_left", "zed_right"}
    robot.perception()  # before any odometry: on the keys, but nothing to place the frames with
    assert wait_for(lambda: link.stats()["unplaced"]["zed_left"] == 1 and link.stats()["unplaced"]["lidar"] == 1)
    st = link.stats()
    assert st["arrived"]["zed_left"] == 1 and st["received"]["zed_left"] == 0
    robot.put("odom", b"\x00\x01\x00\x00")  # malformed: arrived and rejected, not received
    robot.odom()
    assert wait_for(lambda: link.stats()["received"]["odom"] == 1)
    st = link.stats()
    assert st["arrived"]["odom"] == 2 and st["rejected"]["odom"] == 1
