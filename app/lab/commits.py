"""Commits the storage refused, kept in order and retried, so a storage fault is a state, not a hang.

When a disk fills up (or the database turns read-only, or PostgreSQL goes away) while a trial
ends, the lab's worker cannot commit what the control loop reported. Dropping that report would
leave the trial ``running`` for ever and block the study even after space is freed. So the
worker hands each commit to a ``CommitBacklog``: it runs at once when storage works; when storage
fails it waits, with every later commit behind it (a trial's finish must not overtake its start),
and the worker retries it every ``retry_s`` seconds until it goes through. ``snapshot()`` is what
the console shows meanwhile: the error and which trials' results are not saved yet.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy.exc import OperationalError

log = logging.getLogger("pedsafe.lab")

# What a failing disk or database raises (SQLite "database or disk is full", "disk I/O error",
# "attempt to write a readonly database"; PostgreSQL DiskFull or a lost connection; ENOSPC).
# Anything else is a bug in the commit: logged with its traceback and not retried.
STORAGE_ERRORS: tuple[type[BaseException], ...] = (OperationalError, OSError)


def describe(exc: BaseException) -> str:
    """One line naming a storage error (the driver's message, not SQLAlchemy's whole statement)."""
    orig = getattr(exc, "orig", None)
    text = str(orig if orig is not None else exc).strip().splitlines()
    return f"{type(orig or exc).__name__}: {text[0] if text else '?'}"


class CommitDeferred(Exception):
    """What was asked happened (the robot stopped), but storing it waits for storage (HTTP 503)."""


@dataclass(frozen=True)
class PendingCommit:
    """One write the lab owes the store: ``what`` (start | finish | abort | estop) of a trial."""

    trial_id: int | None
    what: str
    commit: Callable[[], Any]


class CommitBacklog:
    """FIFO of ``PendingCommit``; ``flush`` runs on the lab's worker thread only."""

    def __init__(self, retry_s: float = 2.0) -> None:
        if not retry_s > 0:
            raise ValueError(f"retry_s: must be > 0, got {retry_s!r}")
        self.retry_s = float(retry_s)
        self._lock = threading.Lock()
        self._items: list[PendingCommit] = []
        self.error: str | None = None
        self.since: float | None = None  # wall time of the first failure of this fault

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def add(self, item: PendingCommit) -> None:
        with self._lock:
            self._items.append(item)

    def flush(self) -> bool:
        """Commit what is pending, in order; stop at the first storage error. True when empty."""
        while True:
            with self._lock:
                if not self._items:
                    break
                item = self._items[0]
            try:
                item.commit()
            except STORAGE_ERRORS as exc:
                if self.error is None:
                    self.since = time.time()
                    log.error("storage failed: %s; the %s of trial %s (and what follows) is kept and "
                              "retried every %g s", describe(exc), item.what, item.trial_id, self.retry_s)
                self.error = describe(exc)
                return False
            except Exception:
                log.exception("could not record the %s of trial %s", item.what, item.trial_id)
            with self._lock:
                self._items.pop(0)
        if self.error is not None:
            log.warning("storage recovered: every pending commit is saved (failing since %.0f s)",
                        time.time() - (self.since or time.time()))
            self.error, self.since = None, None
        return True

    def pending(self) -> list[PendingCommit]:
        with self._lock:
            return list(self._items)

    def failing(self) -> list[PendingCommit]:
        """What waits for storage to recover (empty while commits go through, even queued ones)."""
        return self.pending() if self.error is not None else []

    def pending_for(self, trial_id: int) -> str | None:
        """Why trial ``trial_id``'s stored state lags behind a fault (None when it does not)."""
        for item in self.failing():
            if item.trial_id == trial_id:
                return f"{item.what} not saved yet ({self.error}); retried every " \
                       f"{self.retry_s:g} s"
        return None

    def snapshot(self) -> dict[str, Any]:
        items = self.failing()
        return {"ok": self.error is None, "error": self.error, "since": self.since,
                "pending": [{"trial_id": i.trial_id, "what": i.what} for i in items]}
