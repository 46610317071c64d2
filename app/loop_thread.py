"""The thread that paces the control loop, and the requests it runs between ticks.

Why a module of its own: *when* ticks happen is apart from *what* a tick does
(app/control.py), and a test can call ``ControlLoop.tick`` by hand without any of it.

Time: the thread calls ``body`` every ``period`` wall seconds (``1 / (rate_hz *
time_scale)`` for the control loop, whose every tick is ``1 / rate_hz`` seconds of world
time), sleeping to a ``perf_counter`` deadline so the period does not drift with the
tick's own duration. A thread that fell more than a period behind (a loaded laptop)
restarts its deadline instead of catching up in a burst of ticks.

With a ``trigger`` (the link's ``wait_for_odometry``), ticks follow the robot's
odometry instead: each tick runs as soon as a new sample has arrived, but never sooner
than ``EARLIEST`` and never later than ``LATEST`` periods after the previous one - so the
rate stays the loop's even if odometry comes faster, and a late or lost sample still
gets its tick (whose watchdog then stops the robot).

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
from typing import Any, Callable

log = logging.getLogger("pedsafe.control")

EARLIEST, LATEST = 0.75, 1.25  # bounds on a triggered tick's spacing [periods]


class LoopThread:
    """Runs ``body()`` every ``period`` [s] of wall time on a daemon thread called ``name``;
    ``trigger(newer_than, timeout) -> newest`` paces it by a sensor stream instead."""

    def __init__(self, body: Callable[[], Any], period: float, name: str,
                 trigger: Callable[[float, float], float] | None = None) -> None:
        self.body = body
        self.period = period
        self.name = name
        self.trigger = trigger
        self._lock = threading.Lock()
        self._pending: list[tuple[Callable[[], Any], threading.Event, list]] = []
        self._thread: threading.Thread | None = None
        self._running = threading.Event()

    def start(self) -> bool:
        """Start the thread; False if it was started already."""
        if self._thread is not None:
            return False
        self._running.set()
        run = self._run if self.trigger is None else self._run_triggered
        self._thread = threading.Thread(target=run, name=self.name, daemon=True)
        self._thread.start()
        return True

    def stop(self, timeout: float = 5.0) -> None:
        """Let the current tick finish and end the thread."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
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
        seen, last = -math.inf, time.perf_counter()
        while self._running.is_set():
            delay = last + EARLIEST * self.period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            try:
                seen = self.trigger(seen, max(0.0, last + LATEST * self.period - time.perf_counter()))
            except Exception:  # the tick still runs on time; its watchdogs judge the link
                log.exception("control loop trigger failed")
                time.sleep(max(0.0, last + LATEST * self.period - time.perf_counter()))
            last = time.perf_counter()
            self.body()

    def call_in_loop(self, fn: Callable[[], Any], timeout: float = 5.0) -> Any:
        """Run ``fn`` on the loop thread between ticks and return its result (or raise its error)."""
        if not self.alive:
            return fn()
        done, box = threading.Event(), []
        with self._lock:
            self._pending.append((fn, done, box))
        if not done.wait(timeout):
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
