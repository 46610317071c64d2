"""Perception runners: the child process gives what the in-process thread gives, and its
faults (a perception exception, its own death) reach the link as faults.

Inputs are real CDR payloads (ZED ObjectsStamped, PointCloud2 from the emulator's
Mid-360 model) into the production pipeline; the child is a real process.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from robot_link.config import LidarExtrinsics
from robot_link.emulator.sensors import LidarParams as EmuLidar
from robot_link.emulator.sensors import lidar_scan
from robot_link.perception import Perception
from robot_link.perception import process as perception_process
from robot_link.perception.process import ProcessRunner
from robot_link.perception.runner import PROCESS, ThreadRunner
from robot_link.ros import msgs_sensors
from tests.robot_link.linktest_support import wait_for

WALLS = np.array([[[-5.0, -1.6], [15.0, -1.6]], [[-5.0, 1.6], [15.0, 1.6]]])
T0 = 1000.0  # monotonic time of the first sample [s]; headers use the same clock here


class Outcomes:
    """The runner's report callback: every Outcome, thread-safe."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items = []

    def __call__(self, outcome) -> None:
        with self.lock:
            self.items.append(outcome)

    def kinds(self, source=None):
        with self.lock:
            return [o.kind for o in self.items if source is None or o.source == source]

    def wait(self, n, timeout=20.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end and len(self.kinds()) < n:
            time.sleep(0.01)
        return len(self.kinds()) >= n


class Exploding(Perception):
    """The pipeline, but every lidar sweep raises (a perception bug)."""

    def update_lidar(self, points, stamp, robot_pose):
        raise ZeroDivisionError("lidar stage bug")


class SlowFrames(Perception):
    """The pipeline, but each camera frame takes 50 ms: frames stay in flight in the child."""

    def update_cameras(self, *args):
        time.sleep(0.05)
        super().update_cameras(*args)


class ResetFails(Perception):
    def reset(self):
        if getattr(self, "started", False):
            raise RuntimeError("tracker busy")
        self.started = True
        super().reset()


class SlowToLoad(Perception):
    """The pipeline, but loading it in the child takes 3 s (more than a reset's own timeout)."""

    def __setstate__(self, state):
        time.sleep(3.0)
        self.__dict__.update(state)


def camera_payload(t: float, person_robot_xy) -> bytes:
    x, y = person_robot_xy  # zed_left at yaw 33°, so a person ahead-left is in view
    c, s = math.cos(math.radians(-33.0)), math.sin(math.radians(-33.0))
    cam = [c * (x - 0.2) - s * (y - 0.06), s * (x - 0.2) + c * (y - 0.06), 0.1]
    return msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(t, "zed_left", [cam]))


def lidar_payload(t: float, pose, person_xy) -> bytes:
    scan = lidar_scan(np.random.default_rng(int(t * 10)), pose, LidarExtrinsics(), WALLS,
                      np.array([person_xy]), EmuLidar(n_rays=3000))
    return msgs_sensors.encode_pointcloud(t, "livox_frame", scan.points)


def feed(runner, seconds=1.5):
    """Robot driving +x at 0.5 m/s; a person walking toward it at 1 m/s: 50 Hz odom, 10 Hz sensors.
    Returns the number of frames submitted."""
    frames = 0
    for k in range(int(seconds * 50)):
        t = T0 + k * 0.02
        x = 0.5 * (t - T0)
        runner.odom(t, t, x, 0.0, 0.0)
        if k % 5 == 0:
            person = (6.0 - 1.0 * (t - T0), 0.8)
            runner.submit("zed_left", camera_payload(t, (person[0] - x, person[1])), t)
            runner.submit("lidar", lidar_payload(t, (x, 0.0, 0.0), person), t)
            frames += 2
    return frames


def runner_pair(perception_cls=Perception):
    a, b = Outcomes(), Outcomes()
    thread = ThreadRunner(perception_cls(seed=3), None, a, queue_len=64)
    process = ProcessRunner(perception_cls(seed=3), None, b, queue_len=64)
    return (thread, a), (process, b)


def test_the_process_runner_gives_what_the_thread_runner_gives():
    (thread, a), (process, b) = runner_pair()
    try:
        n = feed(thread)
        assert feed(process) == n
        assert a.wait(n) and b.wait(n)
        assert a.kinds() == b.kinds() and set(a.kinds()) == {"ok"}
        now = T0 + 1.6  # after the last frame: both extrapolate to it
        ids_t, pos_t, vel_t, st_t = thread.pedestrians(now)
        ids_p, pos_p, vel_p, st_p = process.pedestrians(now)
        assert len(ids_t) == 1, "the person must be tracked"
        np.testing.assert_array_equal(ids_p, ids_t)
        np.testing.assert_allclose(pos_p, pos_t, atol=1e-9)
        np.testing.assert_allclose(vel_p, vel_t, atol=1e-12)
        assert st_p == st_t
        walls_t, sw_t = thread.walls(now)
        walls_p, sw_p = process.walls(now)
        assert walls_t.shape[0] >= 2
        np.testing.assert_allclose(walls_p, walls_t, atol=1e-12)
        assert sw_p == sw_t
        # The extrapolation is the tracker's constant-velocity prediction, at any later time.
        later = now + 0.25
        np.testing.assert_allclose(process.pedestrians(later)[1], thread.pedestrians(later)[1], atol=1e-9)
        np.testing.assert_allclose(process.pedestrians(later)[1] - pos_p, 0.25 * vel_p, atol=1e-9)
        assert thread.alive and process.alive
    finally:
        thread.close()
        process.close()
    assert not process.alive and process.process.returncode == 0


def test_outcomes_name_what_happened_to_each_payload():
    got = Outcomes()
    runner = ProcessRunner(Perception(), None, got)
    try:
        runner.submit("zed_left", camera_payload(T0, (3.0, 0.5)), T0)  # before any odometry
        runner.submit("lidar", b"\x00\x01\x00\x00garbage", T0)
        assert got.wait(2)
        assert got.kinds() == ["unplaced", "rejected"]
        assert got.items[1].message and got.items[1].source == "lidar"
        runner.odom(T0, T0, 0.0, 0.0, 0.0)
        runner.submit("zed_left", camera_payload(T0, (3.0, 0.5)), T0 + 0.01)
        assert got.wait(3) and got.kinds()[2] == "ok" and got.items[2].arrived == T0 + 0.01
    finally:
        runner.close()


@pytest.mark.parametrize("kind", [ThreadRunner, ProcessRunner])
def test_a_perception_exception_is_a_fault_of_that_source(kind):
    got = Outcomes()
    runner = kind(Exploding(), None, got)
    try:
        runner.odom(T0, T0, 0.0, 0.0, 0.0)
        runner.submit("lidar", lidar_payload(T0, (0.0, 0.0, 0.0), (4.0, 0.0)), T0)
        runner.submit("zed_left", camera_payload(T0, (3.0, 0.5)), T0)
        assert got.wait(2)
        assert [(o.source, o.kind) for o in got.items] == [("lidar", "fault"), ("zed_left", "ok")]
        assert "ZeroDivisionError: lidar stage bug" in got.items[0].message
        assert runner.alive
    finally:
        runner.close()


def test_reset_forgets_at_once_and_ignores_results_from_before_it():
    got = Outcomes()
    runner = ProcessRunner(SlowFrames(), None, got, queue_len=64)
    try:
        n = feed(runner, seconds=1.0)
        assert got.wait(n)
        assert len(runner.pedestrians(T0 + 1.0)[0]) == 1 and runner.walls(T0 + 1.0)[0].shape[0] >= 2
        t = T0 + 1.0
        for k in range(4):  # still tracking the person: results that would bring the track back
            runner.submit("zed_left", camera_payload(t + 0.02 * k, (4.5, 0.8)), t + 0.02 * k)
        assert got.wait(n + 1)  # the child is working through them: the rest are in the pipe
        runner.reset()  # returns once the child has reset, after the in-flight frames' results came in
        assert n + 1 <= len(got.kinds()) <= n + 4  # (any frame not yet sent was dropped by the reset)
        ids, pos, _, stamp = runner.pedestrians(t + 0.1)
        assert ids.shape == (0,) and pos.shape == (0, 2) and stamp == -math.inf
        assert runner.walls(t + 0.1)[1] == -math.inf
        # New frames after the reset are taken up again (the odometry history is kept).
        k = len(got.kinds())
        runner.odom(t, t, 0.5, 0.0, 0.0)
        runner.submit("lidar", lidar_payload(t, (0.5, 0.0, 0.0), (5.0, 0.8)), t)
        assert got.wait(k + 1)
        assert wait_for(lambda: runner.walls(t)[0].shape[0] >= 2, timeout=10.0)
    finally:
        runner.close()


def test_a_failing_reset_raises_with_the_reason_and_perception_goes_on():
    got = Outcomes()
    runner = ProcessRunner(ResetFails(), None, got)
    try:
        with pytest.raises(RuntimeError, match=r"perception reset failed \(RuntimeError: tracker busy\)"):
            runner.reset()
        assert runner.alive
        runner.odom(T0 + 0.1, T0 + 0.1, 0.0, 0.0, 0.0)
        runner.submit("zed_left", camera_payload(T0 + 0.1, (3.0, 0.5)), T0 + 0.1)
        assert got.wait(1) and got.kinds() == ["ok"]  # perception goes on after the failed reset
        runner.process.kill()
        assert wait_for(lambda: not runner.alive, timeout=10.0)
        with pytest.raises(RuntimeError, match="perception reset failed .*not running"):
            runner.reset()
    finally:
        runner.close()


def test_a_reset_while_the_child_is_still_starting_waits_for_it():
    got = Outcomes()
    runner = ProcessRunner(SlowToLoad(), None, got)
    try:
        t0 = time.monotonic()
        runner.reset()  # an arm right after `serve` started: the child is still loading
        assert time.monotonic() - t0 > perception_process.RESET_TIMEOUT
        runner.odom(T0, T0, 0.0, 0.0, 0.0)
        runner.submit("zed_left", camera_payload(T0, (3.0, 0.5)), T0)
        assert got.wait(1) and got.kinds() == ["ok"]
    finally:
        runner.close()


def test_a_child_that_never_gets_ready_fails_the_reset_with_that_reason(monkeypatch):
    monkeypatch.setattr(perception_process, "STARTUP_TIMEOUT", 0.5)
    runner = ProcessRunner(SlowToLoad(), None, Outcomes())
    try:
        with pytest.raises(RuntimeError, match=r"perception reset failed \(the perception process is still "
                                               r"starting, \d+\.\d s after launch\)"):
            runner.reset()
    finally:
        runner.close()


def test_a_dead_perception_process_is_reported_as_a_fault():
    got = Outcomes()
    runner = ProcessRunner(Perception(), None, got)
    try:
        assert runner.alive
        runner.process.kill()
        assert got.wait(1)
        fault = got.items[-1]
        assert fault.source == PROCESS and fault.kind == "fault"
        assert f"exit code {-signal.SIGKILL}" in fault.message
        assert not runner.alive
        runner.submit("lidar", b"x", T0)  # nothing raises into the link after the death
        runner.odom(T0, T0, 0.0, 0.0, 0.0)
    finally:
        runner.close()


def test_the_perception_process_exits_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", textwrap.dedent("""
        import time
        from robot_link.perception import Perception
        from robot_link.perception.process import ProcessRunner
        r = ProcessRunner(Perception(), None, lambda o: None)
        print(r.process.pid, flush=True)
        time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True, cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
    try:
        child = int(parent.stdout.readline())
        os.kill(child, 0)  # alive
        parent.kill()
        parent.wait()
        assert wait_for(lambda: not pid_alive(child), timeout=10.0), "the orphaned child kept running"
    finally:
        parent.kill()


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by init) counts as gone.
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def test_an_unpicklable_perception_is_a_clear_error():
    perception = Perception()
    perception.hook = lambda: None
    with pytest.raises(ValueError, match=r"cannot be pickled .*\[perception\] process = false"):
        ProcessRunner(perception, None, Outcomes())


def test_a_full_queue_drops_the_oldest_payload_and_counts_it():
    release = threading.Event()

    class Slow(Perception):
        def update_cameras(self, *args):
            release.wait(5.0)
            super().update_cameras(*args)

    got = Outcomes()
    runner = ThreadRunner(Slow(), None, got, queue_len=2)
    try:
        runner.odom(T0, T0, 0.0, 0.0, 0.0)
        runner.submit("zed_left", camera_payload(T0, (3.0, 0.5)), T0)  # taken by the worker, blocks
        assert wait_for(lambda: not runner._queue, timeout=10.0)  # the worker holds it
        for k in range(1, 5):
            runner.submit("zed_left", camera_payload(T0, (3.0, 0.5)), T0 + k)
        assert runner.dropped == 2
        release.set()
        assert got.wait(3)
        assert [o.arrived for o in got.items] == [T0, T0 + 3, T0 + 4]
    finally:
        release.set()
        runner.close()


def test_the_lidar_mount_is_applied_before_perception():
    class Keep(Perception):
        def update_lidar(self, points, stamp, robot_pose):
            self.seen = points

    perception = Keep()
    runner = ThreadRunner(perception, LidarExtrinsics(x=0.1, y=-0.2, z=0.45, yaw=math.pi / 2), Outcomes())
    try:
        runner.odom(T0, T0, 0.0, 0.0, 0.0)
        runner.submit("lidar", msgs_sensors.encode_pointcloud(T0, "l", np.array([[1.0, 0.0, 0.3]])), T0)
        assert wait_for(lambda: hasattr(perception, "seen"), timeout=10.0)
        np.testing.assert_allclose(perception.seen, [[0.1, 0.8, 0.3]], atol=1e-6)
    finally:
        runner.close()


def test_the_child_runs_at_the_niceness_asked_for():
    runner = ProcessRunner(Perception(), None, Outcomes(), nice=7)
    try:
        own = os.getpriority(os.PRIO_PROCESS, 0)
        assert wait_for(lambda: os.getpriority(os.PRIO_PROCESS, runner.process.pid) == min(19, own + 7), timeout=10.0)
    finally:
        runner.close()
