"""LoopThread paced by a sensor stream (``trigger``), its requests and stop, and ControlLoop's choice of pacing."""

from __future__ import annotations

import math
import threading
import time

import pytest

from app.control import ControlLoop
from app.loop_thread import PULL, WINDOW, LoopThread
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


class FakeTime:
    """Simulated time for the triggered loop: ``sleep`` and the stream's waits advance it, so
    the pacing logic is checked exactly, not against this machine's scheduler."""

    def __init__(self, stream_period: float | None, phase: float = 0.0) -> None:
        self.now = 0.0
        self.stream_period, self.phase = stream_period, phase

    def sleep(self, d: float) -> None:
        self.now += max(0.0, d)

    def newest(self) -> float:
        if self.stream_period is None or self.now < self.phase:
            return -math.inf
        return self.phase + math.floor((self.now - self.phase) / self.stream_period + 1e-9) * self.stream_period

    def wait_for_odometry(self, newer_than: float, timeout: float) -> float:
        if self.newest() > newer_than:
            return self.newest()
        nxt = math.inf if self.stream_period is None else \
            max(self.newest() + self.stream_period, self.phase)
        if nxt <= self.now + timeout:
            self.now = nxt
        else:
            self.now += timeout
        return self.newest()


def run_ticks(ft: FakeTime, n: int) -> list[float]:
    ticks: list[float] = []
    thread = LoopThread(None, PERIOD, "t", trigger=ft.wait_for_odometry, clock=lambda: ft.now, sleep=ft.sleep)

    def body():
        ticks.append(ft.now)
        if len(ticks) == n:
            thread._running.clear()
    thread.body = body
    thread._running.set()
    thread._run_triggered()  # on this thread, in simulated time
    return ticks


def test_a_silent_stream_still_gets_a_tick_per_period():
    ticks = run_ticks(FakeTime(None), 50)
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert max(abs(g - PERIOD) for g in gaps) < 1e-12  # each at its window's end, one period apart


def test_the_grid_locks_onto_a_stream_at_the_loops_rate_whatever_its_phase():
    for phase in (0.1 * PERIOD, 0.4 * PERIOD, 0.6 * PERIOD, 0.95 * PERIOD):
        ft = FakeTime(PERIOD, phase)
        ticks = run_ticks(ft, 200)
        # Locked: each late tick runs the moment its sample arrives.
        late = ticks[-50:]
        age = [t - (phase + math.floor((t - phase) / PERIOD + 1e-9) * PERIOD) for t in late]
        assert max(age) < 1e-6, (phase, max(age))
        mean = (ticks[-1] - ticks[-51]) / 50
        assert abs(mean - PERIOD) < 1e-9


def test_a_faster_stream_moves_the_rate_by_at_most_pull_times_window():
    ft = FakeTime(PERIOD / 2)
    ticks = run_ticks(ft, 400)
    mean = (ticks[-1] - ticks[100]) / (len(ticks) - 101)
    assert (1 - PULL * WINDOW) * PERIOD - 1e-9 <= mean <= PERIOD + 1e-9
    old_rule = 0.75 * PERIOD  # the first design ticked at 0.75 of a period on such a stream
    assert mean > old_rule + 0.2 * PERIOD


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
        deadline = time.monotonic() + 10.0
        while loop.stats.snapshot()["ticks"] < 5 and time.monotonic() < deadline:
            link.stream.sample()
            time.sleep(PERIOD)
    finally:
        loop.stop()
    assert link.stream.calls, "the running loop waits on the link's odometry"
    assert loop.stats.snapshot()["ticks"] >= 5


def test_a_request_that_timed_out_never_runs_later():
    entered, gate, ran = threading.Event(), threading.Event(), []
    thread = LoopThread(None, PERIOD, "t")

    def body():
        thread.run_pending()
        entered.set()
        gate.wait()
    thread.body = body
    thread.start()
    try:
        assert entered.wait(5.0)
        with pytest.raises(TimeoutError):
            thread.call_in_loop(lambda: ran.append(1), timeout=0.05)  # the tick is stuck
        gate.set()
        assert thread.call_in_loop(lambda: "next", timeout=5.0) == "next"  # the loop moved on
        assert ran == []
    finally:
        gate.set()
        thread.stop()


def test_a_thread_that_would_not_stop_is_kept_and_not_started_twice():
    gate = threading.Event()
    thread = LoopThread(lambda: gate.wait(), PERIOD, "t")
    thread.start()
    time.sleep(0.05)
    thread.stop(timeout=0.1)  # stuck in its tick
    assert thread.alive and thread.start() is False
    gate.set()
    thread.stop()
    assert not thread.alive and thread.start() is True
    thread.stop()
