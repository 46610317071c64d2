"""LoopThread paced by a sensor stream (``trigger``), and ControlLoop's choice of pacing."""

from __future__ import annotations

import math
import threading
import time

from app.control import ControlLoop
from app.loop_thread import EARLIEST, LoopThread
from app_fake_robot import FakeLink
from robot_link.base import OdometryTrigger

PERIOD = 0.02


class Stream:
    """A fake odometry stream: ``wait_for_odometry`` as ZenohLink's, samples pushed by hand."""

    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.arrival = -math.inf
        self.calls: list[tuple[float, float, float]] = []  # (newer_than, timeout, returned)
        self.fail = False

    def sample(self) -> None:
        with self.cv:
            self.arrival = time.monotonic()
            self.cv.notify_all()

    def wait_for_odometry(self, newer_than: float, timeout: float) -> float:
        if self.fail:
            raise OSError("link gone")
        with self.cv:
            self.cv.wait_for(lambda: self.arrival > newer_than, timeout)
            self.calls.append((newer_than, timeout, self.arrival))
            return self.arrival


def run_for(thread: LoopThread, seconds: float) -> None:
    thread.start()
    time.sleep(seconds)
    thread.stop()


def test_each_tick_waits_for_a_sample_newer_than_the_last_one_it_saw():
    stream, ticks = Stream(), []
    thread = LoopThread(lambda: ticks.append(time.monotonic()), PERIOD, "t", trigger=stream.wait_for_odometry)
    feeder_stop = threading.Event()

    def feed():
        while not feeder_stop.wait(PERIOD):
            stream.sample()

    feeder = threading.Thread(target=feed)
    feeder.start()
    run_for(thread, 0.5)
    feeder_stop.set()
    feeder.join()
    assert len(ticks) >= 5
    calls = stream.calls
    assert calls[0][0] == -math.inf
    # The token handed back is the next call's newer_than: no sample ticks twice.
    assert all(nxt[0] == prev[2] for prev, nxt in zip(calls, calls[1:]))
    assert all(0.0 <= timeout <= PERIOD for _, timeout, _ in calls)


def test_without_samples_the_loop_still_ticks_and_never_faster_than_its_bound():
    stream, ticks = Stream(), []
    thread = LoopThread(lambda: ticks.append(time.perf_counter()), PERIOD, "t", trigger=stream.wait_for_odometry)
    run_for(thread, 0.5)
    assert len(ticks) >= 5, "a silent stream must not stop the ticks (their watchdogs act)"
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert min(gaps) >= EARLIEST * PERIOD * 0.99


def test_a_stream_faster_than_the_loop_does_not_speed_it_up():
    stream, ticks = Stream(), []
    stream.sample()
    stream.arrival = math.inf  # every wait returns at once: as if samples came without end
    thread = LoopThread(lambda: ticks.append(time.perf_counter()), PERIOD, "t", trigger=stream.wait_for_odometry)
    run_for(thread, 0.5)
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert gaps and min(gaps) >= EARLIEST * PERIOD * 0.99


def test_a_failing_trigger_leaves_the_ticks_running():
    stream, ticks = Stream(), []
    stream.fail = True
    thread = LoopThread(lambda: ticks.append(1), PERIOD, "t", trigger=stream.wait_for_odometry)
    run_for(thread, 0.3)
    assert len(ticks) >= 3


class SyncedLink(FakeLink):
    def __init__(self) -> None:
        super().__init__()
        self.stream = Stream()
        self.wait_for_odometry = self.stream.wait_for_odometry


def test_the_control_loop_ticks_on_odometry_where_the_link_offers_it():
    link = SyncedLink()
    assert isinstance(link, OdometryTrigger) and not isinstance(FakeLink(), OdometryTrigger)
    assert ControlLoop(link)._thread.trigger == link.wait_for_odometry
    assert ControlLoop(link, sync_to_odometry=False)._thread.trigger is None
    assert ControlLoop(link, time_scale=5.0)._thread.trigger is None  # simulated time: its own clock
    assert ControlLoop(FakeLink())._thread.trigger is None
    loop = ControlLoop(link)
    loop.start()
    try:
        for _ in range(10):
            link.stream.sample()
            time.sleep(PERIOD)
    finally:
        loop.stop()
    assert link.stream.calls, "the running loop waits on the link's odometry"
    assert loop.stats.snapshot()["ticks"] >= 5
