"""The thread that paces the control loop, and the requests it runs between ticks.

Why a module of its own: *when* ticks happen is apart from *what* a tick does
(app/control/loop.py), and a test can call ``ControlLoop.tick`` by hand without any of it.

Time: the thread calls ``body`` every ``period`` wall seconds (``1 / (rate_hz *
time_scale)`` for the control loop, whose every tick is ``1 / rate_hz`` seconds of world
time), sleeping to a ``perf_counter`` deadline so the period does not drift with the
tick's own duration. A thread that fell more than a period behind (a loaded laptop)
restarts its deadline instead of catching up in a burst of ticks.

With a ``trigger`` (the link's ``wait_for_odometry``), ticks follow the robot's
odometry instead, phase-locked to it: tick k is due at ``due_k = due_{k-1} + period``, the
grid starting on the first sample's arrival. The tick runs as soon as a new sample has
arrived, but no sooner than ``EARLY`` periods before its due time (so a faster stream cannot
speed the loop up) and no later than ``LATE`` periods after it (a late or lost sample still
gets its tick, whose watchdog then stops the robot). One sample per tick: a sample waiting
when a window opens that is nearer the last grid point than this one, or that came after
the last tick's window closed empty, is the last tick's, late, and this tick waits for its
own rather than run on the leftover (which would leave every later tick one sample
behind). Each tick pulls the grid a fraction ``PULL`` of its sample's phase error (to the
nearest grid point, clipped to ``EARLY`` periods), so the grid follows a drifting stream
while the mean period stays ``period`` for a stream at the loop's rate (and within
``PULL * EARLY`` of it for a faster or slower one). A thread that fell more than a period
behind ticks at once on the newest sample and locks again on it.

With ``grid=False`` (a simulated world that steps once per command, SimLink) the
thread ticks on every sample as it comes, waiting at most a period for one: the world
and the loop then run in lockstep.

``call_in_loop(fn)`` runs ``fn`` on the loop thread between two ticks (e.g. a world reset,
which must not interleave with a tick's observe/command) and hands back its result or
exception; the tick calls ``run_pending()`` first thing. Without a running thread ``fn``
runs at once on the caller's.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any, cast

log = logging.getLogger("pedsafe.control")

EARLY = 0.25  # a triggered tick runs no sooner than this many periods before its due time,
LATE = 0.5  # and no later than this many after it: a sample a few ms late still gets its tick
PULL = 0.1  # the fraction of a new sample's phase error (clipped to EARLY) each tick corrects


class LoopThread:
    """Runs ``body()`` every ``period`` [s] of wall time on a daemon thread called ``name``;
    ``trigger(newer_than, timeout) -> newest arrival`` paces it by a sensor stream instead."""

    def __init__(self, body: Callable[[], Any], period: float, name: str,
                 trigger: Callable[[float, float], float] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], Any] = time.sleep,
                 on_start: Callable[[], Any] | None = None, grid: bool = True) -> None:
        self.body = body
        self.period = period
        self.name = name
        self.trigger = trigger
        self.clock = clock  # the trigger's clock: it returns arrival times on it
        self.sleep = sleep
        self.on_start = on_start  # called first thing on the new thread (e.g. real-time priority)
        self.grid = grid  # False: tick on every sample as it comes (a world stepping in lockstep)
        self._lock = threading.Lock()
        self._pending: list[tuple[Callable[[], Any], threading.Event, list]] = []
        self._thread: threading.Thread | None = None
        self._running = threading.Event()

    def start(self) -> bool:
        """Start the thread; False if it was started already."""
        if self._thread is not None:
            return False
        self._running.set()
        run = self._run if self.trigger is None else self._run_triggered if self.grid else self._run_on_samples

        def main() -> None:
            if self.on_start is not None:
                self.on_start()
            run()
        self._thread = threading.Thread(target=main, name=self.name, daemon=True)
        self._thread.start()
        return True

    def stop(self, timeout: float = 5.0) -> None:
        """Let the current tick finish and end the thread (kept if it did not end in time:
        ``start`` then refuses rather than run two)."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
            if not self._thread.is_alive():
                self._thread = None

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        deadline = time.perf_counter()
        while self._running.is_set():
            self.body()
            deadline += self.period
            delay = deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -self.period:
                deadline = time.perf_counter()  # fell behind: do not try to catch up in a burst

    def _run_triggered(self) -> None:
        clock, period = self.clock, self.period
        seen, due, locked, missed = -math.inf, 0.0, False, False
        while self._running.is_set():
            if not locked:  # a whole period for the stream's first sample: the grid starts on it
                newest = self._wait(seen, clock() + period)
            else:
                delay = due - EARLY * period - clock()
                if delay > 0:
                    self.sleep(delay)
                newest = self._wait(seen, due + LATE * period)
                if newest != seen and (newest < due - period / 2 or missed and newest < due - EARLY * period):
                    # Nearer the last grid point than this one, or after the last tick's window
                    # closed empty: the last tick's sample, late. This tick waits for its own
                    # (one sample per tick) unless none comes.
                    newest = self._wait(newest, due + LATE * period)
            self.body()
            fresh = newest != seen and math.isfinite(newest)
            seen, missed = newest, not fresh
            if not locked:
                if fresh:
                    due, locked = newest + period * max(1, math.ceil((clock() - newest) / period)), True
                continue
            # The phase error to the nearest grid point, in [-period/2, period/2).
            error = (newest - due + period / 2) % period - period / 2 if fresh else 0.0
            due += period + PULL * max(-EARLY * period, min(EARLY * period, error))
            if clock() - due > period:
                locked = False  # fell behind: tick at once on the newest sample, lock again on it

    def _run_on_samples(self) -> None:
        seen = -math.inf
        while self._running.is_set():
            newest = self._wait(seen, self.clock() + self.period)
            self.body()
            seen = newest

    def _wait(self, newer_than: float, until: float) -> float:
        """The trigger's newest arrival, waiting until ``until`` [s, clock] for one after
        ``newer_than``; a failing trigger waits out the time (the tick still runs then, and
        its watchdogs judge the link)."""
        try:
            assert self.trigger is not None  # only a triggered loop waits on it
            return self.trigger(newer_than, max(0.0, until - self.clock()))
        except Exception:
            log.exception("control loop trigger failed")
            self.sleep(max(0.0, until - self.clock()))
            return newer_than

    def call_in_loop(self, fn: Callable[[], Any], timeout: float = 5.0) -> Any:
        """Run ``fn`` on the loop thread between ticks and return its result (or raise its error)."""
        if not self.alive:
            return fn()
        done, box = threading.Event(), cast(list[tuple[bool, Any]], [])
        entry = (fn, done, box)
        with self._lock:
            self._pending.append(entry)
        if not done.wait(timeout):
            with self._lock:
                queued = entry in self._pending
                if queued:
                    self._pending.remove(entry)  # never run it later, unasked
            if queued or not done.wait(timeout):
                raise TimeoutError("control loop did not run the request in time")
        if box and isinstance(box[0], BaseException):
            raise box[0]
        return box[0] if box else None

    def run_pending(self) -> None:
        """Run the requests queued since the last call (from the loop thread, between ticks)."""
        with self._lock:
            pending, self._pending = self._pending, []
        for fn, done, box in pending:
            try:
                box.append(fn())
            except BaseException as exc:  # handed back to the caller
                box.append(exc)
            done.set()
