"""The control loop under the navigator's input rule and with a navigator of one's own,
driven tick by tick on the real SimLink."""

from __future__ import annotations

import dataclasses

import numpy as np

from app.control.loop import ControlLoop, TrialPlan
from app.control.ticks import TrialInfo
from nav_core.examples.velocity_obstacle import VelocityObstacle
from nav_core.params import Variant, params_for
from robot_link.sim_link import SimLink


def running(navigator=None):
    events = []
    link = SimLink("facing", seed=0, autostart=False)
    loop = ControlLoop(link, on_event=lambda k, tid, d: events.append((k, tid, d)))
    info = TrialInfo(trial_id=1, participant_code="P01", variant_code="A", variant=None)
    variant = Variant.SFM if navigator is None else "VO"
    loop.arm(TrialPlan(trial_id=1, info=info, variant=variant, params=params_for(Variant.SFM),
                       navigator=navigator))
    loop.begin_countdown(1)
    while loop.status()["trial"]["phase"] != "running":
        link.step()
        loop.tick()
    for _ in range(30):
        link.step()
        loop.tick()
    return loop, link, events


def test_a_non_finite_track_the_link_did_not_mark_stops_the_robot_and_names_the_row():
    loop, link, events = running()
    assert link.world.robot.v > 0.3
    real = link.observe

    def poisoned():
        obs = real()
        pos = obs.ped_pos.copy()
        pos[0, 1] = np.nan
        return dataclasses.replace(obs, ped_pos=pos)

    link.observe = poisoned
    link.step()
    assert loop.tick() is None  # the tick failed ...
    ended = [d for k, _, d in events if k == "ended"]
    assert ended and "ped_pos[0]: not finite" in ended[-1]["reason"]  # ... and said why
    assert loop.status()["trial"] is None
    link.observe = real
    for _ in range(60):  # the robot brakes to a halt
        link.step()
        loop.tick()
    assert link.world.robot.v == 0.0


def test_the_loop_steps_a_navigator_of_ones_own():
    loop, link, _ = running(VelocityObstacle())
    rec = loop.latest
    assert rec.mode == "trial" and rec.nav is not None
    assert np.all(rec.nav.f_des == 0.0) and rec.v_cmd > 0.3  # the VO has no forces, and it drives
