"""What the control loop tells the outside: ticks and trial start/end to the sinks, events
to ``on_event``.

Why a module of its own: who hears what, in which order, and which failures count is a
policy apart from choosing the command. Sinks (app/control/ticks.py) are best effort: an
exception is logged (rate-limited) and the loop goes on; except the ``critical`` ones
(the lab's series recorder), whose failure comes back as a reason, and the loop stops
the robot and aborts the trial with it, since the trial's data would be incomplete.
At a trial's end the critical sinks hear it first, so the others hear an abort their
failure caused. ``on_event(kind, trial_id, data)`` is called from the loop thread and
must not block (app/lab/service.py queues it to a worker thread).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

from app.control.ticks import TickRecord, TickSink, TrialInfo
from app.control.trial_run import ActiveTrial, TrialPhase

log = logging.getLogger("pedsafe.control")

EventFn = Callable[[str, int, dict[str, Any]], None]


class LoopReport:
    """``sinks`` is the live list (the server appends its view and recorder to it);
    ``critical`` sinks are added to it if missing; ``stop`` zeroes the robot's command."""

    def __init__(self, sinks: Sequence[TickSink] = (), critical: Sequence[TickSink] = (),
                 on_event: EventFn | None = None, *, stop: Callable[[], None]) -> None:
        self.sinks: list[TickSink] = list(sinks)
        self.sinks += [c for c in critical if not any(c is s for s in self.sinks)]
        self._critical = {id(c) for c in critical}
        self._errors: dict[int, int] = {}
        self.event: EventFn = on_event or (lambda kind, tid, data: None)
        self.stop = stop

    def tick(self, rec: TickRecord) -> str | None:
        """Every sink gets the tick; returns why a critical sink failed (None if none did)."""
        return self._call(self.sinks, "on_tick", rec)

    def trial_started(self, a: ActiveTrial) -> str | None:
        """The trial went running: sinks, then the ``running`` event; returns a critical failure."""
        failed = self._call(self.sinks, "on_trial_start", a.plan.info)
        self.event("running", a.plan.trial_id, {"wall_time": time.time()})
        return failed

    def trial_ended(self, a: ActiveTrial, state: str, reason: str | None) -> None:
        """The loop let go of ``a``: the sinks hear it (only a running trial has sink data), then
        the ``ended`` event, with the abort a critical sink's failure made of it."""
        if a.phase == TrialPhase.RUNNING:
            state, reason = self.sinks_end(a.plan.info, state, reason)
        self.event("ended", a.plan.trial_id, {"state": state, "reason": reason, "phase": a.phase,
                                              "elapsed": a.elapsed, "wall_time": time.time()})

    def sinks_end(self, info: TrialInfo, state: str, reason: str | None) -> tuple[str, str | None]:
        """Tell the sinks the trial ended, critical ones first; a critical failure stops
        the robot and turns the end into an abort with its reason (returned), which the
        other sinks then hear."""
        critical = [s for s in self.sinks if id(s) in self._critical]
        failed = self._call(critical, "on_trial_end", info, state, reason)
        if failed is not None:
            self.stop()
            state, reason = "aborted", failed
        rest = [s for s in self.sinks if id(s) not in self._critical]
        self._call(rest, "on_trial_end", info, state, reason)
        return state, reason

    def _call(self, sinks: Sequence[TickSink], method: str, *args: Any) -> str | None:
        failed = None
        for sink in sinks:
            try:
                getattr(sink, method)(*args)
            except Exception as exc:
                self._failed(sink)
                if id(sink) in self._critical and failed is None:
                    failed = f"{type(sink).__name__} failed: {type(exc).__name__}: {exc}"
        return failed

    def _failed(self, sink: TickSink) -> None:
        n = self._errors.get(id(sink), 0) + 1
        self._errors[id(sink)] = n
        if n == 1 or n % 500 == 0:
            log.exception("sink %r failed (%d times)", sink, n)
