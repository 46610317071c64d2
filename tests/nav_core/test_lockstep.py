"""The lockstep batch as arrays: the same numbers, bit for bit, as trial by trial.

The references are independent of the batched code: ``math.hypot`` and ``step_pose`` on
Python floats, the one-crowd pedestrian step (nav_core.ped_one for N = 1), and the
trial-by-trial loop nav_core.sim_sensed still runs for the sensing models.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nav_core.dynamics import step_pose, step_poses, wrap_angle, wrap_angles
from nav_core.lockstep import run_lockstep
from nav_core.navigators import navigator_for
from nav_core.ped_law import _vector_norm, py_hypot
from nav_core.ped_traits import TraitArrays, draw_traits, stack_traits
from nav_core.pedestrian import DEFAULT_MODEL, step_arrays, step_lockstep
from nav_core.scenarios import Scenario, hall, make_scenario
from nav_core.sensing import EXACT
from nav_core.sim import TrialSpec, run_trials, setup_trial
from nav_core.sim_sensed import run_sensed

FIELDS = ("desired_speed", "relaxation_time", "reaction_range", "reaction_time", "clearance", "side")


def test_py_hypot_is_math_hypot_bit_for_bit_in_both_forms():
    rng = np.random.default_rng(7)
    x = rng.normal(size=4000) * rng.choice([1e-6, 1.0, 30.0, 1e5], 4000)
    y = rng.normal(size=4000) * rng.choice([1e-3, 1.0, 10.0], 4000)
    x[:6] = [0.0, 0.0, math.inf, math.nan, 5e-324, -3.0]
    y[:6] = [0.0, -2.0, 1.0, 1.0, 5e-324, 4.0]
    expected = [math.hypot(a, b) for a, b in zip(x, y)]
    for got in (py_hypot(x, y), py_hypot(x[:300], y[:300]), _vector_norm(x, y)):
        n = len(got)
        np.testing.assert_array_equal(got, expected[:n])
    assert np.sum(np.hypot(x, y) != expected) > 0  # the C library's hypot really differs


def test_batched_robot_poses_follow_the_same_arcs_as_one_robot():
    rng = np.random.default_rng(3)
    n = 3000
    x, y, theta = rng.normal(size=(3, n)) * 5
    v = rng.uniform(0.0, 1.5, n)
    omega = rng.normal(size=n) * rng.choice([0.0, 1e-12, 1e-6, 1.0], n)
    got = step_poses(x, y, theta, v, omega, 0.02)
    want = np.array([step_pose(*row, 0.02) for row in zip(x, y, theta, v, omega)])
    for axis in range(3):
        np.testing.assert_array_equal(got[axis], want[:, axis])
    angles = np.concatenate([rng.uniform(-30, 30, 2000), [math.pi, -math.pi, 3 * math.pi, -0.0]])
    np.testing.assert_array_equal(wrap_angles(angles), [wrap_angle(a) for a in angles])


@pytest.mark.parametrize("n, n_walls", [(1, 0), (1, 2), (1, 4), (2, 2), (5, 3), (6, 9)])
@pytest.mark.parametrize("anticipation", [True, False])
@pytest.mark.parametrize("compiled", [False, True], ids=["arrays", "compiled"])
def test_batch_of_crowds_steps_each_as_it_steps_alone(n, n_walls, anticipation, compiled):
    # compiled: nav_core.ped_kernel where it applies (up to 8 walls), else the array version.
    model = dataclasses.replace(DEFAULT_MODEL, anticipation=anticipation)
    for seed in range(12):
        rng = np.random.default_rng([seed, n, n_walls])
        L = 5
        scale = rng.choice([0.5, 3.0, 15.0])
        pos = rng.uniform(-scale, scale, (L, n, 2))
        vel = rng.uniform(-1.5, 1.5, (L, n, 2)) * rng.choice([0.0, 1.0])
        goals = pos + rng.uniform(-10, 10, (L, n, 2)) * rng.choice([0.01, 1.0])
        walls = rng.uniform(-scale, scale, (L, n_walls, 2, 2))
        traits = [stack_traits(draw_traits(rng, n), n) for _ in range(L)]
        robot, robot_vel = rng.uniform(-scale, scale, (L, 2)), rng.uniform(-2, 2, (L, 2))
        waiting = rng.random((L, n)) < 0.2
        noise = np.stack([np.random.default_rng([seed, b]).normal(0.0, model.noise, (2, n))
                          for b in range(L)])
        stacked = TraitArrays(*(np.stack([getattr(t, f) for t in traits]) for f in FIELDS))
        got_pos, got_vel = step_lockstep(pos, vel, goals, stacked, robot, robot_vel, walls, 0.02,
                                         noise, model, waiting, compiled)
        for b in range(L):
            p, v = step_arrays(pos[b], vel[b], goals[b], traits[b], tuple(robot[b]),
                               tuple(robot_vel[b]), walls[b], 0.02,
                               np.random.default_rng([seed, b]), model)
            p = np.where(waiting[b][:, None], pos[b], p)
            v = np.where(waiting[b][:, None], 0.0, v)
            np.testing.assert_array_equal(got_pos[b], p)
            np.testing.assert_array_equal(got_vel[b], v)


def _short(scenario: Scenario, duration: float) -> Scenario:
    return dataclasses.replace(scenario, duration=duration)


def test_lockstep_batch_equals_the_trial_by_trial_loop_bit_for_bit():
    # Trials of different lengths in one batch: two time out at different ticks, one waits
    # for its start time (crossing), one reaches its goal with the pedestrian behind it.
    near_goal = Scenario("near", hall(-5.0, 10.0, 3.2), (0.0, 0.0, 0.0), (2.5, 0.0),
                         [[-2.0, 0.5]], [[-4.0, 0.5]], duration=6.0)
    specs = [TrialSpec(_short(make_scenario("facing", np.random.default_rng(1)), 2.0), None, 1),
             TrialSpec(_short(make_scenario("crossing", np.random.default_rng(2)), 3.1), None, 2),
             TrialSpec(near_goal, None, 3),
             TrialSpec(_short(make_scenario("overtaking", np.random.default_rng(4)), 1.5), None, 4)]
    for variant in ("SFM", "PTSFM"):
        navigator = navigator_for(variant, None)
        setups = [setup_trial(s, 0.02) for s in specs]
        batched = run_lockstep(setups, navigator, navigator.params, navigator.variant, 0.02,
                               DEFAULT_MODEL)
        setups = [setup_trial(s, 0.02) for s in specs]
        looped = [t.result(navigator.params, navigator.variant, 0.02, DEFAULT_MODEL)
                  for t in run_sensed(setups, navigator, 0.02, DEFAULT_MODEL, EXACT, None)]
        assert [len(r) for r in batched] == [len(r) for r in looped]
        assert len({len(r) for r in batched}) == 4
        assert batched[2].reached_goal and not batched[0].reached_goal
        for got, want in zip(batched, looped):
            for f in dataclasses.fields(got):
                a, b = getattr(got, f.name), getattr(want, f.name)
                if isinstance(a, np.ndarray):
                    np.testing.assert_array_equal(a, b, err_msg=f.name)
                elif f.name not in ("params", "metrics", "sim"):
                    assert a == b or (a != a and b != b), f.name


def test_a_crowd_batch_equals_its_trials_run_alone():
    specs = [TrialSpec(_short(make_scenario("crowd", np.random.default_rng(s), 5), 2.0), None, s)
             for s in range(3)]
    batch = run_trials(specs, "PSFM", metrics=False)
    for spec, result in zip(specs, batch):
        (alone,) = run_trials([spec], "PSFM", metrics=False)
        np.testing.assert_array_equal(result.ped_pos, alone.ped_pos)
        np.testing.assert_array_equal(result.robot_x, alone.robot_x)


def test_importing_nav_core_and_the_cli_does_not_import_numba():
    import subprocess
    import sys

    code = "import sys, nav_core, nav_core.sim, app.cli; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_lanes_of_several_navigators_in_one_batch_give_what_each_gives_alone():
    # Lanes of different sizes and lengths: the navigators see their own rows only, and a
    # lane whose trials all finished early drops out while the others run on.
    from nav_core.sim import run_trial_groups

    scen = [_short(make_scenario(name, np.random.default_rng(s)), d)
            for s, (name, d) in enumerate([("facing", 2.0), ("overtaking", 1.2), ("facing", 0.6),
                                           ("crossing", 2.4), ("facing", 1.0)])]
    groups = [([TrialSpec(scen[0], None, 1), TrialSpec(scen[1], None, 2)], "SFM", None),
              ([TrialSpec(scen[2], None, 3)], "PTSFM", None),
              ([TrialSpec(scen[3], None, 4), TrialSpec(scen[4], None, 5)], "TSFM", None)]
    together = run_trial_groups(groups, metrics=False)
    for (specs, variant, params), results in zip(groups, together):
        alone = run_trials(specs, variant, params, metrics=False)
        assert [r.variant for r in results] == [r.variant for r in alone]
        for got, want in zip(results, alone):
            for f in ("robot_x", "robot_y", "robot_theta", "v_cmd", "omega_cmd", "s", "f_soc_ped",
                      "f_bnd", "pttc", "ped_pos", "ped_vel", "v_des", "force"):
                np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
            assert got.reached_goal == want.reached_goal and len(got) == len(want)


def test_the_compiled_robot_step_follows_the_same_arcs_bit_for_bit():
    from nav_core import robot_kernel

    rng = np.random.default_rng(9)
    n = 3000
    robot = np.column_stack([rng.normal(size=(n, 2)) * 5, rng.uniform(-30, 30, n),
                             rng.uniform(0.0, 1.5, n), rng.normal(size=n)])
    robot[:4, 2] = [math.pi, -math.pi, 3 * math.pi, -0.0]
    v_cmd = rng.uniform(0.0, 1.5, n)
    omega_cmd = rng.normal(size=n) * rng.choice([0.0, 1e-12, 1e-6, 1.0], n)
    moved, vel = robot_kernel.advance(robot, v_cmd, omega_cmd, 0.02)
    x, y, theta, v, _ = robot.T
    want = step_poses(x, y, theta, v_cmd, omega_cmd, 0.02)
    for axis in range(3):
        np.testing.assert_array_equal(moved[:, axis], want[axis])
    np.testing.assert_array_equal(moved[:, 3:], np.column_stack([v_cmd, omega_cmd]))
    np.testing.assert_array_equal(vel, np.column_stack([x, y, v * np.cos(theta), v * np.sin(theta)]))


def test_a_batch_gives_the_same_numbers_compiled_and_on_numpy(monkeypatch):
    # Every kernel at once (pedestrians, social forces, robots, rho_max's screen): a mixed
    # batch with metrics, then the same under PEDSAFE_NO_JIT=1.
    from nav_core.sim import run_trial_groups

    scen = [_short(make_scenario(name, np.random.default_rng(s)), 3.0)
            for s, name in enumerate(["facing", "overtaking", "crossing"])]
    groups = [([TrialSpec(scen[0], None, 1), TrialSpec(scen[1], None, 2)], "PTSFM", None),
              ([TrialSpec(scen[2], None, 3)], "PSFM", None),
              ([TrialSpec(scen[0], None, 4)], "TSFM", None)]
    compiled = run_trial_groups(groups)
    monkeypatch.setenv("PEDSAFE_NO_JIT", "1")
    plain = run_trial_groups(groups)
    for got_lane, want_lane in zip(compiled, plain):
        for got, want in zip(got_lane, want_lane):
            for f in ("robot_x", "robot_y", "robot_theta", "v_cmd", "omega_cmd", "f_soc_ped",
                      "ped_pos", "ped_vel", "pttc", "force"):
                np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
            np.testing.assert_equal(got.metrics.as_dict(), want.metrics.as_dict())  # NaN == NaN
