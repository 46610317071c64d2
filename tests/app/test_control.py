"""The control loop against a tiny kinematic robot (tests/app/app_fake_robot.py)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from app.control import COUNTDOWN_S, ControlLoop, LoopStats, TrialPlan
from app.series import SeriesRecorder, load_series, save_series
from app.ticks import TrialInfo
from app_fake_robot import FakeLink
from nav_core.params import Variant, params_for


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
    assert events[-1][2]["state"] == "aborted" and events[-1][2]["reason"] == "E-STOP"
    link.estop_button = False
    assert loop.tick().mode == "stopped"  # still latched
    loop.clear_estop()
    assert loop.tick().mode == "idle"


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


def test_teleop_needs_deadman_refreshed_within_300_ms_and_is_capped():
    clock = Clock()
    loop, link, rec, events = make(clock=clock)
    loop.teleop(0.3, 0.2, True)
    r = loop.tick()
    assert r.mode == "teleop" and (r.v_cmd, r.omega_cmd) == (0.3, 0.2)
    loop.teleop(5.0, -9.0, True)
    r = loop.tick()
    lim = loop.limits
    assert (r.v_cmd, r.omega_cmd) == (lim.teleop_v_max, -lim.teleop_omega_max)
    clock.now += 0.29
    assert loop.tick().mode == "teleop"
    clock.now += 0.02  # 310 ms of silence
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
    assert LoopStats(0.02).snapshot()["period_p50_ms"] is None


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
