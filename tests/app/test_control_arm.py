"""Arming resets the link's perception: once per trial, and a failing reset fails the arm
(loop idle, robot stopped, HTTP 409 with the reason) rather than starting a trial on stale
tracks or a drifted wall map."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from app.control.loop import ControlLoop, TrialPlan
from app.control.ticks import TrialInfo
from app.store.series import SeriesRecorder
from nav_core.params import Variant, params_for
from robot_link.base import EstopSource
from tests.app.app_fake_robot import FakeLink
from tests.app.apptest_support import ProbedSimLink, serve


def plan(tid=1):
    info = TrialInfo(trial_id=tid, participant_code="P01", variant_code="A", variant=None)
    return TrialPlan(trial_id=tid, info=info, variant=Variant.SFM, params=params_for(Variant.SFM))


def make(link=None):
    events = []
    link = link or FakeLink()
    loop = ControlLoop(link, [SeriesRecorder()], on_event=lambda k, tid, d: events.append((k, tid, d)))
    return loop, link, events


def run_to_end(loop, events, max_ticks=5000):
    for _ in range(max_ticks):
        loop.tick()
        if events and events[-1][0] == "ended":
            return events[-1][2]
    raise AssertionError("trial did not end")


def test_arm_resets_perception_once_per_trial():
    loop, link, events = make()
    assert link.perception_resets == 0
    for _ in range(5):
        loop.tick()
    assert link.perception_resets == 0  # ticking, idle or teleop, never resets
    loop.arm(plan(1))
    assert link.perception_resets == 1
    loop.begin_countdown(1)
    assert run_to_end(loop, events)["reason"] == "goal"
    assert link.perception_resets == 1  # not again at the countdown, the start or the end
    link.reset("facing", 0, None)
    loop.arm(plan(2))
    assert link.perception_resets == 2
    assert loop.cancel(2, "disarmed") == "armed"
    loop.arm(plan(3))  # disarmed and armed again: a new reset
    assert link.perception_resets == 3 and loop.active_plan.trial_id == 3


def test_arm_refused_while_a_trial_is_active_does_not_reset():
    loop, link, events = make()
    loop.arm(plan(1))
    with pytest.raises(RuntimeError, match="cannot arm trial 2: trial 1 is armed"):
        loop.arm(plan(2))
    assert link.perception_resets == 1  # the held trial's perception is left alone
    assert loop.active_plan.trial_id == 1


def test_failing_reset_fails_the_arm_leaves_the_loop_idle_and_the_robot_stopped():
    loop, link, events = make()
    loop.teleop(0.4, 0.0, True)  # the experimenter was driving the robot to the start
    assert loop.tick().mode == "teleop" and link.robot.v > 0
    link.perception_reset_error = OSError("lidar driver not answering")
    stops = link.stops
    with pytest.raises(RuntimeError) as err:
        loop.arm(plan(1))
    msg = str(err.value)
    assert msg == "cannot arm trial 1: perception reset failed (OSError: lidar driver not answering)"
    assert isinstance(err.value.__cause__, OSError)
    assert link.perception_resets == 1
    assert link.stops == stops + 1 and link.commands[-1] == (0.0, 0.0)
    assert loop.status()["trial"] is None and loop.active_plan is None
    with pytest.raises(RuntimeError, match="not armed"):
        loop.begin_countdown(1)
    for _ in range(5):  # nothing armed and the deadman released: idle, zero command
        r = loop.tick()
        assert r.mode == "idle" and (r.v_cmd, r.omega_cmd) == (0.0, 0.0)
    assert events == []  # no trial was ever under way
    # The fault cleared, the same trial arms and runs.
    link.perception_reset_error = None
    link.reset("facing", 0, None)
    loop.arm(plan(1))
    assert link.perception_resets == 2 and loop.status()["trial"]["phase"] == "armed"
    loop.begin_countdown(1)
    assert run_to_end(loop, events)["state"] == "finished"


class ResetProbe(FakeLink):
    """Runs ``during(self)`` inside reset_perception (which it may raise out of): what the
    rest of the loop sees while an arm resets the link."""

    during = None

    def reset_perception(self):
        super().reset_perception()
        if self.during is not None:
            self.during(self)


def test_during_the_reset_ticks_go_on_the_robot_stays_still_and_a_second_arm_is_refused():
    link = ResetProbe()
    loop, _, events = make(link)
    seen = {}

    def during(lk):
        loop.teleop(0.5, 0.0, True)  # a teleop message arriving mid-arm does not drive
        # A tick on another thread must not wait for arm (the reset runs outside the loop's
        # lock): the join is a bound on waiting, the assertion is that the tick finished.
        th = threading.Thread(target=lambda: seen.setdefault("rec", loop.tick()))
        th.start()
        th.join(10)
        seen["ticked"] = not th.is_alive()
        try:
            loop.arm(plan(2))
        except RuntimeError as exc:
            seen["second"] = str(exc)

    link.during = during
    loop.arm(plan(1))
    assert seen["ticked"], "a tick blocked behind the perception reset"
    rec = seen["rec"]
    assert rec.mode == "idle" and (rec.v_cmd, rec.omega_cmd) == (0.0, 0.0)
    assert seen["second"] == "cannot arm trial 2: trial 1 is armed"
    assert link.perception_resets == 1 and loop.active_plan.trial_id == 1
    assert all(c == (0.0, 0.0) for c in link.commands)
    assert events == []


def test_estop_during_a_failing_reset_stays_latched_and_nothing_is_armed():
    link = ResetProbe()
    loop, _, events = make(link)

    def during(lk):
        assert loop.estop(EstopSource.CONSOLE) == 1  # the trial held armed is dropped at once
        raise TimeoutError("tracker busy")

    link.during = during
    with pytest.raises(RuntimeError, match=r"^cannot arm trial 1: perception reset failed "
                                           r"\(TimeoutError: tracker busy\)$"):
        loop.arm(plan(1))
    assert loop.status()["trial"] is None and loop.estop_latched
    assert loop.tick().mode == "stopped"
    assert events == []  # an armed trial has nothing to end in the sinks or the store


# ----------------------------------------------------------------------------- over HTTP

class FailingResetSim(ProbedSimLink):
    """The real SimLink whose perception reset fails while ``reset_error`` is set."""

    def __init__(self, *a, **kw):
        self.reset_error: Exception | None = None
        self.perception_resets = 0
        super().__init__(*a, **kw)

    def reset_perception(self):
        self.perception_resets += 1
        if self.reset_error is not None:
            raise self.reset_error


def test_arm_endpoint_answers_409_with_the_reason_and_keeps_the_trial_scheduled(tmp_path):
    link = FailingResetSim("facing", seed=0, time_scale=20.0)
    with serve(tmp_path, link=link) as s:
        p = s.register()
        tid = p["schedule"][0]["trial_id"]
        link.reset_error = OSError("perception node not running")
        r = s.post(f"/api/trials/{tid}/arm")
        assert r.status_code == 409, r.text
        assert r.json()["detail"] == ("cannot arm P01 trial 1 of 20: perception reset failed "
                                      "(OSError: perception node not running)")
        assert link.perception_resets == 1
        tr = s.trial(tid)
        assert tr["state"] == "scheduled" and tr["armed_at"] is None and tr["live"] is None
        st = s.get("/api/status").json()
        assert st["trial"] is None and st["mode"] in ("idle", "stopped")
        assert link.world.robot.v == 0.0
        kinds = [(e["kind"], (e["detail"] or {}).get("reason")) for e in s.get(f"/api/trials/{tid}/events").json()]
        assert kinds == [("arm", None), ("disarm", r.json()["detail"])]
        # The start button has nothing to start.
        assert s.post(f"/api/trials/{tid}/start").status_code == 409
        # Once perception answers, the same trial arms (and resets again).
        link.reset_error = None
        r = s.post(f"/api/trials/{tid}/arm")
        assert r.status_code == 200 and r.json()["state"] == "armed" and r.json()["live"]["phase"] == "armed"
        assert link.perception_resets == 2


def test_arm_on_the_simulator_leaves_its_ground_truth_as_it_was():
    from robot_link.base import RobotLink
    from robot_link.sim_link import SimLink

    link = SimLink("facing", seed=2, autostart=False)
    assert isinstance(link, RobotLink)  # the Protocol's reset_perception included
    link.step(10)
    before = link.observe()
    ControlLoop(link).arm(plan(1))
    after = link.observe()
    assert after.t == before.t and after.robot == before.robot
    for field in ("ped_pos", "ped_vel", "ped_ids", "walls", "truth_ped_pos"):
        np.testing.assert_array_equal(getattr(after, field), getattr(before, field))
    assert before.ped_pos.shape[0] >= 1 and before.walls.shape[0] >= 1  # something to keep
