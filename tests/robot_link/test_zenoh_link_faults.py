"""The issue's link faults on real zenoh loopback rigs: a lost zenoh session and stale
perception, each reaching cmd_vel as a zero within 200 ms and, with a control loop
running a trial, aborting it with the reason and keeping its series.

How ZenohLink knows the session is lost: ``link_up`` is "the session is open and has at
least one zenoh transport" (``ZenohLink._link_up_locked``, fed by zenoh's transport
events). So these rigs give the link exactly one zenoh neighbour, the robot: a router
in its own process, as zenoh-bridge-ros2dds is on the robot.

- Killed (SIGKILL): the kernel closes its sockets, zenoh sees the transport close at
  once, and "link down" is reported, and zero sent, before odometry can go stale.
- Frozen (SIGSTOP; a partition or a pulled cable look the same: no FIN, no data): zenoh
  only notices when the router's lease runs out (announced by the router, 10 s by
  default; 1 s here). Until then the link is "up" and it is the stale-odometry watchdog
  that stops the robot and aborts the trial, "link down" following only after the lease.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import zenoh

import app.control.trial_run
from app.control.loop import ControlLoop, TrialPlan
from app.control.ticks import TrialInfo
from app.store.series import SeriesRecorder
from nav_core.params import Variant, params_for
from robot_link.ros import msgs
from robot_link.zenoh.link import ZenohLink
from tests.robot_link.linktest_support import commanding, free_port, wait_for
from tests.robot_link.test_zenoh_link import DECLARE_WAIT, PassThrough, Robot, link_config

ROOT = Path(__file__).resolve().parents[2]
STOP_BOUND = 0.2  # the bound [s]: fault -> zero command
ODOM_TIMEOUT, PERCEPTION_TIMEOUT = 0.2, 0.3  # robot.toml [safety] (asserted against the config)
# The README promises the zero "within one 20 ms heartbeat" of a watchdog's threshold: the
# slack allowed when a stale input's delay is measured from the robot's own timestamps
# (its last publication of that input) to the zero, against the literal threshold.
HEARTBEAT = 0.02

# The robot as its own process: a zenoh router listening on argv[1] with lease argv[2] [ms],
# publishing odometry at 50 Hz and both cameras and the lidar at 10 Hz; prints "ready",
# then "cmd <monotonic> <v> <omega>" for every cmd_vel it receives (CLOCK_MONOTONIC is
# the machine's, so the test compares it with its own).
ROBOT_PROCESS = r"""
import json, sys, threading, time
import numpy as np
import zenoh
from robot_link.ros import msgs
from robot_link.ros import msgs_sensors
from robot_link.config import key_expr, load_config

port, lease_ms = sys.argv[1], int(sys.argv[2])
cfg = load_config()
ros, t = cfg.ros, cfg.topics
conf = zenoh.Config()
conf.insert_json5("mode", '"router"')
conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
conf.insert_json5("connect/endpoints", "[]")
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("transport/link/tx/lease", str(lease_ms))
session = zenoh.open(conf)
out = threading.Lock()

def say(line):
    with out:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

def on_cmd(sample):
    v, w = msgs.decode_twist(sample.payload.to_bytes())
    say(f"cmd {time.monotonic():.6f} {v!r} {w!r}")

sub = session.declare_subscriber(key_expr(t.cmd_vel, msgs.TWIST, ros), on_cmd)
odom = session.declare_publisher(key_expr(t.odom, msgs.ODOMETRY, ros))
cams = [(session.declare_publisher(key_expr(cfg.camera_topic(c), msgs.OBJECTS_STAMPED, ros)), c.name)
        for c in cfg.cameras]
lidar = session.declare_publisher(key_expr(t.lidar, msgs.POINTCLOUD2, ros))
say("ready")
k, next_t = 0, time.monotonic()
while True:
    now = time.time()
    odom.put(msgs.encode_odometry(msgs.OdomSample(now, 0.0, 0.0, 0.0, 0.0, 0.0)))
    if k % 5 == 0:
        for pub, name in cams:
            pub.put(msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(now, name, np.zeros((0, 3)))))
        lidar.put(msgs_sensors.encode_pointcloud(now, "livox_frame", np.ones((10, 3))))
    k += 1
    next_t += 0.02
    time.sleep(max(0.0, next_t - time.monotonic()))
"""


class RobotProcess:
    """``ROBOT_PROCESS`` running; ``cmds`` what it received, as (monotonic, v, omega)."""

    def __init__(self, port: int, lease_ms: int = 10_000) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", ROBOT_PROCESS, str(port), str(lease_ms)], cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.cmds: list[tuple[float, float, float]] = []
        self.output: list[str] = []
        self._ready = threading.Event()
        threading.Thread(target=self._pump, daemon=True).start()
        if not self._ready.wait(30.0):
            self.kill()
            raise AssertionError("robot process did not start:\n" + "".join(self.output))

    def _pump(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("cmd "):
                _, t, v, w = line.split()
                self.cmds.append((float(t), float(v), float(w)))
            else:
                self.output.append(line)
                if line.strip() == "ready":
                    self._ready.set()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()  # (also ends a SIGSTOPped process)
        self.proc.wait(10.0)


class PutRecorder:
    """Stands in for the link's cmd_vel publisher: every put, decoded, as (monotonic, v,
    omega), then passed on. With the link's only peer gone nothing receives cmd_vel, so
    what the link puts is what can be checked."""

    def __init__(self, link: ZenohLink) -> None:
        self._real = link._pub
        self.puts: list[tuple[float, float, float]] = []
        self.wall: dict[float, float] = {}  # monotonic put time -> wall time (time.time())
        link._pub = self

    def put(self, payload, **kwargs):
        t = time.monotonic()
        self.wall[t] = time.time()
        self.puts.append((t, *msgs.decode_twist(payload)))
        return self._real.put(payload, **kwargs)


class TrialLoop:
    """A ControlLoop on ``link`` with a series recorder; ``run_trial`` gets one running."""

    def __init__(self, link) -> None:
        self.events: list[tuple[float, str, int, dict]] = []
        self.recorder = SeriesRecorder()
        def on_event(kind, tid, data) -> None:
            self.events.append((time.monotonic(), kind, tid, data))

        self.loop = ControlLoop(link, [self.recorder], on_event=on_event)
        self.loop.start()

    def run_trial(self, tid: int, seconds: float = 0.6) -> None:
        """Arm trial ``tid`` (goal 8 m ahead, the robot's odometry never moves: it drives
        until the fault) and count down; back once it has run ``seconds``."""
        info = TrialInfo(trial_id=tid, participant_code="P01", variant_code="A", variant=None)
        self.loop.arm(TrialPlan(tid, info, Variant.SFM, params_for(Variant.SFM), timeout_s=120.0))
        self.loop.begin_countdown(tid)
        assert wait_for(lambda: (s := self.loop.status()["trial"]) and s["phase"] == "running"
                        and s["elapsed"] >= seconds, timeout=10.0), (self.loop.status(), self.events)

    def ended(self, timeout: float = 5.0) -> tuple[float, dict]:
        got = wait_for(lambda: [(t, d) for t, kind, _, d in self.events if kind == "ended"], timeout)
        assert got, f"the trial did not end: {self.events}"
        return got[0]

    def check_series_kept(self, tid: int, elapsed: float) -> None:
        """Nothing recorded before the fault is lost: one sample per tick (the loop ticks on
        50 Hz odometry) up to the abort, the trial's commands among them."""
        arr = self.recorder.take(tid)
        assert arr is not None, "the aborted trial's series was dropped"
        t = arr["t"]
        assert t.size >= 0.8 * 50 * elapsed and np.all(np.diff(t) > 0), (t.size, elapsed)
        assert t[-1] >= elapsed - 0.05
        assert np.max(arr["v_cmd"]) > 0.0  # it was driving

    def close(self) -> None:
        self.loop.stop()


def client_of(port: int, mode: str):
    """The link's config: ``mode`` (the robot.toml default is client) connecting to the
    robot's router only, perception in a thread."""
    cfg = link_config(port).with_zenoh(mode=mode)
    assert (cfg.safety.odom_timeout, cfg.safety.perception_timeout) == (ODOM_TIMEOUT, PERCEPTION_TIMEOUT)
    return cfg


@pytest.fixture
def short_countdown(monkeypatch):
    monkeypatch.setattr(app.control.trial_run, "COUNTDOWN_S", 0.2)  # the 3-2-1 is not what is tested here


def zero_run_start(cmds, after: float) -> float | None:
    """When the commands ``(t, v, omega, ...)`` after ``after`` went to zero for good: the
    first of the trailing run of zeros (None if the last one is not zero)."""
    later = [c for c in cmds if c[0] > after]
    if not later or later[-1][1:3] != (0.0, 0.0):
        return None
    moving = [i for i, c in enumerate(later) if c[1:3] != (0.0, 0.0)]
    return later[moving[-1] + 1 if moving else 0][0]


# ---------------------------------------------------------------- 1. the session is lost

@pytest.mark.parametrize("mode", ["client", "peer"])
def test_robot_router_killed_link_down_zero_and_trial_aborted(short_countdown, mode):
    port = free_port()
    robot = RobotProcess(port)
    link = ZenohLink(client_of(port, mode), perception=PassThrough(), goal=(8.0, 0.0))
    wire = PutRecorder(link)
    rig = TrialLoop(link)
    robot2 = None
    try:
        assert wait_for(lambda: link.health().ok, timeout=10.0), link.health().reasons
        rig.run_trial(1)
        assert wait_for(lambda: [c for c in robot.cmds if c[1] > 0.0]), "no trial command reached the robot"
        elapsed = rig.loop.status()["trial"]["elapsed"]

        t_kill = time.monotonic()
        robot.kill()  # the link's only zenoh neighbour dies
        t_end, ended = rig.ended()
        h = wait_for(lambda: (h := link.health()) and not h.link_up and h, timeout=1.0)
        assert h and not h.ok and h.reasons[0] == "link down", link.health()
        time.sleep(0.1)  # a few heartbeats into the outage

        # Zero within 200 ms of the death, and nothing but zero after it.
        zero_at = zero_run_start(wire.puts, t_kill)
        assert zero_at is not None, wire.puts[-5:]
        assert zero_at - t_kill < STOP_BOUND, f"zero put {(zero_at - t_kill) * 1e3:.0f} ms after the kill"
        # ... before odometry could even go stale: the zero is the link-down path's.
        last_odom = link.stats()["last_odom_arrival"]
        assert zero_at < last_odom + ODOM_TIMEOUT, (zero_at - last_odom)
        # The running trial aborted on link down (app/control/loop.py's link-down branch).
        assert ended["state"] == "aborted" and ended["phase"] == "running", ended
        assert ended["reason"].startswith("link fault: link down"), ended["reason"]
        assert t_end - t_kill < 1.0
        rig.check_series_kept(1, elapsed)

        # A robot on the same endpoint again: the link reconnects, and all the robot hears is
        # zero (the aborted trial stays aborted, no old command is replayed).
        robot2 = RobotProcess(port)
        assert wait_for(lambda: link.health().ok, timeout=10.0), link.health().reasons
        assert wait_for(lambda: len(robot2.cmds) >= 10, timeout=5.0)
        assert all(c[1:] == (0.0, 0.0) for c in robot2.cmds), robot2.cmds[:5]
        assert rig.loop.status()["trial"] is None and rig.loop.status()["mode"] == "idle"
    finally:
        rig.close()
        link.close()
        robot.kill()
        if robot2 is not None:
            robot2.kill()


def test_robot_router_frozen_stale_odometry_stops_it_before_zenoh_says_link_down(short_countdown):
    lease = 1.0  # [s] the router's (zenoh's default, and the bridge's, is 10 s)
    port = free_port()
    robot = RobotProcess(port, lease_ms=round(lease * 1e3))
    link = ZenohLink(client_of(port, "client"), perception=PassThrough(), goal=(8.0, 0.0))
    wire = PutRecorder(link)
    rig = TrialLoop(link)
    try:
        assert wait_for(lambda: link.health().ok, timeout=10.0), link.health().reasons
        rig.run_trial(1)
        assert wait_for(lambda: [c for c in robot.cmds if c[1] > 0.0]), "no trial command reached the robot"
        elapsed = rig.loop.status()["trial"]["elapsed"]

        t_stop = time.monotonic()
        robot.proc.send_signal(signal.SIGSTOP)  # alive to the kernel, silent to zenoh
        _, ended = rig.ended()
        h = link.health()
        # The transport is still up: the odometry watchdog stopped the robot.
        assert ended["state"] == "aborted" and ended["phase"] == "running", ended
        assert "stale odometry" in ended["reason"] and "link down" not in ended["reason"], ended["reason"]
        # The robot's own timestamp of the last odometry it published (its header stamp,
        # time.time() on the robot's side before the put), not the link's arrival time.
        last_stamp = link._odom[0].stamp
        time.sleep(0.1)
        zero_at = zero_run_start(wire.puts, t_stop)
        assert zero_at is not None, wire.puts[-5:]
        delay = wire.wall[zero_at] - (last_stamp + ODOM_TIMEOUT)
        print(f"\nlast odometry stamped by the robot -> zero put: {(delay + ODOM_TIMEOUT) * 1e3:.0f} ms")
        assert delay < HEARTBEAT, \
            f"zero put {delay * 1e3:.0f} ms after the robot's last odometry + {ODOM_TIMEOUT * 1e3:.0f} ms"
        rig.check_series_kept(1, elapsed)
        if h.link_up:  # (unless this machine took a whole lease to get here)
            assert not h.ok and any(r.startswith("stale odometry") for r in h.reasons), h

        # zenoh declares the session lost only when the router's lease runs out.
        assert wait_for(lambda: not link.health().link_up, timeout=5.0 * lease), link.health()
        t_down = time.monotonic() - t_stop
        assert t_down > 0.5 * lease, f"link down {t_down:.2f} s after the router froze"
        assert "link down" in link.health().reasons
        assert all(p[1:] == (0.0, 0.0) for p in wire.puts if p[0] >= zero_at)
    finally:
        # The robot first: with the router frozen, the link's session.close() would take
        # zenoh's ~10 s close timeout (the next test).
        robot.kill()
        rig.close()
        link.close()


def test_close_after_the_robot_went_silent_ends_perception_and_does_not_raise():
    # The robot frozen past its lease: zenoh's session close may then time out (~10 s) and
    # raise; close() still ends perception, and reports the timeout as a warning only.
    port = free_port()
    robot = RobotProcess(port, lease_ms=1000)
    link = ZenohLink(client_of(port, "client"), perception=PassThrough(), goal=(8.0, 0.0))
    try:
        assert wait_for(lambda: link.health().ok, timeout=10.0), link.health().reasons
        robot.proc.send_signal(signal.SIGSTOP)
        assert wait_for(lambda: not link.health().link_up, timeout=5.0), link.health()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # zenoh's timeout, if it came
            link.close()
        assert not link._runner.alive, "close() left the perception runner running"
    finally:
        robot.kill()
        link.close()


def test_close_reports_a_failing_session_close_as_a_warning_and_ends_perception(monkeypatch):
    # The path above, made certain: zenoh's close raising its timeout error.
    port = free_port()
    robot = RobotProcess(port)
    link = ZenohLink(client_of(port, "client"), perception=PassThrough(), goal=(8.0, 0.0))

    class TimingOut:
        """The link's session, whose close() closes it and then raises as zenoh's timeout does."""

        def __init__(self, session) -> None:
            self._session = session

        def __getattr__(self, name):
            return getattr(self._session, name)

        def close(self) -> None:
            self._session.close()
            raise zenoh.ZError("close operation timed out!")

    monkeypatch.setattr(link, "_session", TimingOut(link._session))
    try:
        assert wait_for(lambda: link.health().ok, timeout=10.0), link.health().reasons
        with pytest.warns(RuntimeWarning, match="close operation timed out"):
            link.close()
        assert not link._runner.alive and not link.health().link_up
        link.close()  # idempotent: no second warning, no error
    finally:
        robot.kill()


# ---------------------------------------------------------------- 2. perception goes stale

class SensorRobot(Robot):
    """The in-process robot of test_zenoh_link, whose sensors can be silenced one by one
    (``muted``) while odometry goes on; ``last_put`` the last publication time per input."""

    def __init__(self, port, cfg) -> None:
        super().__init__(port, cfg)
        self.muted: set[str] = set()
        self.last_put: dict[str, float] = {}

    def put(self, source: str, payload: bytes) -> None:
        if source in self.muted:
            return
        t = time.monotonic()  # (before the put: a bound measured from it is the stricter)
        super().put(source, payload)
        self.last_put[source] = t


@pytest.fixture
def sensor_rig():
    port = free_port()
    cfg = link_config(port)
    robot = SensorRobot(port, cfg)
    robot.people = np.zeros((0, 3))  # nobody in view: a trial drives straight for its goal
    link = ZenohLink(cfg, perception=PassThrough(), goal=(8.0, 0.0))
    time.sleep(DECLARE_WAIT)
    yield robot, link
    link.close()
    robot.close()


def stale(link, source: str):
    h = link.health()
    return any(r.startswith(f"stale {source} (") for r in h.reasons) and h


@pytest.mark.parametrize("source", ["zed_left", "zed_right", "lidar"])
def test_stale_perception_sends_zero_within_200_ms(sensor_rig, source):
    robot, link = sensor_rig
    assert {c.name for c in link.config.cameras} == {"zed_left", "zed_right"}
    robot.start_feeding()
    assert wait_for(lambda: link.health().ok), link.health().reasons
    with commanding(link, 1.0):
        assert wait_for(lambda: any(c[1] == 1.0 for c in robot.commands()))
        robot.muted.add(source)  # this sensor stops; odometry and the other sensors go on
        h = wait_for(lambda: stale(link, source), timeout=2.0)
        t_asked = time.monotonic()
        assert h, link.health().reasons
        # The stale source is the oldest one: its last arrival at the link, no later than this.
        arrival = t_asked - link.health().perception_age
        assert not h.ok and h.link_up and not h.estop and h.odom_age < ODOM_TIMEOUT, h
        assert not any("odometry" in r for r in h.reasons), h.reasons
        time.sleep(0.2)  # the loop keeps asking for 1 m/s meanwhile
        last_frame = robot.last_put[source]
        cmds = robot.commands()
        zero_at = zero_run_start(cmds, last_frame)
        assert zero_at is not None, f"still moving after {source} went stale: {cmds[-3:]}"
        # It drove on while the frame was fresh: this zero is the staleness, not something earlier.
        assert any(c[1] == 1.0 for c in cmds if last_frame < c[0] < zero_at)
        since_frame = zero_at - last_frame
        since_stale = zero_at - (arrival + PERCEPTION_TIMEOUT)
        print(f"\n{source}: last frame -> zero on cmd_vel {since_frame * 1e3:.0f} ms "
              f"({since_stale * 1e3:.0f} ms after it went stale at the link)")
        # From the robot's own clock: its last frame's publication to the zero as it received
        # it, against the literal 300 ms and one heartbeat.
        assert since_frame < PERCEPTION_TIMEOUT + HEARTBEAT, \
            f"zero {since_frame * 1e3:.0f} ms after the last {source} frame (bound " \
            f"{(PERCEPTION_TIMEOUT + HEARTBEAT) * 1e3:.0f} ms)"
        assert stale(link, source)  # still named while it stays silent

        robot.muted.clear()  # the sensor is back: not latched, the loop drives again
        assert wait_for(lambda: link.health().ok, timeout=2.0), link.health().reasons
        t_back = time.monotonic()
        assert wait_for(lambda: [c for c in robot.commands() if c[0] > t_back and c[1] == 1.0])


def test_stale_perception_aborts_a_running_trial_with_the_reason(sensor_rig, short_countdown):
    robot, link = sensor_rig
    robot.start_feeding()
    assert wait_for(lambda: link.health().ok), link.health().reasons
    rig = TrialLoop(link)
    try:
        rig.run_trial(1)
        assert wait_for(lambda: [c for c in robot.commands() if c[1] > 0.0])
        elapsed = rig.loop.status()["trial"]["elapsed"]
        robot.muted.add("lidar")
        _, ended = rig.ended()
        assert ended["state"] == "aborted" and ended["phase"] == "running", ended
        reason = ended["reason"]
        assert reason.startswith("link fault: ") and "stale lidar (" in reason and "odometry" not in reason, reason
        last_frame = robot.last_put["lidar"]
        time.sleep(0.1)
        zero_at = zero_run_start(robot.commands(), last_frame)
        assert zero_at is not None, robot.commands()[-5:]
        assert zero_at - last_frame < PERCEPTION_TIMEOUT + HEARTBEAT, \
            f"zero {(zero_at - last_frame) * 1e3:.0f} ms after the last lidar frame"
        rig.check_series_kept(1, elapsed)
        assert link.health().odom_age < ODOM_TIMEOUT  # odometry went on: perception's fault alone
    finally:
        rig.close()
