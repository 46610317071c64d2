"""What arming a trial on the zenoh link decides, over real zenoh on loopback: whether the
trial is simulated (``pedsafe emulate``'s liveliness token, ``ZenohLink.simulated``, read
at each arm) and where its goal is (robot.toml ``[trial] goal``: re-anchored to the robot's
pose at arm, or fixed in odom).

The robot side is a peer session listening on a free port that publishes odometry at a
pose the test sets, both cameras and the lidar (so the link is healthy and a trial can be
armed); it declares the emulator's token when a test says so. The link connects to it in
peer mode, multicast scouting off, perception in a thread.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from app.lab.service import Lab
from app.lab.trial_world import anchored_goal
from app.store.repository import Store
from app.store.rows import TrialRow
from app.study.protocol import ProtocolError
from nav_core.scenarios import SCENARIOS, make_scenario
from robot_link.config import PerceptionSettings, TrialSettings, input_keys, load_config
from robot_link.emulator.core import CONTROL_PREFIX
from robot_link.emulator.presence import ALIVE_KEY
from robot_link.ros import msgs, msgs_sensors
from robot_link.zenoh.link import ZenohLink
from tests.robot_link.linktest_support import free_port, listening_peer, wait_for

PERSON = dict(code="P01", age=30, gender="female", experience="none", trust=4, consent=True)
GONE_WITHIN = 5.0  # [s] bound on noticing the token gone (zenoh reports it at once on loopback)


class Quiet:
    """Perception that takes every frame and sees nobody (the link's health is what matters)."""

    def update_cameras(self, *args) -> None:
        pass

    def update_lidar(self, *args) -> None:
        pass

    def reset(self) -> None:
        pass

    def pedestrians(self, now):
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2)), -math.inf

    def walls(self, now):
        return np.zeros((0, 2, 2)), -math.inf


class Robot:
    """The robot side: odometry at ``pose`` (50 Hz), cameras and lidar (10 Hz), and on
    ``declare_token()`` the liveliness token ``pedsafe emulate`` declares."""

    def __init__(self, port: int, cfg) -> None:
        self.session = listening_peer(port)
        self.cfg = cfg
        self.pubs = {name: self.session.declare_publisher(key)
                     for name, key in input_keys(cfg, subscribe=False).items()}
        self.pose = (0.0, 0.0, 0.0)
        self.twist = (0.0, 0.0)  # (v [m/s], ω [rad/s]) the odometry reports
        self.token = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def declare_token(self) -> None:
        self.token = self.session.liveliness().declare_token(ALIVE_KEY)

    def feed(self) -> Robot:
        def run() -> None:
            k = 0
            while not self._stop.is_set():
                now = time.time()
                self.pubs["odom"].put(msgs.encode_odometry(msgs.OdomSample(now, *self.pose, *self.twist)))
                if k % 5 == 0:
                    for cam in self.cfg.cameras:
                        self.pubs[cam.name].put(msgs_sensors.encode_objects(
                            msgs_sensors.make_camera_objects(now, f"{cam.name}_left_camera_frame", [])))
                    self.pubs["lidar"].put(msgs_sensors.encode_pointcloud(now, "livox_frame", np.ones((10, 3))))
                k += 1
                self._stop.wait(0.02)
        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if not self.session.is_closed():
            self.session.close()


def link_config(port: int, goal: str = "arm"):
    cfg = load_config().with_zenoh(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), listen=(),
                                   multicast_scouting=False)
    return replace(cfg, perception=PerceptionSettings(process=False), trial=TrialSettings(goal=goal))


@pytest.fixture
def rig():
    """(robot, open_link): the robot side listening; ``open_link(goal=...)`` connects a link to it."""
    port = free_port()
    robot = Robot(port, link_config(port))
    links: list[ZenohLink] = []

    def open_link(goal: str = "arm") -> ZenohLink:
        links.append(ZenohLink(link_config(port, goal), perception=Quiet(), goal=(30.0, 0.0)))
        return links[-1]
    yield robot, open_link
    for link in links:
        link.close()
    robot.close()


@pytest.fixture
def lab_on(tmp_path):
    """``lab_on(link)``: a Lab on ``link`` (as ``pedsafe serve --link zenoh`` builds it) with one
    participant; yields (lab, the participant's first trial id)."""
    labs: list[Lab] = []

    def make(link) -> tuple[Lab, int]:
        lab = Lab(Store.open(tmp_path / "data"), link, simulated=False)
        lab.open()
        labs.append(lab)
        p = lab.store.add_participant(PERSON)
        return lab, lab.store.trials(p.id)[0].id
    yield make
    for lab in labs:
        lab.close()


def arm_refused(lab: Lab, tid: int) -> str:
    """Why arming is refused, once the refusal is not a late sensor frame's (a loaded machine)."""
    def attempt():
        try:
            lab.arm(tid)
        except ProtocolError as exc:
            return None if "not healthy" in str(exc) else str(exc)
        raise AssertionError(f"trial {tid} was armed")
    return wait_for(attempt, timeout=30, step=0.05)


def arm(lab: Lab, tid: int) -> TrialRow:
    """Arm once the link is healthy (a sensor frame late on a loaded machine refuses it)."""
    def attempt():
        wait_for(lambda: lab.link.health().ok, timeout=20)
        try:
            return lab.arm(tid)
        except ProtocolError as exc:
            if "not healthy" not in str(exc):
                raise
            return None
    out = wait_for(attempt, timeout=30, step=0.05)
    assert out, lab.link.health().reasons
    return out


# ---------------------------------------------------------------- the emulator's token

def test_the_token_is_the_emulators_outside_the_ros_key_space():
    assert f"{CONTROL_PREFIX}/alive" == ALIVE_KEY  # the key robot_link.emulator.node declares


def test_a_token_declared_before_the_link_opened_means_simulated(rig):
    robot, open_link = rig
    robot.declare_token()
    link = open_link()
    assert wait_for(lambda: link.simulated, timeout=GONE_WITHIN)  # the subscriber's history


def test_the_token_undeclared_means_real_again_within_a_bounded_time(rig):
    robot, open_link = rig
    robot.declare_token()
    link = open_link()
    assert wait_for(lambda: link.simulated, timeout=GONE_WITHIN)
    robot.token.undeclare()  # the emulator gone, the robot's session (the real robot's) still there
    t0 = time.monotonic()
    assert wait_for(lambda: not link.simulated, timeout=GONE_WITHIN)
    print(f"\ntoken undeclared -> simulated False after {(time.monotonic() - t0) * 1e3:.0f} ms")
    assert link.health().link_up


def test_a_token_declared_after_the_link_opened_means_simulated(rig):
    robot, open_link = rig
    link = open_link()
    assert wait_for(lambda: link.health().link_up, timeout=GONE_WITHIN)
    time.sleep(0.3)  # declarations propagated: no token, no emulator
    assert not link.simulated
    robot.declare_token()
    assert wait_for(lambda: link.simulated, timeout=GONE_WITHIN)


def test_the_emulators_session_gone_means_real(rig):
    robot, open_link = rig
    robot.declare_token()
    link = open_link()
    assert wait_for(lambda: link.simulated, timeout=GONE_WITHIN)
    robot.close()  # as a killed `pedsafe emulate`: the session and its token go at once
    assert wait_for(lambda: not link.simulated, timeout=GONE_WITHIN)


# ---------------------------------------------------------------- labelled at each arm

def test_trials_are_labelled_as_the_robot_is_at_arm_and_start_refuses_a_changed_robot(rig, lab_on):
    robot, open_link = rig
    robot.feed()
    lab, tid = lab_on(open_link())
    assert not lab.simulated and lab.status()["simulated"] is False
    robot.declare_token()  # `pedsafe emulate` comes up after the console
    assert wait_for(lambda: lab.status()["simulated"], timeout=GONE_WITHIN)
    assert arm(lab, tid).simulated is True
    robot.token.undeclare()  # ... and gives way to the real robot before the trial starts
    assert wait_for(lambda: not lab.status()["simulated"], timeout=GONE_WITHIN)
    with pytest.raises(ProtocolError, match="armed on the emulator, which has changed"):
        lab.start(tid)
    lab.disarm(tid)
    assert arm(lab, tid).simulated is False  # armed again: a real robot's trial
    lab.disarm(tid)


# ---------------------------------------------------------------- the goal at arm

def test_arm_reanchors_the_goal_to_the_robots_pose(rig, lab_on):
    robot, open_link = rig
    robot.pose = (2.0, -0.5, 0.3)  # drifted odometry, the robot put back roughly
    robot.feed()
    link = open_link()
    lab, tid = lab_on(link)
    arm(lab, tid)
    s = make_scenario("facing")  # the study's scenario, as the link's first goal comes from it
    dx, dy = s.robot_goal  # (30, 0) from the start mark: the origin, heading +x
    c, sn = math.cos(0.3), math.sin(0.3)
    expected = [2.0 + c * dx - sn * dy, -0.5 + sn * dx + c * dy]
    assert link.observe().goal == pytest.approx(expected, abs=1e-9)
    assert np.hypot(*(link.observe().goal - (2.0, -0.5))) == pytest.approx(np.hypot(dx, dy))
    logged = [e["detail"] for e in lab.store.events(tid) if e["kind"] == "arm"]
    assert logged[-1]["goal"] == pytest.approx(expected)  # in the audit log too, with the pose
    assert logged[-1]["pose"] == pytest.approx([2.0, -0.5, 0.3])
    lab.disarm(tid)
    robot.pose = (-1.0, 0.4, -0.2)  # the next trial: re-anchored again
    time.sleep(0.1)
    arm(lab, tid)
    c, sn = math.cos(-0.2), math.sin(-0.2)
    assert link.observe().goal == pytest.approx([-1.0 + c * dx - sn * dy, 0.4 + sn * dx + c * dy], abs=1e-9)
    lab.disarm(tid)


def test_arm_mode_refuses_a_robot_still_moving(rig, lab_on):
    robot, open_link = rig
    robot.pose, robot.twist = (2.0, -0.5, 0.3), (0.0, 0.2)  # still turning after the teleop
    robot.feed()
    link = open_link()
    link.set_goal((5.0, 5.0))
    lab, tid = lab_on(link)
    wait_for(lambda: link.health().ok, timeout=20)
    with pytest.raises(ProtocolError, match="still moving"):
        lab.arm(tid)
    assert lab.store.trial(tid).state == "scheduled"
    assert link.observe().goal == pytest.approx([5.0, 5.0])  # left alone
    robot.twist = (0.0, 0.0)  # stopped: armed, the goal placed from where it stands
    time.sleep(0.1)
    arm(lab, tid)
    assert np.hypot(*(link.observe().goal - (2.0, -0.5))) == pytest.approx(30.0)
    lab.disarm(tid)


def test_odom_mode_keeps_the_goal_fixed_in_odom(rig, lab_on):
    robot, open_link = rig
    robot.pose = (0.15, -0.15, math.radians(8))  # placed by hand: on the mark, within tolerance
    robot.feed()
    link = open_link(goal="odom")
    link.set_goal((5.0, 5.0))  # whatever it was: the study's scenario sets it at arm
    lab, tid = lab_on(link)
    arm(lab, tid)
    assert link.observe().goal == pytest.approx(make_scenario("facing").robot_goal)
    logged = [e["detail"] for e in lab.store.events(tid) if e["kind"] == "arm"]
    assert logged[-1]["goal"] == pytest.approx([30.0, 0.0])
    assert logged[-1]["pose"] == pytest.approx([0.15, -0.15, math.radians(8)], abs=1e-6)
    lab.disarm(tid)


def test_arm_refuses_a_robot_off_the_start_mark_with_409_naming_the_offset(rig, tmp_path):
    """The robot left at the last trial's goal (30 m ahead, turned back, as after a trial
    with the goal fixed in odom): arming it would "finish" the trial on its first tick."""
    from fastapi.testclient import TestClient

    from app.web.server import ServerConfig, create_app

    robot, open_link = rig
    robot.pose = (29.6, 0.4, math.radians(170))
    robot.feed()
    link = open_link(goal="odom")
    cfg = ServerConfig(data_dir=tmp_path / "data", password="pw-start-mark", link_factory=lambda c, s: link)
    with TestClient(create_app(cfg), base_url="http://127.0.0.1") as client:  # a Host the server answers
        h = {"Authorization": f"Bearer {client.post('/api/login', json={'password': 'pw-start-mark'}).json()['token']}"}
        p = client.post("/api/participants", json=PERSON, headers=h).json()
        tid = p["schedule"][0]["trial_id"]
        # (a sensor frame late on a loaded machine refuses it as "not healthy": asked again)
        r = wait_for(lambda: "not healthy" not in (x := client.post(f"/api/trials/{tid}/arm", headers=h)).text
                     and x, timeout=30, step=0.05)
        assert r.status_code == 409, r.text
        detail = r.json()["detail"]
        # Independently: hypot(29.6, 0.4) = 29.60 m; 170° stays 170° (in (-180, 180]).
        assert detail.startswith(f"cannot arm P01 trial 1 of 20: the robot is {math.hypot(29.6, 0.4):.2f} m "
                                 "from the start mark"), detail
        assert "+29.60 m ahead, +0.40 m left" in detail and "turned +170°" in detail, detail
        assert "tolerance 0.25 m, 10°" in detail and "teleop" in detail, detail
        assert client.get(f"/api/trials/{tid}", headers=h).json()["state"] == "scheduled"
        # Driven back onto the mark, facing +x within 0.25 m and 10°: the same trial arms.
        robot.pose = (0.1, 0.05, math.radians(-4))
        time.sleep(0.2)
        r = wait_for(lambda: (x := client.post(f"/api/trials/{tid}/arm", headers=h)).status_code == 200 and x,
                     timeout=30, step=0.1)
        assert r.json()["state"] == "armed"
        client.post(f"/api/trials/{tid}/disarm", headers=h)


def test_anchored_goal_is_the_goal_seen_from_the_robot():
    assert anchored_goal((10.0, 0.0), (1.0, 2.0, math.pi / 2)) == pytest.approx([1.0, 12.0])  # facing +y
    assert anchored_goal((10.0, 0.0), (0.0, 0.0, 0.0)) == pytest.approx([10.0, 0.0])  # on the mark
    assert anchored_goal((10.0, 0.0), (3.0, 4.0, math.pi)) == pytest.approx([-7.0, 4.0])  # turned back
    assert anchored_goal((30.0, 0.5), (0.0, -0.1, 0.0)) == pytest.approx([30.0, 0.4])  # placed off the mark


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_starts_the_robot_on_the_origin_heading_x(name):
    # anchored_goal takes the scenario's goal from this start mark; the jitter is the placement.
    for seed in range(20):
        x, y, theta = make_scenario(name, seed).robot_start
        assert x == 0.0 and theta == 0.0 and abs(y) <= 0.1


def test_put_back_is_the_emulators_reset_and_refused_on_a_real_robot(rig, lab_on):
    """The robot side answers the emulator's reset key as ``pedsafe emulate`` does (the
    robot back on the mark, odometry restarted there); the lab asks it only while the
    emulator's token says the robot is emulated."""
    robot, open_link = rig
    robot.pose = (29.6, 0.4, math.radians(170))  # at the last trial's goal
    asked: list[dict] = []

    def on_reset(query) -> None:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        asked.append(json.loads(raw) if raw else {})
        robot.pose = (0.0, 0.0, 0.0)
        query.reply(query.key_expr, json.dumps({"peds_active": False}))

    queryable = robot.session.declare_queryable(f"{CONTROL_PREFIX}/reset", on_reset)
    robot.feed()
    link = open_link(goal="odom")
    lab, tid = lab_on(link)
    wait_for(lambda: link.health().ok, timeout=20)
    assert not lab.can_put_back()
    with pytest.raises(ProtocolError, match="only the emulator"):
        lab.put_back()  # a real robot: driven back by teleop, never reset
    assert asked == []
    assert "from the start mark" in arm_refused(lab, tid)
    robot.declare_token()
    wait_for(lambda: lab.can_put_back(), timeout=GONE_WITHIN)
    out = lab.put_back()
    assert asked == [{"scenario": "facing"}] and out["emulator"] == {"peds_active": False}
    assert [e["kind"] for e in lab.store.events()][-1] == "put_back"
    wait_for(lambda: abs(link.observe().robot.x) < 1e-6, timeout=10)
    assert arm(lab, tid).state == "armed"
    with pytest.raises(ProtocolError, match="cannot put the robot back: P01 trial 1 of 20 is armed"):
        lab.put_back()  # not under an armed trial
    lab.disarm(tid)
    queryable.undeclare()
