"""The thread that paces the control loop, and the requests it runs between ticks.

Why a module of its own: *when* ticks happen is apart from *what* a tick does
(app/control.py), and a test can call ``ControlLoop.tick`` by hand without any of it.

Time: the thread calls ``body`` every ``period`` wall seconds (``1 / (rate_hz *
time_scale)`` for the control loop, whose every tick is ``1 / rate_hz`` seconds of world
time), sleeping to a ``perf_counter`` deadline so the period does not drift with the
tick's own duration. A thread that fell more than a period behind (a loaded laptop)
restarts its deadline instead of catching up in a burst of ticks.

``call_in_loop(fn)`` runs ``fn`` on the loop thread between two ticks (e.g. a world reset,
which must not interleave with a tick's observe/command) and hands back its result or
exception; the tick calls ``run_pending()`` first thing. Without a running thread ``fn``
runs at once on the caller's.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable


class LoopThread:
    """Runs ``body()`` every ``period`` [s] of wall time on a daemon thread called ``name``."""

    def __init__(self, body: Callable[[], Any], period: float, name: str) -> None:
        self.body = body
        self.period = period
        self.name = name
        self._lock = threading.Lock()
        self._pending: list[tuple[Callable[[], Any], threading.Event, list]] = []
        self._thread: threading.Thread | None = None
        self._running = threading.Event()

    def start(self) -> bool:
        """Start the thread; False if it was started already."""
        if self._thread is not None:
            return False
        self._running.set()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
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
