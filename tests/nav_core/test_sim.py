"""The simulator: determinism, bookkeeping against independent computations, safety."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nav_core import Params, Variant, navigate
from nav_core.pedestrian import DEFAULT_MODEL, PedestrianTraits
from nav_core.scenarios import make_scenario
from nav_core.sim import TrialResult, centre_distances, make_world, observe, run_trial, world_step

QUIET = dataclasses.replace(DEFAULT_MODEL, noise=0.0)


@pytest.fixture(scope="module")
def facing_trials():
    """Every variant on three facing scenarios (participants drawn from the seed)."""
    return {(v, seed): run_trial(make_scenario("facing", seed), v, seed=seed)
            for v in Variant for seed in (0, 1, 2)}


def test_run_trial_is_deterministic_per_seed():
    sc = make_scenario("facing", 4)
    a = run_trial(sc, "PTSFM", seed=4)
    b = run_trial(sc, "PTSFM", seed=4)
    c = run_trial(sc, "PTSFM", seed=5)
    for f in dataclasses.fields(TrialResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
    np.testing.assert_equal(a.metrics.as_dict(), b.metrics.as_dict())
    assert not np.array_equal(a.ped_pos[:len(c)], c.ped_pos[:len(a)])
    # A scenario given by name is built from the seed as well.
    d, e = run_trial("facing", "SFM", seed=9), run_trial("facing", "SFM", seed=9)
    np.testing.assert_array_equal(d.robot_x, e.robot_x)


def test_no_collision_in_facing_for_any_variant(facing_trials):
    for (variant, seed), r in facing_trials.items():
        assert not r.collided, (variant, seed, r.min_distance)
        assert r.min_distance > 0.6
        assert r.reached_goal, (variant, seed)
        assert r.metrics.passed


def test_trial_ends_in_the_goal_zone_after_passing(facing_trials):
    r = facing_trials[Variant.TSFM, 0]
    sc = make_scenario("facing", 0)
    end = np.array([r.robot_x[-1], r.robot_y[-1]])
    assert np.hypot(*(end - sc.robot_goal)) <= sc.goal_radius
    # One tick earlier it was not yet there (the trial stops at the first such tick).
    before = np.array([r.robot_x[-2], r.robot_y[-2]])
    assert np.hypot(*(before - sc.robot_goal)) > sc.goal_radius
    assert r.ped_pos[-1, 0, 0] < r.robot_x[-1]


def test_time_series_shapes_and_force_breakdown(facing_trials):
    r = facing_trials[Variant.PTSFM, 1]
    T, N = len(r), 1
    assert r.t.shape == (T,) and r.ped_pos.shape == (T, N, 2) and r.pttc.shape == (T, N)
    np.testing.assert_array_equal(r.walls, make_scenario("facing", 1).walls)
    np.testing.assert_array_equal(r.goal, make_scenario("facing", 1).robot_goal)
    np.testing.assert_allclose(np.diff(r.t), 0.02)
    np.testing.assert_allclose(r.f_soc, r.f_soc_ped.sum(axis=1), atol=1e-9)
    np.testing.assert_allclose(r.force, r.f_des + r.f_soc + r.f_bnd, rtol=1e-9, atol=1e-9)
    # PTTC recomputed from the recorded states, eq. (5): |d|²/(d·v_rel), +inf if receding.
    d = r.robot_xy[:, None, :] - r.ped_pos
    v_robot = r.robot_v[:, None] * np.column_stack([np.cos(r.robot_theta),
                                                     np.sin(r.robot_theta)])
    v_rel = r.ped_vel - v_robot[:, None, :]
    dv = (d * v_rel).sum(-1)
    expected = np.where(dv > 0, (d * d).sum(-1) / np.where(dv > 0, dv, 1), np.inf)
    np.testing.assert_allclose(r.pttc, expected, rtol=1e-9)
    assert r.metrics.T_p == pytest.approx(np.min(expected[np.isfinite(expected)]), rel=1e-6)


def test_robot_realises_the_command_along_exact_arcs(facing_trials):
    r = facing_trials[Variant.SFM, 2]
    # The base takes the command: next velocity = this tick's command.
    np.testing.assert_array_equal(r.robot_v[1:], r.v_cmd[:-1])
    np.testing.assert_array_equal(r.robot_omega[1:], r.omega_cmd[:-1])
    # Unicycle arc of radius v/ω, computed independently.
    v, w, th, dt = r.v_cmd[:-1], r.omega_cmd[:-1], r.robot_theta[:-1], r.dt
    turning = np.abs(w * dt) > 1e-9
    safe_w = np.where(turning, w, 1.0)
    dx = np.where(turning, v / safe_w * (np.sin(th + w * dt) - np.sin(th)),
                  v * dt * np.cos(th + 0.5 * w * dt))
    dy = np.where(turning, -v / safe_w * (np.cos(th + w * dt) - np.cos(th)),
                  v * dt * np.sin(th + 0.5 * w * dt))
    np.testing.assert_allclose(np.diff(r.robot_x), dx, atol=1e-12)
    np.testing.assert_allclose(np.diff(r.robot_y), dy, atol=1e-12)


def test_saturation_holds_over_whole_trials(facing_trials):
    p = Params()
    for r in facing_trials.values():
        assert np.all(r.v_cmd >= p.v_min - 1e-12) and np.all(r.v_cmd <= p.v_limit + 1e-12)
        assert np.all(np.abs(r.omega_cmd) <= p.omega_limit + 1e-12)
        assert np.all(np.abs(np.diff(r.robot_v)) <= p.accel_limit * r.dt + 1e-9)
        assert np.all(np.abs(np.diff(r.robot_omega)) <= p.alpha_limit * r.dt + 1e-9)


def test_metrics_agree_with_the_samples(facing_trials):
    for r in facing_trials.values():
        m = r.metrics
        # D_min interpolates between samples, so it can only be at or below the sampled min.
        assert m.D_min <= r.min_distance + 1e-12
        assert m.D_min > r.min_distance - 0.05
        assert m.duration == pytest.approx(r.t[-1])
        assert m.min_wall_clearance > 0.35


def test_world_step_reproduces_run_trial():
    sc = make_scenario("facing", 3)
    traits = PedestrianTraits(desired_speed=1.25, side=1)
    params = Params()
    r = run_trial(sc, "TSFM", params, traits=traits, seed=3, model=QUIET)
    world = make_world(sc, traits, model=QUIET)
    xs = []
    for _ in range(len(r)):
        robot, pos, vel = observe(world)
        xs.append((robot.x, robot.y, pos[0, 0], pos[0, 1]))
        out = navigate(robot, pos, vel, world.walls, world.goal, params, Variant.TSFM, 0.02)
        world = world_step(world, out.v_cmd, out.omega_cmd, 0.02)
    xs = np.array(xs)
    np.testing.assert_allclose(xs[:, 0], r.robot_x, atol=1e-12)
    np.testing.assert_allclose(xs[:, 1], r.robot_y, atol=1e-12)
    np.testing.assert_allclose(xs[:, 2:], r.ped_pos[:, 0], atol=1e-12)


def test_world_with_inactive_pedestrians_moves_only_the_robot():
    world = make_world(make_scenario("facing", 0), PedestrianTraits(), peds_active=False)
    start = world.ped_pos.copy()
    for _ in range(50):
        world = world_step(world, 1.0, 0.5, 0.02, np.random.default_rng(0))
    np.testing.assert_array_equal(world.ped_pos, start)
    assert np.all(world.ped_vel == 0)
    # Constant (v, ω) from rest pose (0, y0, 0) traces a circle of radius v/ω = 2 m.
    t = 1.0
    y0 = make_scenario("facing", 0).robot_start[1]
    assert world.robot.x == pytest.approx(2 * math.sin(0.5 * t), abs=1e-9)
    assert world.robot.y == pytest.approx(y0 + 2 * (1 - math.cos(0.5 * t)), abs=1e-9)
    assert world.t == pytest.approx(1.0)
    np.testing.assert_allclose(centre_distances(world),
                               np.hypot(*(start[0] - [world.robot.x, world.robot.y])))


def test_crossing_pedestrian_waits_for_its_start_time():
    sc = make_scenario("crossing", 2)
    r = run_trial(sc, "PTSFM", seed=2)
    k0 = int(sc.ped_start_time[0] / r.dt)
    np.testing.assert_array_equal(r.ped_pos[:k0, 0], np.broadcast_to(sc.ped_start[0], (k0, 2)))
    assert r.ped_pos[k0 + 50, 0, 1] > sc.ped_start[0, 1] + 0.5
    assert not r.collided and r.reached_goal


def test_timeout_stops_the_trial():
    sc = dataclasses.replace(make_scenario("facing", 0), duration=1.0)
    r = run_trial(sc, "SFM", seed=0)
    assert len(r) == 51 and not r.reached_goal


def test_collision_is_flagged():
    # A pedestrian standing (start time beyond the trial) 0.4 m ahead of the robot.
    base = make_scenario("facing", 0)
    sc = dataclasses.replace(base, ped_start=[[0.4, base.robot_start[1]]],
                             ped_goal=[[0.4, base.robot_start[1]]], ped_start_time=[1e3],
                             duration=0.5)
    r = run_trial(sc, "SFM", seed=0)
    assert r.collided and r.collision_time == 0.0
    ok = run_trial(make_scenario("facing", 0), "SFM", seed=0)
    assert not ok.collided and math.isnan(ok.collision_time)


@pytest.mark.parametrize("name", ["overtaking", "crossing", "crowd"])
def test_other_scenarios_run_to_the_goal(name):
    r = run_trial(name, "PTSFM", seed=1)
    assert r.reached_goal
    assert r.ped_pos.shape[1] == make_scenario(name, 0).n_peds
    assert np.all(np.isfinite(r.ped_pos)) and np.all(np.isfinite(r.robot_x))


def test_traits_given_or_drawn():
    sc = make_scenario("facing", 0)
    slow = run_trial(sc, "SFM", traits=PedestrianTraits(desired_speed=0.8), seed=0, metrics=False)
    fast = run_trial(sc, "SFM", traits=PedestrianTraits(desired_speed=1.5), seed=0, metrics=False)
    # Before the encounter the pedestrian walks at its desired speed.
    k = int(3.0 / 0.02)
    assert abs(slow.ped_vel[k, 0, 0]) == pytest.approx(0.8, abs=0.05)
    assert abs(fast.ped_vel[k, 0, 0]) == pytest.approx(1.5, abs=0.05)
    assert slow.metrics is None


def test_bad_arguments_raise_naming_them():
    sc = make_scenario("facing", 0)
    with pytest.raises(ValueError, match="XYZ"):
        run_trial(sc, "XYZ")
    with pytest.raises(ValueError, match="dt"):
        run_trial(sc, "SFM", dt=0.0)
    with pytest.raises(ValueError, match="seed"):
        run_trial(sc, "SFM", seed=-1)
    with pytest.raises(ValueError, match="params"):
        run_trial(sc, "SFM", params={"alpha": 1.0})
    with pytest.raises(ValueError, match="nowhere"):
        run_trial("nowhere", "SFM")
    with pytest.raises(ValueError, match="traits"):
        run_trial(sc, "SFM", traits=[PedestrianTraits()] * 3)
    with pytest.raises(ValueError, match="scenario"):
        make_world("facing")
    with pytest.raises(ValueError, match="dt"):
        world_step(make_world(sc), 0.0, 0.0, -0.02)


def test_lockstep_batch_equals_single_trials():
    from nav_core.sim import TrialSpec, run_trials

    specs = [TrialSpec("facing", None, seed) for seed in (1, 2, 3)]
    batch = run_trials(specs, "PTSFM")
    for spec, result in zip(specs, batch):
        alone = run_trial("facing", "PTSFM", seed=spec.seed)
        assert len(result) == len(alone)
        np.testing.assert_array_equal(result.robot_x, alone.robot_x)
        np.testing.assert_array_equal(result.ped_pos, alone.ped_pos)
        assert result.metrics.as_dict() == alone.metrics.as_dict()
    with pytest.raises(ValueError, match="specs"):
        run_trials([TrialSpec("facing"), TrialSpec("crowd")], "SFM")
