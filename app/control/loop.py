"""The 50 Hz control loop: observe -> navigate -> command, in its own thread.

One tick: ``link.observe()`` and ``link.health()``, pick the mode, compute the
command, send it, hand a ``TickRecord`` to every sink (app/control/ticks.py). Modes:

* ``stopped``: E-STOP latched (ours, or the robot's own, which latches ours) or
  the link is down: zero command. A trial in progress is aborted. Our E-STOP also
  latches the link's own (``link.estop()``, where it has one), so a command already
  on its way is zeroed by the link too.
* ``trial``: a trial is running: its navigator (``nav_core.navigate`` for the paper's four,
  or the study's own, nav_core.navigators) on the observation. A
  link fault (stale odometry/perception, link down) stops the robot and aborts
  the trial; the trial ends by itself at the goal or the timeout (app/control/trial_run.py).
* ``teleop``: no trial armed, deadman held and re-sent within ``teleop_timeout_s``
  (0.15 s: three messages of the console's 20 Hz), link up with fresh odometry:
  the teleop command, clamped to the teleop limits.
* ``idle``: zero command (also while a trial is armed and during the countdown).

Just before a command goes out the tick re-checks, under the lock, that no E-STOP
was latched and the trial (or teleop) it computed for is still the active one: an
E-STOP or abort that arrives while the navigator runs wins.

Arming a trial makes the link forget what it perceived (``link.reset_perception()``),
so the trial starts from what the sensors see then: no ghost track from the previous
trial, no wall map drifted with the odometry since. A failing reset fails the arm.

Sinks are best effort, except the ``critical_sinks`` (the lab's series recorder),
whose failure stops the robot and aborts the trial (app/control/report.py).

Liveness: while a trial is armed or running or teleop is active, a watch thread
(app.control.timing.StallWatch) stops the robot if no tick has completed for
``stall_timeout_s`` (0.5 s wall time; 100 ms aborted healthy trials on a loaded laptop)
and aborts a trial in countdown or running ("control loop stalled"), keeping the ticks
recorded so far. The zero command does not wait for it (ZenohLink's heartbeat stops
repeating a command older than 0.15 s, the base stops after 0.5 s without one).

Time: the thread (app/control/thread.py) ticks every ``1 / (rate_hz * time_scale)`` wall
seconds, each tick ``1 / rate_hz`` seconds of world time (the navigator's ``dt``) - or, on
a link that offers it (``sync_to_odometry``), as each odometry sample arrives (a real
robot, phase-locked) or once per step of a simulated world in lockstep (SimLink); trial
time and the countdown follow ``time_scale`` (app/control/trial_run.py). Watchdogs (teleop
silence, the stall watch) use wall time: they guard a person's hand, not the simulated world.

Everything the loop reports back (a trial went running, a trial ended, the robot's
E-STOP) goes to ``on_event(kind, trial_id, data)`` from the loop thread.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from app.control.report import LoopReport
from app.control.thread import LoopThread
from app.control.ticks import LoopMode, TickRecord, TickSink
from app.control.timing import LoopStats, StallWatch
from app.control.trial_run import COUNTDOWN_S, ActiveTrial, TrialPhase, TrialPlan
from app.study.protocol import TrialState
from nav_core.navigators import step_navigator
from robot_link.base import (
    EstopSource,
    Health,
    LatchingEstop,
    Observation,
    OdometryTrigger,
    PedestrianGate,
    RealtimeThreads,
    RobotLink,
    SteppedWorld,
)
from robot_link.safety import Deadman, Limits, clamp_command

log = logging.getLogger("pedsafe.control")

TELEOP_TIMEOUT_S = 0.15  # wall time without a teleop message before the robot stops
STALL_TIMEOUT_S = 0.5  # wall time without a completed tick before the watch stops the robot
STALLED = "control loop stalled"


def estop_reason(source: EstopSource) -> str:
    """How a trial an E-STOP from ``source`` aborted gives its reason, e.g. "E-STOP (console)"."""
    return f"E-STOP ({source})"


class ControlLoop:
    """Owns the robot command; everything else asks it (thread-safe methods)."""

    def __init__(self, link: RobotLink, sinks: Sequence[TickSink] = (), *, rate_hz: float = 50.0,
                 time_scale: float = 1.0, limits: Limits | None = None,
                 teleop_timeout_s: float = TELEOP_TIMEOUT_S, critical_sinks: Sequence[TickSink] = (),
                 stall_timeout_s: float = STALL_TIMEOUT_S,
                 on_event: Callable[[str, int, dict[str, Any]], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, sync_to_odometry: bool = True) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: must be > 0, got {rate_hz!r}")
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ValueError(f"time_scale: must be > 0, got {time_scale!r}")
        self.link = link
        self._report = LoopReport(sinks, critical_sinks, on_event, stop=self._safe_stop)
        self.dt = 1.0 / rate_hz
        self.time_scale = time_scale
        self.wall_period = self.dt / time_scale
        self.limits = limits or Limits()
        self._clock = clock
        self._lock = threading.RLock()
        self._estop = False
        self._estop_reason: str | None = None
        self._deadman = Deadman(teleop_timeout_s)
        self._teleop_cmd = (0.0, 0.0)
        self._active: ActiveTrial | None = None
        self._last: TickRecord | None = None
        self._last_health: Health | None = None
        self._prev_start: float | None = None
        self.stats = LoopStats(self.wall_period)
        # Never shorter than a few nominal periods (a slowed-down simulation ticks rarely).
        # A link with a real-time path (robot.toml [realtime]) takes the loop's threads onto it.
        promote = link.promote_thread if isinstance(link, RealtimeThreads) else None
        self.watch = StallWatch(max(stall_timeout_s, 3.0 * self.wall_period), self._on_stall, on_start=promote)
        # In real time on a link that offers it, tick on each odometry sample (app/control/thread.py).
        trigger = link.wait_for_odometry if sync_to_odometry and isinstance(link, OdometryTrigger) else None
        self._thread = LoopThread(self.tick, self.wall_period, "pedsafe-control",
                                  trigger=trigger, clock=clock,
                                  on_start=promote, grid=not (isinstance(link, SteppedWorld) and link.lockstep))

    @property
    def sinks(self) -> list[TickSink]:
        """The live list of sinks (append to add one)."""
        return self._report.sinks

    # ------------------------------------------------------------------ thread
    def start(self) -> None:
        if self._thread.start():
            self.watch.start()

    def stop(self) -> None:
        self.watch.stop()
        self._thread.stop()
        self._safe_stop()

    @property
    def alive(self) -> bool:
        return self._thread.alive

    def call_in_loop(self, fn: Callable[[], Any], timeout: float = 5.0) -> Any:
        """Run ``fn`` on the loop thread between ticks (e.g. a world reset) and return its result."""
        return self._thread.call_in_loop(fn, timeout)

    # ------------------------------------------------------------------ requests
    def latch(self, source: EstopSource = EstopSource.CONSOLE) -> int | None:
        """Flag the E-STOP, latch the link's own and send zero: no lock taken, nothing waited
        for (the web server calls it on its event loop before anything else). Returns the id
        of the trial active then (the next tick aborts it, if ``estop`` does not first)."""
        a = self._active
        if not self._estop:
            self._estop, self._estop_reason = True, estop_reason(source)
        if isinstance(self.link, LatchingEstop):
            try:  # the link words it "e-stop (<source>)" itself
                self.link.estop(source)
            except Exception:
                log.exception("link.estop failed")
        self._safe_stop()
        return None if a is None else a.plan.trial_id

    def estop(self, source: EstopSource = EstopSource.CONSOLE) -> int | None:
        """Latch the E-STOP (ours and the link's) and stop now; returns the id of a trial it aborted
        (whose reason is ``estop_reason(source)``)."""
        reason = estop_reason(source)
        # Flag and stop before waiting for the lock: a tick holds it briefly, a stop must not wait.
        self.latch(source)
        with self._lock:
            self._estop, self._estop_reason = True, reason
            self._deadman.release()
            active, self._active = self._active, None
        if active is not None and active.phase == TrialPhase.RUNNING:  # only a running trial has sink data
            self._report.sinks_end(active.plan.info, TrialState.ABORTED, reason)
        return None if active is None else active.plan.trial_id

    def clear_estop(self) -> bool:
        """Unlatch the link's E-STOP, then ours; False (still latched) while the robot's own
        E-STOP is engaged. Teleop needs a fresh deadman press afterwards."""
        if isinstance(self.link, LatchingEstop) and self.link.clear_estop() is False:
            return False
        if self.link.health().estop:
            return False
        with self._lock:
            self._estop, self._estop_reason = False, None
            self._deadman.release()
        return True

    @property
    def estop_latched(self) -> bool:
        return self._estop

    def teleop(self, v: float, omega: float, deadman: bool, age: float = 0.0) -> None:
        """One teleop message: moves the robot only while ``deadman`` keeps arriving.

        ``age`` [s]: how long ago the message was sent; the deadman then runs out
        ``teleop_timeout_s`` after the sending, not the arrival, so messages that waited in
        a queue cannot keep the robot going after the sender stopped."""
        with self._lock:
            if deadman and math.isfinite(v) and math.isfinite(omega) and not self._estop:
                self._teleop_cmd = (float(v), float(omega))
                self._deadman.hold(self._clock() - (max(0.0, age) if math.isfinite(age) else math.inf))
            else:
                self._teleop_cmd = (0.0, 0.0)
                self._deadman.release()

    @property
    def teleop_held(self) -> bool:
        """The deadman is held now (a fresh enough teleop message)."""
        with self._lock:
            return self._deadman.held(self._clock())

    def teleop_release(self) -> None:
        self.teleop(0.0, 0.0, False)

    def arm(self, plan: TrialPlan) -> None:
        """Hold the robot ready for ``plan`` and make the link forget what it perceived.

        RuntimeError (nothing armed, robot stopped) if a trial is active already or the
        link's perception reset fails; the message says why."""
        with self._lock:
            if self._active is not None:
                raise RuntimeError(f"cannot arm trial {plan.trial_id}: trial "
                                   f"{self._active.plan.trial_id} is {self._active.phase}")
            self._deadman.release()
            a = self._active = ActiveTrial(plan=plan)
        # Armed before the reset, so teleop and a second arm are shut out while it runs (an
        # armed trial only holds the robot still); outside the lock, so a slow reset holds up
        # neither the ticks (zero command, stall watch) nor an E-STOP.
        try:
            self.link.reset_perception()
        except Exception as exc:
            with self._lock:
                if self._active is a:
                    self._active = None
            self._safe_stop()
            raise RuntimeError(f"cannot arm trial {plan.trial_id}: perception reset failed "
                               f"({type(exc).__name__}: {exc})") from exc

    def begin_countdown(self, trial_id: int) -> float:
        """Start the 3-2-1; returns its length in wall seconds (scaled by ``time_scale``)."""
        with self._lock:
            a = self._active
            if a is None or a.plan.trial_id != trial_id or a.phase != TrialPhase.ARMED:
                raise RuntimeError(f"trial {trial_id} is not armed in the control loop")
            a.begin_countdown(self.dt)
        return COUNTDOWN_S / self.time_scale

    def cancel(self, trial_id: int, reason: str) -> str | None:
        """Drop the trial from the loop (abort/disarm); returns the phase it was in, None if not active."""
        with self._lock:
            a = self._active
            if a is None or a.plan.trial_id != trial_id:
                return None
            self._active = None
        self._command(0.0, 0.0)
        if a.phase == TrialPhase.RUNNING:
            self._report.sinks_end(a.plan.info, TrialState.ABORTED, reason)
        return a.phase

    def status(self) -> dict[str, Any]:
        with self._lock:
            a = self._active
            rec = self._last
            return {
                "mode": rec.mode if rec else LoopMode.IDLE,
                "estop": self._estop, "estop_reason": self._estop_reason,
                "teleop": self._deadman.held(self._clock()),
                "trial": None if a is None else a.live(self.dt, self.time_scale),
            }

    @property
    def active_plan(self) -> TrialPlan | None:
        a = self._active
        return None if a is None else a.plan

    @property
    def latest(self) -> TickRecord | None:
        return self._last

    @property
    def last_health(self) -> Health | None:
        return self._last_health

    # ------------------------------------------------------------------ the tick
    def tick(self) -> TickRecord | None:
        t_start = time.perf_counter()
        period = self.wall_period if self._prev_start is None else t_start - self._prev_start
        self._prev_start = t_start
        self._thread.run_pending()
        try:
            rec, end = self._tick(t_start, period)
        except Exception as exc:  # a fault anywhere stops the robot
            log.exception("control tick failed")
            self._safe_stop()
            self._abort_active(f"control error: {exc}")
            self.watch.tick_done()
            return None
        self._last = rec
        failed = self._report.tick(rec)
        if failed is not None:  # the trial's data is incomplete: stop and say why
            self._safe_stop()
            self._abort_active(failed)
        elif end is not None:  # after on_tick, so the recorder has the trial's last sample
            self._take_and_end(*end)
        self.stats.add(period, time.perf_counter() - t_start)
        self.watch.tick_done()
        return rec

    def _tick(self, t_start: float, period: float) -> tuple[TickRecord, tuple | None]:
        obs = self.link.observe()
        health = self.link.health()
        self._last_health = health
        nav = None
        end: tuple[ActiveTrial, str, str] | None = None
        v = omega = 0.0
        latched_now = False
        with self._lock:
            if health.estop and not self._estop:  # the robot's own (its link says which, if it can)
                self._estop, self._estop_reason = True, "robot E-STOP" + (
                    f": {health.estop_reason}" if health.estop_reason else "")
                latched_now = True
            a = active = self._active
            estop, estop_reason = self._estop, self._estop_reason
            teleop_on = self._deadman.held(self._clock())
            teleop_cmd = self._teleop_cmd
        if latched_now:
            self._report.event("estop", a.plan.trial_id if a else 0, {"reason": estop_reason})
        t = obs.t
        if estop or not health.link_up:
            mode = LoopMode.STOPPED
            if a is not None:  # the trial says which E-STOP ended it: the base's, or ours (console)
                end = (a, TrialState.ABORTED, (estop_reason or "E-STOP") if estop else
                       "link fault: " + ", ".join(health.reasons or ("link down",)))
                a = None
        elif a is not None and a.phase in (TrialPhase.COUNTDOWN, TrialPhase.RUNNING) and not health.ok:
            mode = LoopMode.STOPPED
            end = (a, TrialState.ABORTED, "link fault: " + ", ".join(health.reasons))
            a = None
        elif a is not None and a.phase == TrialPhase.RUNNING:
            mode = LoopMode.TRIAL
            a.elapsed = obs.t - a.t0
            t = a.elapsed
            p = a.plan
            # The paper's four or a study's own navigator; a non-finite input raises here (the
            # links drop unseen tracks; nav_core.inputs), which stops the robot (tick()).
            assert p.navigator is not None  # TrialPlan.__post_init__ fills it
            nav = step_navigator(p.navigator, obs.robot, obs.ped_pos, obs.ped_vel, obs.walls, obs.goal,
                                 dt=self.dt)
            v, omega = clamp_command(nav.v_cmd, nav.omega_cmd, self.limits)
        elif a is not None:
            mode = LoopMode.IDLE
            if a.phase == TrialPhase.COUNTDOWN:
                failed = self._count_down(a, obs)
                if failed is not None:
                    mode, end, a = LoopMode.STOPPED, (a, TrialState.ABORTED, failed), None
        elif teleop_on and health.odom_age <= 0.2 + self.dt:
            mode = LoopMode.TELEOP
            v, omega = clamp_command(*teleop_cmd, self.limits, teleop=True)
        else:
            mode = LoopMode.IDLE
        if mode == LoopMode.STOPPED:
            self._safe_stop()
        else:
            if (v, omega) != (0.0, 0.0) and not self._still_current(active, mode):
                # An E-STOP, abort or teleop release came in while we computed: it wins.
                mode, v, omega, a = (LoopMode.STOPPED if self._estop else LoopMode.IDLE), 0.0, 0.0, None
            self._command(v, omega)
            if (v, omega) != (0.0, 0.0) and not self._still_current(active, mode):
                self._safe_stop()  # it came in while the command was on its way: zero it again
        rec = TickRecord(t=t, obs=obs, nav=nav, v_cmd=v, omega_cmd=omega, mode=mode, health=health,
                         compute_s=time.perf_counter() - t_start, period_s=period,
                         trial_id=a.plan.trial_id if a is not None and mode == LoopMode.TRIAL else None)
        if a is not None and a.phase == TrialPhase.RUNNING and nav is not None and mode == LoopMode.TRIAL:
            over = a.check_end(obs)
            end = None if over is None else (a, *over)
        return rec, end

    def _still_current(self, active: ActiveTrial | None, mode: str) -> bool:
        """No E-STOP latched, the same trial active, and (teleop) the deadman still held."""
        with self._lock:
            return (not self._estop and self._active is active
                    and (mode != LoopMode.TELEOP or self._deadman.held(self._clock())))

    def _count_down(self, a: ActiveTrial, obs: Observation) -> str | None:
        """One countdown tick; at zero the trial goes running. Returns why it must abort, if so."""
        with self._lock:  # a cancel or E-STOP that took the trial away must not be undone here
            if self._active is not a or self._estop or not a.count_down(obs):
                return None
            if isinstance(self.link, PedestrianGate):
                self.link.set_pedestrians_active(True)
            return self._report.trial_started(a)

    def _take_and_end(self, a: ActiveTrial, state: str, reason: str) -> None:
        with self._lock:
            if self._active is not a:
                return
            self._active = None
        self._report.trial_ended(a, state, reason)

    def _abort_active(self, reason: str) -> None:
        with self._lock:
            a, self._active = self._active, None
        if a is not None:
            self._report.trial_ended(a, TrialState.ABORTED, reason)

    def _on_stall(self) -> bool:
        """The watch saw no tick complete in time: stop, and abort a trial under way.
        False when there is nothing to guard (no trial, no teleop)."""
        # Unlocked reads: the hung tick may hold the lock, and the stop must not wait for it.
        if self._active is None and not self._deadman.held(self._clock()):
            return False
        self._safe_stop()
        log.error("control loop stalled for %.0f ms: robot stopped", self.watch.stalled_for() * 1e3)
        if not self._lock.acquire(timeout=1.0):
            log.error("control loop stalled holding its lock: trial left to the link's timeouts")
            return True
        try:
            self._deadman.release()
            a = self._active
            if a is None or a.phase == TrialPhase.ARMED:
                return True
            self._active = None
        finally:
            self._lock.release()
        self._report.trial_ended(a, TrialState.ABORTED, STALLED)
        return True

    # ------------------------------------------------------------------ helpers
    def _command(self, v: float, omega: float) -> None:
        try:
            self.link.command(v, omega)
        except Exception:
            log.exception("link.command failed")
            self._safe_stop()

    def _safe_stop(self) -> None:
        try:
            self.link.stop()
        except Exception:
            log.exception("link.stop failed")
