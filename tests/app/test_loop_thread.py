"""LoopThread paced by a sensor stream (``trigger``), its requests and stop, and ControlLoop's choice of pacing."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from app.control.loop import ControlLoop
from app.control.thread import EARLY, LATE, PULL, LoopThread
from robot_link.base import OdometryTrigger
from robot_link.sim_link import SimLink
from tests.app.app_fake_robot import FakeLink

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
    """Simulated time for the triggered loop: ``sleep``, the stream's waits and each tick's
    ``cost`` advance it, so the pacing logic is checked exactly, not against this machine's
    scheduler. ``arrivals``: the odometry samples' arrival times [s], ascending."""

    def __init__(self, arrivals=(), cost: float = 0.0) -> None:
        self.now = 0.0
        self.arrivals = np.asarray(arrivals, dtype=float)
        self.cost = cost

    @classmethod
    def periodic(cls, period: float, phase: float = 0.0, n: int = 2000) -> FakeTime:
        return cls(phase + period * np.arange(n))

    def sleep(self, d: float) -> None:
        self.now += max(0.0, d)

    def newest(self, at: float | None = None) -> float:
        k = np.searchsorted(self.arrivals, self.now if at is None else at, side="right")
        return float(self.arrivals[k - 1]) if k else -math.inf

    def wait_for_odometry(self, newer_than: float, timeout: float) -> float:
        if self.newest() > newer_than:
            return self.newest()
        later = self.arrivals[self.arrivals > self.now]
        if later.size and later[0] <= self.now + timeout:
            self.now = float(later[0])
        else:
            self.now += timeout
        return self.newest()


def run_ticks(ft: FakeTime, n: int, stall_at: int | None = None) -> list[float]:
    """The times of ``n`` ticks (at their start); tick ``stall_at`` takes 3.5 periods."""
    ticks: list[float] = []
    thread = LoopThread(None, PERIOD, "t", trigger=ft.wait_for_odometry, clock=lambda: ft.now, sleep=ft.sleep)

    def body():
        ticks.append(ft.now)
        ft.now += 3.5 * PERIOD if len(ticks) == stall_at else ft.cost
        if len(ticks) == n:
            thread._running.clear()
    thread.body = body
    thread._running.set()
    thread._run_triggered()  # on this thread, in simulated time
    return ticks


def ages(ft: FakeTime, ticks) -> np.ndarray:
    """How long each tick's newest sample had been waiting when the tick ran [s]."""
    return np.array([t - ft.newest(t) for t in ticks])


def test_a_silent_stream_still_gets_a_tick_per_period():
    ticks = run_ticks(FakeTime(), 50)
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert max(abs(g - PERIOD) for g in gaps) < 1e-12  # each at its window's end, one period apart


def test_the_grid_locks_onto_a_stream_at_the_loops_rate_at_its_first_sample_whatever_its_phase():
    for phase in (0.1 * PERIOD, 0.4 * PERIOD, 0.6 * PERIOD, 0.95 * PERIOD):
        ft = FakeTime.periodic(PERIOD, phase)
        ticks = run_ticks(ft, 200)
        # Each tick runs the moment its own sample arrives, from the first on.
        assert ages(ft, ticks).max() < 1e-9, phase
        assert np.allclose(np.diff(ticks), PERIOD, atol=1e-9)


def test_a_late_sample_gets_its_tick_and_the_next_tick_waits_for_its_own_sample():
    k = np.arange(300)
    arrivals = PERIOD * k + np.where(k % 10 == 5, 0.4 * PERIOD, 0.0)  # late, within LATE
    arrivals = np.where(k % 10 == 7, arrivals + 0.7 * PERIOD, arrivals)  # later than LATE
    ft = FakeTime(np.sort(arrivals))
    ticks = np.array(run_ticks(ft, 250))
    a = ages(ft, ticks)
    own = np.array([ft.arrivals[np.searchsorted(ft.arrivals, t, side="right") - 1] for t in ticks])
    missed = a > LATE * PERIOD  # slot 7's tick: its window closed empty
    assert np.allclose(own[missed] % (10 * PERIOD), 6 * PERIOD, atol=1e-9)
    assert missed.sum() >= 20
    assert a[~missed].max() < 1e-9  # every other tick, the late slot 5 and slot 8 after the miss too
    # After the miss, the tick of slot 8 ran on sample 8, not on sample 7 that came after
    # slot 7's window: the grid is still on the stream, one tick per sample.
    after = np.flatnonzero(missed) + 1
    after = after[after < len(ticks)]
    assert np.allclose(own[after] % (10 * PERIOD), 8 * PERIOD, atol=1e-9)
    assert abs((ticks[-1] - ticks[0]) / (len(ticks) - 1) - PERIOD) < 1e-3 * PERIOD


def test_a_jittery_stream_gets_one_tick_per_sample_at_its_arrival():
    rng = np.random.default_rng(5)
    arrivals = PERIOD * np.arange(600) + rng.uniform(-0.05, 0.25, 600) * PERIOD  # within EARLY of the mean
    ft = FakeTime(np.sort(arrivals), cost=0.05 * PERIOD)
    ticks = run_ticks(ft, 550)
    assert ages(ft, ticks[1:]).max() < 1e-9
    assert abs((ticks[-1] - ticks[1]) / (len(ticks) - 2) - PERIOD) < 0.01 * PERIOD


def test_after_falling_behind_the_loop_restarts_on_the_streams_phase():
    phase = 0.3 * PERIOD
    ft = FakeTime.periodic(PERIOD, phase)
    ticks = run_ticks(ft, 100, stall_at=40)
    a = ages(ft, ticks)
    assert a[:40].max() < 1e-9
    assert a[41] < PERIOD  # the first tick after the stall runs on the newest sample waiting
    assert a[42:].max() < 1e-9  # and the next ones on their samples again at once


@pytest.mark.parametrize("stream_period", [PERIOD / 2, 0.8 * PERIOD, 1.25 * PERIOD])
def test_a_faster_or_slower_stream_moves_the_rate_by_at_most_pull_times_early(stream_period):
    ft = FakeTime.periodic(stream_period, n=4000)
    ticks = run_ticks(ft, 400)
    mean = (ticks[-1] - ticks[100]) / (len(ticks) - 101)
    assert abs(mean - PERIOD) <= PULL * EARLY * PERIOD + 1e-9
    old_rule = 0.75 * PERIOD  # the first design ticked at 0.75 of a period on a fast stream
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
    assert ControlLoop(link, time_scale=5.0)._thread.trigger == link.wait_for_odometry  # wall-clock arrivals
    assert ControlLoop(link)._thread.grid and not ControlLoop(SimLink(autostart=False))._thread.grid
    free = SimLink(autostart=False)
    free.lockstep = False  # a world that says it does not step per command keeps the phase grid
    assert ControlLoop(free)._thread.grid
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
