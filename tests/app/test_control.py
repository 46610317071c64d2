"""The control loop against a tiny kinematic robot (tests/app/app_fake_robot.py)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from app.control.loop import ControlLoop, TrialPlan
from app.control.ticks import TrialInfo
from app.control.timing import LoopStats
from app.control.trial_run import COUNTDOWN_S
from app.store.series import SeriesRecorder, load_series, save_series
from nav_core.params import Variant, params_for
from robot_link.base import EstopSource
from tests.app.app_fake_robot import FakeLink


def plan(tid=1, variant=Variant.SFM, **kw):
    info = TrialInfo(trial_id=tid, participant_code="P01", variant_code="A", variant=None)
    return TrialPlan(trial_id=tid, info=info, variant=variant, params=params_for(variant), **kw)


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def make(**kw):
    events = []
    link = FakeLink()
    rec = SeriesRecorder()
    loop = ControlLoop(link, [rec], on_event=lambda k, tid, d: events.append((k, tid, d)), **kw)
    return loop, link, rec, events


def run_until_ended(loop, events, max_ticks=5000):
    for _ in range(max_ticks):
        loop.tick()
        if any(e[0] == "ended" for e in events):
            return
    raise AssertionError("trial did not end")


@pytest.mark.parametrize("variant", list(Variant))
def test_trial_runs_countdown_then_navigates_past_pedestrian_to_goal(variant):
    loop, link, rec, events = make()
    loop.arm(plan(variant=variant))
    for _ in range(10):  # armed: robot held still, pedestrian waiting
        assert loop.tick().mode == "idle"
    assert link.robot.x == 0.0 and not link.active
    wall = loop.begin_countdown(1)
    assert wall == pytest.approx(COUNTDOWN_S)
    n_countdown = round(COUNTDOWN_S * 50)
    for _ in range(n_countdown - 1):
        r = loop.tick()
        assert r.mode == "idle" and r.v_cmd == 0.0
    assert not link.active and events == []
    loop.tick()  # countdown reaches 0: go
    assert link.active and [e[0] for e in events] == ["running"]
    r = loop.tick()
    assert r.mode == "trial" and r.trial_id == 1 and r.nav is not None and r.v_cmd > 0
    run_until_ended(loop, events)
    kind, tid, data = events[-1]
    assert (kind, tid, data["state"], data["reason"]) == ("ended", 1, "finished", "goal")
    assert np.hypot(link.robot.x - 10.0, link.robot.y) <= 0.5
    assert link.ped[0] < link.robot.x  # the pedestrian is behind the robot
    assert loop.status()["trial"] is None
    arrays = rec.take(1)
    assert arrays is not None and rec.take(1) is None
    t = arrays["t"]
    assert t.size > 50 and np.all(np.diff(t) > 0)
    assert arrays["ped_xy"].shape == (t.size, 1, 2)
    # Elapsed trial time is the link's clock: 1 dt per tick.
    assert t[-1] == pytest.approx(data["elapsed"]) and data["elapsed"] == pytest.approx(t.size * 0.02, abs=0.03)
    assert loop.tick().mode == "idle"


def test_timeout_finishes_with_reason():
    loop, link, rec, events = make()
    loop.arm(plan(timeout_s=1.0))
    loop.begin_countdown(1)
    run_until_ended(loop, events)
    assert events[-1][2]["state"] == "finished" and events[-1][2]["reason"] == "timeout"
    assert events[-1][2]["elapsed"] == pytest.approx(1.0, abs=0.021)


def test_estop_latches_stops_and_aborts_running_trial():
    loop, link, rec, events = make()
    loop.arm(plan())
    loop.begin_countdown(1)
    for _ in range(200):
        loop.tick()
    assert link.robot.v > 0
    stops = link.stops
    assert loop.estop() == 1
    assert link.stops == stops + 1 and link.commands[-1] == (0.0, 0.0)
    assert rec.take(1) is not None  # the sinks heard the trial end
    loop.teleop(0.5, 0.0, True)
    for _ in range(20):
        r = loop.tick()
        assert r.mode == "stopped" and r.v_cmd == 0.0 and r.omega_cmd == 0.0
    assert link.robot.v == 0.0
    assert loop.status()["estop"] is True
    with pytest.raises(RuntimeError):
        loop.begin_countdown(1)
    loop.clear_estop()
    assert loop.tick().mode == "idle"


def test_robot_estop_button_latches_until_cleared():
    loop, link, rec, events = make()
    loop.arm(plan())
    loop.begin_countdown(1)
    for _ in range(200):
        loop.tick()
    link.estop_button = True
    assert loop.tick().mode == "stopped"
    assert [e[0] for e in events] == ["running", "estop", "ended"]
    # The trial and the loop's latch say which E-STOP: the base's, in the link's words.
    assert events[1][2]["reason"] == loop.status()["estop_reason"] == "robot E-STOP: robot e-stop"
    assert events[-1][2]["state"] == "aborted" and events[-1][2]["reason"] == "robot E-STOP: robot e-stop"
    link.estop_button = False
    assert loop.tick().mode == "stopped"  # still latched
    loop.clear_estop()
    assert loop.tick().mode == "idle"


def test_a_tick_that_meets_our_estop_first_ends_the_trial_with_its_reason():
    loop, link, rec, events = make()
    loop.arm(plan())
    loop.begin_countdown(1)
    for _ in range(200):
        loop.tick()
    # What estop() flags before it waits for the lock: a tick in between ends the trial.
    loop._estop, loop._estop_reason = True, "E-STOP (console)"
    assert loop.tick().mode == "stopped"
    assert events[-1][2]["state"] == "aborted" and events[-1][2]["reason"] == "E-STOP (console)"


def test_perception_fault_aborts_running_trial():
    loop, link, rec, events = make()
    loop.arm(plan())
    loop.begin_countdown(1)
    for _ in range(200):
        loop.tick()
    link.stale_perception = True
    r = loop.tick()
    assert r.mode == "stopped" and r.v_cmd == 0.0
    assert events[-1][2]["state"] == "aborted" and "perception stale" in events[-1][2]["reason"]


def test_teleop_needs_deadman_refreshed_within_150_ms_and_is_capped():
    clock = Clock()
    loop, link, rec, events = make(clock=clock)
    loop.teleop(0.3, 0.2, True)
    r = loop.tick()
    assert r.mode == "teleop" and (r.v_cmd, r.omega_cmd) == (0.3, 0.2)
    loop.teleop(5.0, -9.0, True)
    r = loop.tick()
    lim = loop.limits
    assert (r.v_cmd, r.omega_cmd) == (lim.teleop_v_max, -lim.teleop_omega_max)
    clock.now += 0.14  # the console sends at 20 Hz: two messages lost still drive
    assert loop.tick().mode == "teleop"
    clock.now += 0.02  # 160 ms of silence
    r = loop.tick()
    assert r.mode == "idle" and r.v_cmd == 0.0
    loop.teleop(0.3, 0.0, True)
    assert loop.tick().mode == "teleop"
    loop.teleop(0.3, 0.0, False)  # deadman released
    assert loop.tick().v_cmd == 0.0
    loop.teleop(float("nan"), 0.0, True)
    assert loop.tick().v_cmd == 0.0
    loop.teleop(0.3, 0.0, True)
    loop.arm(plan())  # arming takes the robot away from teleop
    assert loop.tick().v_cmd == 0.0


def test_control_error_stops_robot_and_aborts():
    loop, link, rec, events = make()
    loop.arm(plan())
    loop.begin_countdown(1)
    for _ in range(200):
        loop.tick()
    bad = link.observe

    def broken():
        o = bad()
        return o.__class__(**{**o.__dict__, "goal": np.array([1.0, 2.0, 3.0])})

    link.observe = broken
    stops = link.stops
    assert loop.tick() is None
    assert link.stops == stops + 1
    assert events[-1][2]["state"] == "aborted" and "control error" in events[-1][2]["reason"]
    assert "goal" in events[-1][2]["reason"]


def test_failing_sink_does_not_stop_the_loop():
    class Bad:
        def on_trial_start(self, info): raise RuntimeError("x")
        def on_tick(self, record): raise RuntimeError("x")
        def on_trial_end(self, info, state, reason): raise RuntimeError("x")

    loop, link, rec, events = make()
    loop.sinks.insert(0, Bad())
    loop.arm(plan())
    loop.begin_countdown(1)
    run_until_ended(loop, events)
    assert events[-1][2]["state"] == "finished" and rec.take(1) is not None


def test_thread_ticks_and_reports_timing_and_runs_requests_on_its_thread():
    loop, link, rec, events = make(time_scale=4.0)
    assert loop.wall_period == pytest.approx(0.005)
    loop.start()
    try:
        deadline = time.monotonic() + 20
        while loop.stats.ticks < 40 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert loop.stats.ticks >= 40
        assert loop.call_in_loop(lambda: threading.current_thread().name) == "pedsafe-control"
        snap = loop.stats.snapshot()
        for key in ("period_p50_ms", "period_p99_ms", "compute_p50_ms", "compute_p99_ms", "jitter_p99_ms"):
            assert snap[key] is not None and snap[key] >= 0
        assert snap["period_p99_ms"] >= snap["period_p50_ms"]
        with pytest.raises(ZeroDivisionError):
            loop.call_in_loop(lambda: 1 / 0)
    finally:
        loop.stop()
    assert not loop.alive


def test_loop_stats_percentiles_match_numpy():
    s = LoopStats(0.02, window=100)
    rng = np.random.default_rng(1)
    per = 0.02 + rng.normal(0, 0.001, 250)
    comp = rng.uniform(0.001, 0.003, 250)
    for p, c in zip(per, comp):
        s.add(p, c)
    snap = s.snapshot()
    assert snap["ticks"] == 250
    assert snap["period_p99_ms"] == pytest.approx(np.percentile(per[-100:], 99) * 1e3, abs=1e-3)
    assert snap["compute_p50_ms"] == pytest.approx(np.median(comp[-100:]) * 1e3, abs=1e-3)
    assert snap["jitter_p99_ms"] == pytest.approx(np.percentile(np.abs(per[-100:] - 0.02), 99) * 1e3, abs=1e-3)
    assert snap["period_p50_ms"] == pytest.approx(np.median(per[-100:]) * 1e3, abs=1e-3)
    assert snap["compute_p99_ms"] == pytest.approx(np.percentile(comp[-100:], 99) * 1e3, abs=1e-3)
    assert LoopStats(0.02).snapshot()["period_p50_ms"] is None


def test_loop_stats_reuse_percentiles_for_max_age_but_count_every_tick():
    now = [0.0]
    s = LoopStats(0.02, window=10, max_age=0.1, clock=lambda: now[0])
    s.add(0.020, 0.001)
    first = s.snapshot()
    assert first["period_p50_ms"] == pytest.approx(20.0)
    s.add(0.040, 0.030)  # an overrun, within max_age of the last computation
    now[0] = 0.05
    snap = s.snapshot()
    assert snap["period_p50_ms"] == pytest.approx(20.0) and snap["ticks"] == 2 and snap["overruns"] == 1
    now[0] = 0.1  # max_age passed: computed anew
    assert s.snapshot()["period_p50_ms"] == pytest.approx(np.median([20.0, 40.0]))
    now[0] = 5.0  # no tick since: the same figures, however old, and not computed again
    computed = []
    s._percentiles = lambda: computed.append(1) or {}
    assert s.snapshot()["period_p99_ms"] == pytest.approx(np.percentile([20.0, 40.0], 99))
    assert computed == []
    s.add(0.02, 0.001)  # a tick, and max_age passed: computed anew
    assert s.snapshot().get("period_p99_ms") is None and computed == [1]


def test_series_file_round_trip(tmp_path):
    loop, link, rec, events = make()
    loop.arm(plan())
    loop.begin_countdown(1)
    run_until_ended(loop, events)
    arrays = rec.take(1)
    path = save_series(tmp_path / "trials" / "1.npz", arrays)
    back = load_series(path)
    assert back["meta"]["trial_id"] == 1 and back["meta"]["ground_truth_pedestrians"] is True
    np.testing.assert_array_equal(back["robot_xy"], arrays["robot_xy"])
    assert back["walls"].shape == (2, 2, 2)
    assert not list((tmp_path / "trials").glob("*.tmp*"))


@pytest.mark.parametrize("variant", list(Variant))
def test_trial_on_the_real_simulator_reaches_the_goal_past_the_pedestrian(variant):
    from robot_link.sim_link import SimLink

    link = SimLink("facing", seed=3, autostart=False)
    events = []
    rec = SeriesRecorder()
    loop = ControlLoop(link, [rec], on_event=lambda k, tid, d: events.append((k, tid, d)))
    link.reset("facing", 3, None)
    loop.arm(plan(variant=variant, timeout_s=60.0))
    loop.begin_countdown(1)
    for _ in range(60 * 50 + 200):
        loop.tick()
        link.step()  # one 20 ms world step per control tick: deterministic
        if any(e[0] == "ended" for e in events):
            break
    end = events[-1][2]
    assert (end["state"], end["reason"]) == ("finished", "goal")
    w = link.world
    assert np.hypot(*(w.robot.position - w.goal)) <= 0.5
    arrays = rec.take(1)
    along = (arrays["ped_xy"][:, 0] - arrays["robot_xy"]) @ np.array([1.0, 0.0])
    assert along[0] > 0 > along[-1]  # ahead at the start, behind at the end
    d = np.hypot(*(arrays["robot_xy"] - arrays["ped_xy"][:, 0]).T)
    assert d.min() > 0.5  # a pass, not a collision (bodies ~0.3 m + 0.25 m)


# ----------------------------------------------------------------------------- races and faults

class LoggingSim:
    """The real SimLink, logging every command/stop/estop call in order."""

    def __new__(cls, *a, **kw):
        from robot_link.sim_link import SimLink

        class _Logging(SimLink):
            def __init__(self, *a, **kw):
                self.log = []
                super().__init__(*a, **kw)

            def command(self, v, omega):
                self.log.append(("command", v, omega))
                super().command(v, omega)

            def stop(self):
                self.log.append(("stop",))
                super().stop()

            def estop(self, reason="console"):
                self.log.append(("estop",))
                super().estop(reason)

        return _Logging(*a, **kw)


def wait(pred, timeout=10.0):
    """Poll ``pred`` (a bound on waiting, not a speed assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return bool(pred())


def running_on_sim(events):
    link = LoggingSim("facing", seed=0, autostart=False)
    loop = ControlLoop(link, on_event=lambda k, tid, d: events.append((k, tid, d)))
    loop.arm(plan())
    loop.begin_countdown(1)
    while loop.status()["trial"]["phase"] != "running":
        link.step()
        loop.tick()
    for _ in range(30):
        link.step()
        loop.tick()
    assert link.world.robot.v > 0.3
    return loop, link


@pytest.mark.parametrize("action", ["estop", "abort"])
def test_estop_or_abort_while_the_navigator_runs_wins_over_its_command(action, monkeypatch):
    import app.control.loop as control

    events = []
    loop, link = running_on_sim(events)
    inside, hold = threading.Event(), threading.Event()
    real = control.step_navigator  # what the loop calls for the trial's navigator

    def slow_navigate(*a, **kw):
        inside.set()
        assert hold.wait(10)
        return real(*a, **kw)

    monkeypatch.setattr(control, "step_navigator", slow_navigate)
    link.log.clear()
    th = threading.Thread(target=loop.tick)
    th.start()
    assert inside.wait(10)
    if action == "estop":
        assert loop.estop(EstopSource.CONSOLE) == 1
    else:
        assert loop.cancel(1, "aborted by the experimenter") == "running"
    n = len(link.log)
    hold.set()
    th.join(10)
    moving = [c for c in link.log[n:] if c[0] == "command" and c[1:] != (0.0, 0.0)]
    assert moving == [], "a command computed before the stop reached the link after it"
    if action == "estop":
        assert ("estop",) in link.log[:n] and link.health().estop  # the link's latch is set too
    for _ in range(60):  # and the base brakes to a halt
        link.step()
        loop.tick()
    assert link.world.robot.v == 0.0


def test_a_countdown_ending_while_the_trial_is_cancelled_does_not_start_it():
    class CancellingClock(Clock):
        loop = None
        cancel_next = False
        result = None

        def __call__(self):
            if self.cancel_next:  # the abort arrives after the tick read the active trial
                self.cancel_next = False
                self.result = self.loop.cancel(1, "aborted during the countdown")
            return self.now

    clock = CancellingClock()
    loop, link, rec, events = make(clock=clock)
    clock.loop = loop
    loop.arm(plan())
    loop.begin_countdown(1)
    for _ in range(round(COUNTDOWN_S * 50) - 1):
        loop.tick()
    assert events == [] and loop.status()["trial"]["phase"] == "countdown"
    clock.cancel_next = True
    loop.tick()  # the countdown's last tick
    assert clock.result == "countdown"
    assert events == [] and not link.active and loop.status()["trial"] is None
    assert rec.take(1) is None
    for _ in range(5):
        assert loop.tick().mode == "idle"
    assert all(c == (0.0, 0.0) for c in link.commands)


class CallLog:
    def __init__(self):
        self.calls = []

    def on_trial_start(self, info):
        self.calls.append(("start", info.trial_id))

    def on_tick(self, record):
        pass

    def on_trial_end(self, info, state, reason):
        self.calls.append(("end", info.trial_id, state))


@pytest.mark.parametrize("phase", ["armed", "countdown"])
def test_estop_before_the_trial_runs_ends_nothing_in_the_sinks(phase):
    sink = CallLog()
    loop, link, rec, events = make()
    loop.sinks.append(sink)
    loop.arm(plan(tid=2))
    if phase == "countdown":
        loop.begin_countdown(2)
        for _ in range(10):
            loop.tick()
    assert loop.estop() == 2
    assert sink.calls == []  # a view would file the previous trial's ticks under trial 2
    loop.clear_estop()
    loop.arm(plan(tid=3))
    loop.begin_countdown(3)
    run_until_ended(loop, events)
    assert sink.calls == [("start", 3), ("end", 3, "finished")]


def test_clear_estop_refused_while_the_robot_button_is_pressed():
    loop, link, rec, events = make()
    link.estop_button = True
    assert loop.tick().mode == "stopped" and loop.estop_latched
    assert loop.clear_estop() is False and loop.estop_latched
    link.estop_button = False
    assert loop.clear_estop() is True and not loop.estop_latched
    assert loop.tick().mode == "idle"


def test_estop_latches_and_clear_releases_the_links_own_latch():
    from robot_link.sim_link import SimLink

    link = SimLink("facing", autostart=False)
    loop = ControlLoop(link)
    loop.estop(EstopSource.CONSOLE)
    h = link.health()
    assert h.estop and h.reasons == ("e-stop (console)",)
    assert loop.tick().mode == "stopped"
    assert loop.clear_estop() and not link.health().estop and not loop.estop_latched
    assert loop.tick().mode == "idle" and not loop.estop_latched  # not re-latched as "robot E-STOP"


class FlakyRecorder(SeriesRecorder):
    """A series recorder whose storage fails after ``ok_ticks`` trial ticks (or at start)."""

    def __init__(self, ok_ticks=None, fail_start=False):
        super().__init__()
        self.ok_ticks, self.fail_start, self.seen = ok_ticks, fail_start, 0

    def on_trial_start(self, info):
        if self.fail_start:
            raise OSError("no space left on device")
        super().on_trial_start(info)

    def on_tick(self, record):
        if record.trial_id is not None:
            self.seen += 1
            if self.ok_ticks is not None and self.seen > self.ok_ticks:
                raise MemoryError("recorder out of memory")
        super().on_tick(record)


def test_failing_series_recorder_stops_the_robot_and_aborts_with_the_reason():
    events = []
    link = FakeLink()
    rec = FlakyRecorder(ok_ticks=40)
    other = CallLog()
    loop = ControlLoop(link, [other], critical_sinks=[rec],
                       on_event=lambda k, tid, d: events.append((k, tid, d)))
    assert rec in loop.sinks
    loop.arm(plan())
    loop.begin_countdown(1)
    run_until_ended(loop, events)
    kind, tid, data = events[-1]
    assert (kind, tid, data["state"]) == ("ended", 1, "aborted")
    assert data["reason"] == "FlakyRecorder failed: MemoryError: recorder out of memory"
    assert link.commands[-1] == (0.0, 0.0) and link.stops >= 1
    assert other.calls == [("start", 1), ("end", 1, "aborted")]
    assert rec.take(1)["t"].size == 40  # what it did record is kept
    assert loop.status()["trial"] is None


def test_series_recorder_failing_at_trial_start_aborts_at_once():
    events = []
    loop = ControlLoop(FakeLink(), critical_sinks=[FlakyRecorder(fail_start=True)],
                       on_event=lambda k, tid, d: events.append((k, tid, d)))
    loop.arm(plan())
    loop.begin_countdown(1)
    run_until_ended(loop, events)
    assert [e[0] for e in events] == ["running", "ended"]
    assert events[-1][2]["state"] == "aborted" and "no space left on device" in events[-1][2]["reason"]
    assert events[-1][2]["elapsed"] == 0.0


class Blocker:
    """A sink (or navigator) that hangs once ``armed`` until released."""

    def __init__(self):
        self.armed, self.inside, self.release = False, threading.Event(), threading.Event()

    def hang(self):
        if self.armed:
            self.armed = False
            self.inside.set()
            self.release.wait(10)

    def on_trial_start(self, info):
        pass

    def on_tick(self, record):
        if record.mode in ("trial", "teleop"):
            self.hang()

    def on_trial_end(self, info, state, reason):
        pass


@pytest.mark.parametrize("where", ["sink", "navigate"])
def test_stalled_loop_stops_the_robot_and_aborts_the_trial_keeping_its_data(where, monkeypatch):
    import app.control.loop as control

    events = []
    link = FakeLink()
    rec = SeriesRecorder()
    blocker = Blocker()
    loop = ControlLoop(link, [rec, blocker] if where == "sink" else [rec], time_scale=10.0,
                       on_event=lambda k, tid, d: events.append((k, tid, d)))
    if where == "navigate":
        real = control.step_navigator

        def navigate(*a, **kw):
            blocker.hang()
            return real(*a, **kw)

        monkeypatch.setattr(control, "step_navigator", navigate)
    loop.arm(plan())
    loop.begin_countdown(1)
    loop.start()
    try:
        assert wait(lambda: (st := loop.status()["trial"]) and st["elapsed"] > 0.5)
        blocker.armed = True
        assert blocker.inside.wait(10)
        n, stops = len(link.commands), link.stops
        assert wait(lambda: any(e[0] == "ended" for e in events)), "the stall went unnoticed"
        assert link.stops > stops
        kind, tid, data = events[-1]
        assert (tid, data["state"], data["reason"]) == (1, "aborted", "control loop stalled")
        assert rec.take(1)["t"].size > 10  # the ticks recorded before the stall are kept
        blocker.release.set()
        assert wait(lambda: loop.stats.ticks > 0 and len(link.commands) > n + 10)
        # the hung tick's own command (navigate case) never goes out once it resumes
        assert all(c == (0.0, 0.0) for c in link.commands[n:])
        assert [e[0] for e in events].count("ended") == 1
    finally:
        blocker.release.set()
        loop.stop()


def test_stalled_loop_during_teleop_stops_the_robot():
    link = FakeLink()
    blocker = Blocker()
    loop = ControlLoop(link, [blocker], time_scale=10.0)
    loop.start()
    stop_sending = threading.Event()

    def console():  # the experimenter keeps the deadman down at 20 Hz
        while not stop_sending.is_set():
            loop.teleop(0.5, 0.0, True)
            stop_sending.wait(0.05)

    th = threading.Thread(target=console, daemon=True)
    th.start()
    try:
        assert wait(lambda: link.commands and link.commands[-1] == (0.5, 0.0))
        blocker.armed = True
        assert blocker.inside.wait(10)
        stops = link.stops
        assert wait(lambda: link.stops > stops), "the stall went unnoticed"
        assert link.commands[-1] == (0.0, 0.0)
    finally:
        stop_sending.set()
        blocker.release.set()
        loop.stop()
        th.join(5)
