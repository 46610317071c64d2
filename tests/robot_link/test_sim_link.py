"""SimLink: the simulated base's behaviour, trials, threading and the simulated clock."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from nav_core.pedestrian import PedestrianTraits
from nav_core.scenarios import make_scenario
from nav_core.sim import run_trial
from robot_link.base import RobotLink
from robot_link.sim_link import LOCK_GRACE, SimLink


@pytest.fixture
def link():
    lk = SimLink("facing", seed=1, autostart=False)
    yield lk
    lk.close()


def test_is_a_robot_link(link):
    assert isinstance(link, RobotLink)
    obs = link.observe()
    assert obs.truth_ped_pos is not None and obs.truth_ped_vel is not None
    np.testing.assert_array_equal(obs.ped_pos, obs.truth_ped_pos)
    assert obs.ped_ids.tolist() == [0]
    assert obs.walls.shape == (2, 2, 2)
    assert obs.stamp_odom == obs.stamp_peds == obs.stamp_walls == obs.t == 0.0


def test_reset_places_the_same_scenario_as_run_trial():
    lk = SimLink("facing", seed=7, autostart=False)
    sc = make_scenario("facing", 0)
    r = run_trial("facing", "SFM", seed=7, metrics=False)
    obs = lk.observe()
    np.testing.assert_array_equal(obs.ped_pos, r.ped_pos[0])
    assert (obs.robot.x, obs.robot.y) == (r.robot_x[0], r.robot_y[0])
    lk.reset(sc, seed=2)
    np.testing.assert_array_equal(lk.observe().ped_pos, sc.ped_start)
    np.testing.assert_array_equal(lk.observe().goal, sc.robot_goal)
    lk.close()


def test_teleop_command_accelerates_at_the_limit_and_holds(link):
    x0 = link.observe().robot.x
    link.command(1.0, 0.0)
    link.step(10)  # 0.2 s at 2 m/s² -> 0.4 m/s
    assert link.observe().robot.v == pytest.approx(0.4)
    for _ in range(10):
        link.command(1.0, 0.0)
        link.step(10)
    obs = link.observe()
    assert obs.robot.v == pytest.approx(1.0)
    assert obs.t == pytest.approx(2.2)
    # Distance: 0.5 s ramp (0.25 m) + 1.7 s at 1 m/s.
    assert obs.robot.x - x0 == pytest.approx(0.25 + 1.7, abs=0.02)


def test_turning_command_is_clamped_and_rate_limited(link):
    link.command(0.0, 10.0)
    link.step(5)  # 0.1 s at 6 rad/s² -> 0.6 rad/s
    assert link.observe().robot.omega == pytest.approx(0.6)
    link.command(0.0, 10.0)
    link.step(25)
    assert link.observe().robot.omega == pytest.approx(2.52)


def test_command_timeout_zeroes_the_base(link):
    link.command(1.0, 0.5)
    link.step(25)  # 0.5 s: still within the timeout
    obs = link.observe()
    assert obs.robot.v == pytest.approx(1.0) and obs.robot.omega == pytest.approx(0.5)
    link.step(1)  # the tick at exactly 0.5 s still honours it
    assert link.observe().robot.v == pytest.approx(1.0)
    link.step(1)  # past 0.5 s without a command: target zero, braking at 2 m/s²
    assert link.observe().robot.v == pytest.approx(1.0 - 2.0 * 0.02)
    link.step(50)
    obs = link.observe()
    assert obs.robot.v == 0.0 and obs.robot.omega == 0.0
    x = obs.robot.x
    link.step(20)
    assert link.observe().robot.x == x


def test_stop_zeroes_now_and_estop_latches(link):
    link.command(1.0, 0.0)
    link.step(30)
    link.stop()
    link.step(30)
    assert link.observe().robot.v == 0.0
    link.estop("test")
    h = link.health()
    assert h.estop and not h.ok and "test" in " ".join(h.reasons)
    link.command(1.0, 0.0)
    link.step(20)
    assert link.observe().robot.v == 0.0  # latched
    assert link.clear_estop()
    assert link.health().ok
    link.command(1.0, 0.0)
    link.step(20)
    assert link.observe().robot.v > 0.5


def test_non_finite_command_is_a_zero_command(link):
    link.command(1.0, 0.0)
    link.step(25)
    link.command(math.nan, math.inf)
    link.step(50)
    assert link.observe().robot.v == 0.0 and link.observe().robot.omega == 0.0


def test_pedestrians_stand_until_activated(link):
    start = link.observe().ped_pos.copy()
    link.step(100)
    obs = link.observe()
    np.testing.assert_array_equal(obs.ped_pos, start)
    assert np.all(obs.ped_vel == 0)
    link.set_pedestrians_active(True)
    link.step(100)  # 2 s of walking toward the robot at ~1.1-1.5 m/s
    moved = start[0, 0] - link.observe().ped_pos[0, 0]
    assert 1.5 < moved < 3.5
    assert link.observe().ped_vel[0, 0] < -0.9


def test_reset_starts_a_new_trial_without_rewinding_the_clock(link):
    link.set_pedestrians_active(True)
    link.command(1.0, 0.0)
    link.step(100)
    t = link.observe().t
    link.reset("crowd", seed=3, traits=PedestrianTraits(desired_speed=1.2))
    obs = link.observe()
    assert obs.t == pytest.approx(t)
    assert obs.robot.v == 0.0 and len(obs.ped_pos) == 6
    link.step(50)
    assert np.all(link.observe().ped_vel == 0)  # inactive again after reset
    assert link.observe().robot.v == 0.0  # the old command does not survive a reset


def test_crossing_start_time_counts_from_activation():
    lk = SimLink("crossing", seed=0, autostart=False)
    delay = lk.scenario.ped_start_time[0]
    lk.step(500)  # 10 s idle before the trial
    start = lk.observe().ped_pos.copy()
    lk.set_pedestrians_active(True)
    lk.step(int((delay - 0.5) / 0.02))
    np.testing.assert_array_equal(lk.observe().ped_pos, start)
    lk.step(100)
    assert lk.observe().ped_pos[0, 1] > start[0, 1] + 0.3
    lk.close()


def test_runs_on_its_own_thread_and_time_scale_speeds_it_up():
    with SimLink("facing", seed=0, time_scale=10.0) as lk:
        assert any(t.name == "SimLink" for t in threading.enumerate())
        t0_wall, t0_sim = time.monotonic(), lk.now()
        time.sleep(0.5)
        elapsed_wall, elapsed_sim = time.monotonic() - t0_wall, lk.now() - t0_sim
        # Paced, never ahead of 10x real time; and clearly faster than real time.
        assert elapsed_sim <= 10.0 * elapsed_wall + 2 * lk.dt
        assert elapsed_sim > 1.5 * elapsed_wall
        # observe() stamps are the simulated clock: they advance with it.
        a = lk.observe().t
        time.sleep(0.1)
        assert lk.observe().t > a
    assert not lk.health().ok and not lk.health().link_up
    n = lk.ticks
    time.sleep(0.05)
    assert lk.ticks == n  # the thread has stopped


def test_a_slow_driver_slows_the_world_one_step_per_command_then_it_runs_on_alone():
    # 50x real time is a 0.4 ms period; the driver commands every 5 ms wall, far slower.
    with SimLink("facing", seed=0, time_scale=50.0) as lk:
        lk.command(0.5, 0.0)
        time.sleep(0.05)
        n0, commands = lk.ticks, 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            lk.command(0.5, 0.0)
            commands += 1
            time.sleep(0.005)
        stepped = lk.ticks - n0
        # Driven: at most one step per command (not the ~1250 the wall clock would allow),
        # and not fewer than the driver asked for.
        assert commands - 3 <= stepped <= commands + 1, (stepped, commands)
        # The driver went quiet: after LOCK_GRACE the world runs on at its own pace.
        n1 = lk.ticks
        time.sleep(LOCK_GRACE + 0.3)
        assert lk.ticks - n1 > 0.3 * 0.3 / (lk.dt / 50.0)


def test_the_control_loop_ticks_once_per_step_at_a_high_time_scale():
    from app.control.loop import ControlLoop

    with SimLink("facing", seed=0, time_scale=20.0) as lk:
        loop = ControlLoop(lk, time_scale=20.0)
        loop.start()
        try:
            time.sleep(0.3)
            t0, n0 = loop.stats.snapshot()["ticks"], lk.ticks
            time.sleep(1.0)
            ticks, steps = loop.stats.snapshot()["ticks"] - t0, lk.ticks - n0
        finally:
            loop.stop()
    assert steps > 100
    assert abs(ticks - steps) <= 2, (ticks, steps)  # lockstep: no step unseen, no tick without one


def test_threaded_teleop_moves_the_robot():
    with SimLink("facing", seed=0, time_scale=5.0) as lk:
        x0 = lk.observe().robot.x
        for _ in range(20):  # keep re-sending within the timeout
            lk.command(0.8, 0.0)
            time.sleep(0.02)
        assert lk.observe().robot.x > x0 + 0.1
        lk.stop()
        # No driver any more: after LOCK_GRACE the world runs on, and in 0.3 s more (≥ 1.5 s
        # simulated) has braked from ≤ 0.8 m/s at 2 m/s².
        time.sleep(LOCK_GRACE + 0.3)
        assert lk.observe().robot.v == 0.0


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="time_scale"):
        SimLink(time_scale=0.0, autostart=False)
    with pytest.raises(ValueError, match="nowhere"):
        SimLink("nowhere", autostart=False)
    with SimLink(autostart=False) as lk, pytest.raises(ValueError, match="scenario"):
        lk.reset(42)
