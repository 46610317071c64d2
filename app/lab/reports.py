"""The lab's worker: what the control loop reports, written to the store off the loop's thread.

The control loop must never wait for the disk, so what it reports (a trial went running, a
trial ended, the robot's E-STOP) is queued here, and one worker thread writes the time series,
computes the metrics and commits. Each commit goes through the ``CommitBacklog``
(app/lab/commits.py): while storage fails it waits, in order, and is retried every
``retry_s``; a report that comes meanwhile queues behind it. Requests that must see the
loop's reports committed first (abort, E-STOP) ``drain`` the queue; one that could not
commit what it did (the robot stopped, the store refused) ``defer``s the commit here.
"""

from __future__ import annotations

import logging
import queue
import threading
from typing import Any

from app.lab.commits import CommitBacklog, PendingCommit
from app.lab.series_keeper import Saved, SeriesKeeper, compute_metrics
from app.store.repository import Store
from app.store.rows import TrialRow
from app.study.protocol import ACTIVE_STATES, EndReason, TrialState

log = logging.getLogger("pedsafe.lab")


def no_encounter(metrics: dict[str, Any] | None, error: str | None) -> str | None:
    """Why a finished trial had no encounter to rate (None: it had one): no metrics (too few
    samples, or they could not be computed), or the pedestrian never got level with the
    robot (``passed`` false: no passing point, no T_p)."""
    if metrics is None:
        return f"no encounter: no metrics ({error or 'none computed'})"
    if not metrics.get("passed"):
        return "no encounter: the pedestrian never passed the robot"
    return None


def abort_transition(store: Store, tid: int, reason: str, wall_time: float, path: str | None,
                     save_error: str | None, detail: dict[str, Any] | None = None) -> TrialRow:
    """Store trial ``tid`` as aborted at ``wall_time`` (epoch s) with its series at ``path``;
    a series that could not be written is named in ``metrics_error`` and the audit log."""
    extra: dict[str, Any] = {"metrics_error": save_error} if save_error else {}
    if save_error:
        detail = {**(detail or {}), "series_error": save_error}
    return store.transition(tid, "abort", reason=reason, ended_at=wall_time, series_path=path,
                            end_reason=EndReason.ABORTED, detail=detail, **extra)


class LoopReports:
    """The queue of the loop's reports and the one thread that commits them."""

    def __init__(self, store: Store, series: SeriesKeeper, storage: CommitBacklog) -> None:
        self.store = store
        self.series = series
        self.storage = storage
        self._jobs: queue.Queue = queue.Queue()
        self._worker: threading.Thread | None = None

    def start(self) -> None:
        self._worker = threading.Thread(target=self._work, name="pedsafe-lab-worker", daemon=True)
        self._worker.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Commit what is queued (as far as storage lets), then end the thread."""
        if self._worker is not None:
            self._jobs.put(None)
            self._worker.join(timeout=timeout)
            self._worker = None

    def on_event(self, kind: str, trial_id: int, data: dict[str, Any]) -> None:
        """The control loop's ``on_event``: queued, never run on the loop's thread."""
        self._jobs.put((kind, trial_id, data))

    def defer(self, commit: PendingCommit) -> None:
        """A commit a request could not make now, behind everything queued before it."""
        self._jobs.put(commit)

    def drain(self, timeout: float = 30.0) -> None:
        """Wait until everything the loop reported so far is committed."""
        if self._worker is None or threading.current_thread() is self._worker:
            return
        done = threading.Event()
        self._jobs.put(done)
        done.wait(timeout)

    def _work(self) -> None:
        # While storage fails, the backlog holds the loop's reports and is retried every
        # retry_s; a report that comes meanwhile queues behind them (app/lab/commits.py).
        while True:
            try:
                job = self._jobs.get(timeout=self.storage.retry_s if len(self.storage) else None)
            except queue.Empty:
                self.storage.flush()
                continue
            if job is None:
                self.storage.flush()
                return
            if isinstance(job, threading.Event):
                job.set()
                continue
            if isinstance(job, PendingCommit):
                self.storage.add(job)
            else:
                try:
                    self.storage.add(self._prepare(*job))
                except Exception:
                    log.exception("could not record loop event %r", job[:2])
            self.storage.flush()

    def _prepare(self, kind: str, tid: int, data: dict[str, Any]) -> PendingCommit:
        """What the loop reported as the commit it needs; the series is written (or kept) now,
        so a retried commit does not depend on the recorder."""
        if kind == "running":
            return PendingCommit(tid, "start", lambda: self.store.transition(tid, "start",
                                                                            started_at=data["wall_time"]))
        if kind == "estop":
            def latch() -> None:
                self.store.set_meta("estop", True)
                self.store.log("estop", None, {"reason": data.get("reason")})
            return PendingCommit(None, "estop", latch)
        if kind == "ended":
            saved = self.series.save(tid)
            if data["state"] == TrialState.FINISHED:
                return PendingCommit(tid, "finish", lambda: self._finish(tid, data, saved))
            return PendingCommit(tid, "abort", lambda: self.record_abort(tid, data["reason"],
                                                                         data["wall_time"], saved))
        raise ValueError(f"unknown loop event {kind!r}")

    def _finish(self, tid: int, data: dict[str, Any], saved: Saved) -> None:
        path, series, save_error = self.series.resaved(tid, saved)
        metrics, error = None, None
        if series is None or series["t"].size < 2:
            error = "too few samples recorded"
        else:
            try:
                metrics = compute_metrics(series)
            except Exception as exc:  # keep the trial; the reason is stored
                error = f"{type(exc).__name__}: {exc}"
        error = "; ".join(e for e in (error, save_error) if e) or None
        self.store.transition(tid, "finish", ended_at=data["wall_time"], end_reason=data["reason"],
                              series_path=path, metrics=metrics, metrics_error=error,
                              detail={"end_reason": data["reason"], "elapsed": data["elapsed"],
                                      **({"series_error": save_error} if save_error else {})})
        # A trial without an encounter has nothing for the participant to rate (e.g. a robot
        # armed at the last trial's goal "finished" on its first tick): kept, out of the
        # statistics, re-queued, and never offered on the survey.
        missing = no_encounter(metrics, error)
        if missing is not None:
            self.store.transition(tid, "invalid", reason=missing, requeue=True,
                                  detail={"reason": missing, "requeue": True, "automatic": True})

    def record_abort(self, tid: int, reason: str, wall_time: float, saved: Saved) -> None:
        """The abort of a trial the loop ended (or a request stopped), unless the store has it
        ended already."""
        path, _, save_error = self.series.resaved(tid, saved)
        if self.store.trial(tid).state in ACTIVE_STATES:
            abort_transition(self.store, tid, reason, wall_time, path, save_error, detail={"reason": reason})
