"""The E-STOP's path through the lab: stop first, then the bookkeeping, on a thread of its own.

An E-STOP must not wait for anything a request, the disk or a slow client can hold: ``latch``
stops and latches the loop and the link at once (no lock, no store); ``submit`` then records it
on the E-STOP's own single thread, never on a pool other requests share; ``estop`` (on that
thread) saves the latch and aborts the trial in progress. When storage fails there, the robot
stays stopped and the answer says what is not saved yet; the rest is deferred to the lab's
worker (app/lab/reports.py), retried in order behind what else waits.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from app.control.loop import ControlLoop, estop_reason
from app.lab.commits import STORAGE_ERRORS, CommitBacklog, PendingCommit, describe
from app.lab.reports import LoopReports, abort_transition
from app.lab.series_keeper import Saved, SeriesKeeper
from app.store.repository import Store
from app.study.protocol import ACTIVE_STATES, ProtocolError
from robot_link.base import EstopSource

log = logging.getLogger("pedsafe.lab")


def _log_estop_failure(f: Future) -> None:
    exc = None if f.cancelled() else f.exception()
    if exc is not None:  # the robot is stopped and latched all the same
        log.error("E-STOP latched but not recorded: %s: %s", type(exc).__name__, exc, exc_info=exc)


class EstopDesk:
    """The lab's E-STOP operations; ``lock`` is the lab's (the bookkeeping runs under it)."""

    def __init__(self, loop: ControlLoop, store: Store, series: SeriesKeeper, storage: CommitBacklog,
                 reports: LoopReports, lock: threading.RLock) -> None:
        self.loop, self.store, self.series, self.storage = loop, store, series, storage
        self.reports, self.lock = reports, lock
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pedsafe-estop")
        self._submit = threading.Lock()
        self._pending: Future | None = None
        self._press: str | None = None  # the console's id of the press being recorded
        # Presses whose latch was cleared: a late copy by the second route must not latch again
        # (the experimenter cleared that press, and nobody pressed anew).
        self._cleared: collections.deque[str] = collections.deque(maxlen=32)

    def shutdown(self) -> None:
        """Wait for an E-STOP being recorded (it is recorded before the lab closes)."""
        self._pool.shutdown(wait=True)

    def latch(self, source: EstopSource) -> int | None:
        """Zero out and latch without waiting for any lock, the store or a thread; the id of
        the trial that was active (the one the E-STOP aborts)."""
        return self.loop.latch(source)

    def submit(self, source: EstopSource, press: str | None = None) -> Future:
        """``estop(source)`` on the E-STOP's own thread; requests arriving while one waits to
        start share it (a flood of E-STOPs does one write, not one each), and so do the
        requests of one ``press`` (the console sends each press by two routes at once),
        until the latch is cleared."""
        with self._submit:
            f = self._pending
            if press is not None and press == self._press and f is not None:
                return f
            if f is None or f.running() or f.done():
                f = self._pending = self._pool.submit(self.estop, source)
                f.add_done_callback(_log_estop_failure)
            self._press = press
            return f

    def press_cleared(self, press: str) -> bool:
        """Whether ``press`` was handled and its latch cleared since (a late copy of it)."""
        with self._submit:
            return press in self._cleared

    def estop(self, source: EstopSource) -> dict[str, Any]:
        """Stop now (before any bookkeeping), latch, and abort the trial in progress."""
        tid = self.loop.estop(source)
        # The robot is stopped and latched now; what follows is bookkeeping. A storage fault
        # there must not hide that: the answer says the stop holds and what is not saved yet,
        # and the rest is retried, in order behind what else waits (app/lab/commits.py).
        ended_at = time.time()

        def latch() -> None:
            self.store.set_meta("estop", True)
            self.store.log("estop", tid, {"source": source})

        def abort(saved: Saved) -> int | None:
            if tid is None or self.store.trial(tid).state not in ACTIVE_STATES:
                return None
            path, _, save_error = self.series.resaved(tid, saved)
            abort_transition(self.store, tid, estop_reason(source), ended_at, path, save_error)
            return tid

        with self.lock:
            error = self.storage.error if len(self.storage) else None
            if error is None:
                try:
                    latch()
                except STORAGE_ERRORS as exc:
                    error = describe(exc)
            self.reports.drain()
            saved: Saved = self.series.save(tid) if tid is not None else (None, None, None)
            latched = error is None  # the latch is saved; what is left is the abort
            if latched:
                try:
                    return {"estop": True, "aborted_trial": abort(saved), "saved": True}
                except STORAGE_ERRORS as exc:
                    error = describe(exc)

            def rest() -> None:
                if not latched:
                    latch()
                abort(saved)
            self.reports.defer(PendingCommit(tid, "estop", rest))
            return {"estop": True, "aborted_trial": tid, "saved": False,
                    "detail": f"E-STOP latched: the robot is stopped. Not saved yet ({error}); retried "
                              f"every {self.storage.retry_s:g} s until storage recovers"}

    def clear(self) -> dict[str, Any]:
        """Release the loop's and the link's latch (ZenohLink keeps the base's E-STOP latched
        until told); ProtocolError while the base still reports its own E-STOP."""
        with self.lock:
            # Before the release: a copy of the press that arrives from now on is a late one.
            with self._submit:  # a press id names one press of one latch, never a later one
                if self._press is not None:
                    self._cleared.append(self._press)
                self._press = None
            if not self.loop.clear_estop():
                raise ProtocolError("cannot clear: the robot's own E-STOP is still engaged")
            self.store.set_meta("estop", False)
            self.store.log("estop_clear")
            return {"estop": False}
