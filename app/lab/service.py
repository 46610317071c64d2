"""The lab: the store, the robot link and the control loop behind one set of operations.

The HTTP routers and ``pedsafe demo`` call these methods; each checks the
protocol (app.study.protocol), raises ``ProtocolError`` (HTTP 409) with the reason or
``NotFound`` (404), and returns only after the change is committed to the store. The
exception is the E-STOP's fast path: ``latch_estop`` stops and latches without the store,
``submit_estop`` records it (``estop``) on the E-STOP's own thread.

Threads: API requests run the operations under ``self.lock`` (one at a time).
What the control loop reports (a trial went running, a trial ended, the robot's
E-STOP) is committed by the lab's worker (app/lab/reports.py), so the loop never
waits for the disk; operations that must see those reports committed first (abort,
E-STOP) ``drain`` it. The E-STOP's own path is app/lab/estop.py, what an arm hands the
loop app/lab/arming.py.
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.control.link_status import health_dict, link_stats
from app.control.loop import ControlLoop
from app.control.ticks import TickSink
from app.lab.arming import trial_plan
from app.lab.commits import STORAGE_ERRORS, CommitBacklog, CommitDeferred, PendingCommit, describe
from app.lab.estop import EstopDesk
from app.lab.reports import LoopReports, abort_transition
from app.lab.series_keeper import SeriesKeeper
from app.lab.trial_world import arm_goal, reset_world
from app.store.repository import Store
from app.store.rows import TrialRow
from app.store.series import SeriesRecorder
from app.study.protocol import ACTIVE_STATES, ProtocolError, TrialState
from app.study.settings import params_json
from nav_core.navigators import PAPER_VARIANTS
from nav_core.params import Params, Variant
from robot_link.base import Configured, EstopSource, PutBack, RobotLink, SimulatedFlag

log = logging.getLogger("pedsafe.lab")

# Below this much free space in the data folder no trial is armed (ServerConfig.min_free_mb):
# a trial's series and recording take a few MB; the database's journal needs room too.
MIN_FREE_BYTES = 100 * 2**20


class Lab:
    """One study on one robot. ``open()`` recovers from a crash and starts the loop.

    ``simulated``: every trial is simulated (the embedded simulator); a link's own live
    ``simulated`` (ZenohLink: ``pedsafe emulate`` is on the other end) adds to it."""

    def __init__(self, store: Store, link: RobotLink, *, time_scale: float = 1.0,
                 sinks: Sequence[TickSink] = (), simulated: bool = True, rate_hz: float = 50.0,
                 min_free_bytes: int = MIN_FREE_BYTES, storage_retry_s: float = 2.0) -> None:
        self.store = store
        self.min_free_bytes = int(min_free_bytes)
        # Commits the storage refused, retried in order (app/lab/commits.py).
        self.storage = CommitBacklog(storage_retry_s)
        self.link = link
        self._simulated = simulated
        self.recorder = SeriesRecorder()
        # Where each trial's series goes, also when the disk fails (app/lab/series_keeper.py).
        self.series = SeriesKeeper(store, self.recorder)
        # Folder of per-trial rerun recordings; set by the server when it records them.
        self.recordings_dir: Path | None = None
        # The robot's config (ZenohLink.config: robot.toml) sets the limits and the deadman.
        extra: dict[str, Any] = {}
        if isinstance(link, Configured):
            extra["limits"] = link.config.limits
            extra["teleop_timeout_s"] = link.config.safety.deadman_timeout
        # What the loop reports is committed by the lab's worker (app/lab/reports.py).
        self.reports = LoopReports(store, self.series, self.storage)
        # The series recorder is critical: a trial whose data it cannot keep is aborted.
        self.loop = ControlLoop(link, [self.recorder, *sinks], rate_hz=rate_hz, time_scale=time_scale,
                                critical_sinks=(self.recorder,), on_event=self.reports.on_event, **extra)
        self.lock = threading.RLock()
        self.recovered: list[int] = []
        # The E-STOP's bookkeeping runs on a thread of its own (app/lab/estop.py).
        self.estops = EstopDesk(self.loop, store, self.series, self.storage, self.reports, self.lock)

    @property
    def unsaved_series(self) -> dict[int, dict[str, Any]]:
        """Series no disk took (kept in memory until one does)."""
        return self.series.unsaved

    @property
    def simulated(self) -> bool:
        """Whether a trial run now is simulated; read at each arm and start, as the emulator may
        come up after the console, or give way to the real robot, while it runs."""
        return self._simulated or (isinstance(self.link, SimulatedFlag) and self.link.simulated)

    def _simulated_trial(self, participant_id: int) -> bool:
        """A trial of this participant run now is simulated: on the simulator or the emulator,
        or for a simulated participant (``pedsafe demo``). Not the trial's own flag: a trial
        re-queued from one run on the emulator inherits it, and may now run on the real robot."""
        return self.simulated or bool(self.store.participant(participant_id).simulated)

    # ------------------------------------------------------------------ lifecycle
    def open(self, run_loop: bool = True) -> None:
        self.recovered = self.store.recover()
        if self.store.get_meta("estop", False):
            self.loop.estop(EstopSource.RESTART)
        self.reports.start()
        if run_loop:
            self.loop.start()

    def close(self) -> None:
        """Stop the loop; a trial in progress is kept as ``interrupted`` (re-queued), an armed one disarmed."""
        self.loop.stop()
        self.estops.shutdown()  # an E-STOP being recorded is recorded first
        st = self.loop.status()["trial"]
        if st is not None:
            self.loop.cancel(st["id"], "server shut down")
        self.drain()
        if not self.storage.flush():
            for item in self.storage.pending():
                log.error("trial %s: its %s could not be saved before shutdown (%s); the next start "
                          "recovers it as interrupted", item.trial_id, item.what, self.storage.error)
        for tr in self.store.trials(states=ACTIVE_STATES):
            try:
                if tr.state == TrialState.RUNNING:
                    path, _, error = self.series.save(tr.id)
                    extra: dict[str, Any] = {"metrics_error": error} if error else {}
                    self.store.transition(tr.id, "interrupt", reason="server shut down during the trial",
                                          ended_at=time.time(), series_path=path, **extra)
                else:
                    self.store.transition(tr.id, "disarm", armed_at=None)
            except STORAGE_ERRORS as exc:  # named above; one line, not a traceback
                log.error("could not close trial %s: %s", tr.id, describe(exc))
            except Exception:
                log.exception("could not close trial %s", tr.id)
        self.reports.stop()
        self.series.write_aside_unsaved()

    def drain(self, timeout: float = 30.0) -> None:
        """Wait until everything the loop reported so far is committed."""
        self.reports.drain(timeout)

    # ------------------------------------------------------------------ the viser view's hooks
    def nav_source(self) -> tuple[Variant, Params] | None:
        """The paper navigator the running/armed trial uses, for the view's force field (None
        when idle or when the trial runs a study's own navigator, which has no such field)."""
        plan = self.loop.active_plan
        if plan is None or plan.variant not in PAPER_VARIANTS:
            return None
        return Variant(plan.variant), plan.params

    def params_change(self, variant: Variant, params: Params) -> bool:
        """A parameter edit from the view's GUI: accepted only while the study is not frozen."""
        with self.lock:
            if self.loop.active_plan is not None or self.store.study()["frozen"]:
                return False
            try:
                self.store.update_study({"params": {Variant(variant).value: params_json(params)}})
            except (ValueError, ProtocolError):
                return False
            return True

    # ------------------------------------------------------------------ views
    def trial(self, tid: int) -> TrialRow:
        st = self.loop.status()["trial"]
        return replace(self.store.trial(tid), live=st if st is not None and st["id"] == tid else None,
                       storage_error=self.storage.pending_for(tid))

    def status(self) -> dict[str, Any]:
        s = self.loop.status()
        h = self.loop.last_health or self.link.health()
        s["health"] = health_dict(h)
        s["loop"] = self.loop.stats.snapshot()
        s["time_scale"] = self.loop.time_scale
        s["simulated"] = self.simulated
        s["loop_alive"] = self.loop.alive
        s["link_stats"] = link_stats(self.link)
        s["can_put_back"] = self.can_put_back()
        s["storage"] = self.storage_status()
        return s

    def storage_status(self) -> dict[str, Any]:
        """What the console shows of storage: a fault and what waits for it, the free space."""
        return {**self.storage.snapshot(), "unsaved_series": sorted(self.unsaved_series),
                "free_bytes": self.free_bytes(), "min_free_bytes": self.min_free_bytes}

    def free_bytes(self) -> int | None:
        """Free space in the data folder [bytes] (None if it cannot be read)."""
        try:
            return shutil.disk_usage(self.store.data_dir).free
        except OSError:
            return None

    # ------------------------------------------------------------------ trial operations
    def _who_id(self, tid: int) -> str:
        try:
            return self.store.trial(tid).label
        except Exception:  # the name is for a message: never fail the operation for it
            return f"trial id {tid}"

    def _busy(self) -> str | None:
        pending = self.storage.failing()
        if pending:
            return (f"storage is failing ({self.storage.error}): the {pending[0].what} of trial "
                    f"{pending[0].trial_id} is not saved yet (retried every {self.storage.retry_s:g} s)")
        st = self.loop.status()["trial"]
        if st is not None:
            return f"{self._who_id(st['id'])} is {st['phase']}"
        for tr in self.store.trials(states=ACTIVE_STATES):
            return f"{tr.label} is {tr.state}"
        return None

    def _check_link(self, what: str) -> None:
        if self.loop.estop_latched:
            raise ProtocolError(f"cannot {what}: E-STOP is latched (clear it first)")
        h = self.link.health()
        if not h.ok:
            raise ProtocolError(f"cannot {what}: robot link not healthy ({', '.join(h.reasons) or 'not ok'})")

    def arm(self, tid: int) -> TrialRow:
        with self.lock:
            tr = self.store.trial(tid)
            who = tr.label
            if tr.state != TrialState.SCHEDULED:
                raise ProtocolError(f"cannot arm {who}: it is {tr.state} (must be scheduled)")
            busy = self._busy()
            if busy:
                raise ProtocolError(f"cannot arm {who}: {busy}")
            nxt = self.store.next_trial(tr.participant_id)
            assert nxt is not None  # tid itself is scheduled
            if nxt.id != tid:
                raise ProtocolError(f"cannot arm {who}: {nxt.label} comes first in this "
                                    "participant's schedule")
            unrated = self.store.trials(tr.participant_id, states=(TrialState.FINISHED,))
            if unrated:
                raise ProtocolError(f"cannot arm {who}: {unrated[0].label} awaits the "
                                    "participant's rating (or mark it invalid)")
            if self.loop.estop_latched:
                raise ProtocolError(f"cannot arm {who}: E-STOP is latched (clear it first)")
            free = self.free_bytes()
            if free is not None and free < self.min_free_bytes:
                raise ProtocolError(f"cannot arm {who}: only {free / 2**20:.0f} MB free in "
                                    f"{self.store.data_dir} (a trial needs {self.min_free_bytes / 2**20:.0f} MB "
                                    "for its series, recording and database): free some space")
            participant = self.store.participant(tr.participant_id)
            if tr.participant_id in self.store.withdrawn():
                raise ProtocolError(f"cannot arm {who}: {participant.code} has withdrawn from the study")
            study = self.store.study()
            settings = study["settings"]
            self.loop.teleop_release()
            self.loop.call_in_loop(lambda: reset_world(self.link, settings["scenario"], tr.seed,
                                                       participant.seed))
            self._check_link(f"arm {who}")
            try:
                placed = arm_goal(self.link, settings["scenario"])
            except ProtocolError as exc:  # "cannot arm: ..." names the trial here
                raise ProtocolError(str(exc).replace("cannot arm:", f"cannot arm {who}:", 1)) from None
            simulated = self._simulated_trial(tr.participant_id)
            plan = trial_plan(tr, settings, simulated)
            out = self.store.transition(tid, "arm", armed_at=time.time(), params=plan.info.params,
                                        simulated=simulated, detail=placed)
            try:
                self.loop.arm(plan)
            except RuntimeError as exc:  # e.g. the link's perception reset failed: nothing armed
                reason = str(exc).replace(f"cannot arm trial {tid}:", f"cannot arm {who}:", 1)
                self._undo_arm(tid, reason)
                raise ProtocolError(reason) from exc
            return out

    def _undo_arm(self, tid: int, reason: str) -> None:
        """Back to scheduled after the loop refused the arm (stored first, so a loop event for
        the trial finds it armed); the audit log keeps why. Left alone if the loop already
        ended it (a link fault while it was held armed)."""
        self.drain()
        if self.store.trial(tid).state == TrialState.ARMED:
            self.store.transition(tid, "disarm", armed_at=None, detail={"reason": reason})

    def disarm(self, tid: int) -> TrialRow:
        with self.lock:
            st = self.loop.status()["trial"]
            if st is not None and st["id"] == tid and st["phase"] != "armed":
                raise ProtocolError(f"cannot disarm {self._who_id(tid)}: it is {st['phase']} (abort it instead)")
            tr = self.store.trial(tid)
            if tr.state != TrialState.ARMED:
                raise ProtocolError(f"cannot disarm {tr.label}: it is {tr.state} (must be armed)")
            self.loop.cancel(tid, "disarmed")
            return self.store.transition(tid, "disarm", armed_at=None)

    def start(self, tid: int) -> tuple[TrialRow, float]:
        with self.lock:
            tr = self.store.trial(tid)
            who = tr.label
            st = self.loop.status()["trial"]
            if tr.state != TrialState.ARMED or st is None or st["id"] != tid:
                raise ProtocolError(f"cannot start {who}: it is {tr.state} (must be armed)")
            if st["phase"] != "armed":
                raise ProtocolError(f"cannot start {who}: it is already {st['phase']}")
            self._check_link(f"start {who}")
            if self._simulated_trial(tr.participant_id) != bool(tr.simulated):
                robot = "the emulator" if tr.simulated else "the real robot"
                raise ProtocolError(f"cannot start {who}: it was armed on {robot}, which has changed "
                                    "since (pedsafe emulate came or went): disarm and arm it again")
            countdown = self.loop.begin_countdown(tid)
            try:
                self.store.log("countdown", tid, {"countdown_s": countdown})
            except STORAGE_ERRORS:  # the countdown runs: its audit line is saved when storage is back
                self.reports.defer(PendingCommit(tid, "countdown", lambda: self.store.log(
                    "countdown", tid, {"countdown_s": countdown})))
            return self.trial(tid), countdown

    def abort(self, tid: int, reason: str) -> TrialRow:
        with self.lock:
            self.store.trial(tid)  # 404 first
            self.loop.cancel(tid, reason)
            self.drain()
            tr = self.store.trial(tid)
            if tr.state not in ACTIVE_STATES:
                raise ProtocolError(f"cannot abort {tr.label}: it is {tr.state} (must be armed or running)")
            saved, ended_at = self.series.save(tid), time.time()
            try:
                return abort_transition(self.store, tid, reason, ended_at, saved[0], saved[2],
                                        detail={"reason": reason})
            except STORAGE_ERRORS as exc:  # stopped all the same; the abort is saved later
                self.reports.defer(PendingCommit(tid, "abort", lambda: self.reports.record_abort(
                    tid, reason, ended_at, saved)))
                raise CommitDeferred(f"trial {tid} is stopped, but its abort is not saved yet ({describe(exc)}): "
                                     f"retried every {self.storage.retry_s:g} s until storage recovers") from None

    def invalid(self, tid: int, reason: str, requeue: bool = False) -> TrialRow:
        with self.lock:
            return self.store.transition(tid, "invalid", reason=reason, requeue=requeue,
                                         detail={"reason": reason, "requeue": requeue})

    def rate(self, tid: int, ratings: dict[str, int], simulated: bool = False) -> TrialRow:
        with self.lock:
            return self.store.rate(tid, ratings, simulated=simulated)

    # ------------------------------------------------------------------ safety (app/lab/estop.py)
    def latch_estop(self, source: EstopSource = EstopSource.CONSOLE) -> int | None:
        """Zero out and latch (the loop's and the link's E-STOP) without waiting for any lock,
        the store or a thread: what ``POST /api/estop`` does first, on the event loop.
        Returns the id of the trial that was active (the one the E-STOP aborts)."""
        return self.estops.latch(source)

    def submit_estop(self, source: EstopSource = EstopSource.CONSOLE, press: str | None = None) -> Future:
        """``estop(source)`` on the E-STOP's own thread; requests arriving while one waits to
        start share it (a flood of E-STOPs does one write, not one each), and so do the
        requests of one ``press`` (the console sends each press by two routes at once),
        until the latch is cleared."""
        return self.estops.submit(source, press)

    def estop_press_cleared(self, press: str) -> bool:
        """Whether ``press`` (the console's press id) was handled and its latch cleared since:
        a late copy by its second route, not a new press."""
        return self.estops.press_cleared(press)

    def estop(self, source: EstopSource = EstopSource.CONSOLE) -> dict[str, Any]:
        """Stop now (before any bookkeeping), latch, and abort the trial in progress."""
        return self.estops.estop(source)

    def clear_estop(self) -> dict[str, Any]:
        """Release the loop's and the link's latch (ZenohLink keeps the base's E-STOP latched
        until told); 409 while the base still reports its own E-STOP."""
        return self.estops.clear()

    def repeat_now(self, tid: int) -> TrialRow:
        """The replacement of an aborted (or interrupted, or invalid and re-queued) trial next
        in line instead of at the end (Store.repeat_now); not while the participant has a
        trial armed or running."""
        with self.lock:
            tr = self.store.trial(tid)
            active = self.store.trials(tr.participant_id, states=ACTIVE_STATES)
            if active:
                raise ProtocolError(f"cannot repeat {tr.label} now: {active[0].label} is "
                                    f"{active[0].state}")
            return self.store.repeat_now(tid)

    def withdraw(self, pid: int, reason: str) -> dict[str, Any]:
        """Withdraw a participant (Store.withdraw); not while one of their trials is armed or running."""
        with self.lock:
            p = self.store.participant(pid)
            active = self.store.trials(pid, states=ACTIVE_STATES)
            if active:
                raise ProtocolError(f"cannot withdraw {p.code}: {active[0].label} is {active[0].state} "
                                    "(abort it first)")
            return self.store.withdraw(pid, reason)

    def can_put_back(self) -> bool:
        """Whether ``put_back`` can work now: the link is the emulator (robot_link.base.PutBack)."""
        return isinstance(self.link, PutBack) and bool(self.link.simulated)

    def put_back(self) -> dict[str, Any]:
        """The emulated robot back on the start mark (the emulator's reset onto the study's
        scenario), in place of driving it back by teleop; ProtocolError while a trial is
        armed or running, or on a link that cannot (a real robot is driven back)."""
        with self.lock:
            busy = self._busy()
            if busy:
                raise ProtocolError(f"cannot put the robot back: {busy}")
            link = self.link
            if not (isinstance(link, PutBack) and link.simulated):
                raise ProtocolError("cannot put the robot back: only the emulator (pedsafe emulate) can; "
                                    "drive the robot back by teleop")
            self.loop.teleop_release()
            scenario = self.store.study()["settings"]["scenario"]
            try:
                reply = link.put_back(scenario)
            except (RuntimeError, TimeoutError) as exc:
                raise ProtocolError(f"cannot put the robot back: {exc}") from exc
            self.store.log("put_back", None, {"scenario": scenario})
            return {"put_back": True, "scenario": scenario, "emulator": reply}

    def teleop(self, v: float, omega: float, deadman: bool, age: float = 0.0) -> str | None:
        """Forward one teleop message sent ``age`` seconds ago; returns why it is refused
        (None when accepted)."""
        if self.loop.estop_latched:
            self.loop.teleop_release()
            return "E-STOP is latched"
        st = self.loop.status()["trial"]
        if st is not None:
            self.loop.teleop_release()
            return f"{self._who_id(st['id'])} is {st['phase']}: teleop is disabled"
        self.loop.teleop(v, omega, deadman, age)
        return None
