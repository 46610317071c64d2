"""The Navigator protocol (nav_core.navigators): the paper's four behind it, a loader with
one-line errors, the input rule for any navigator, and the worked velocity-obstacle example."""

import math

import numpy as np
import pytest

from nav_core import RobotState, Variant, navigate, params_for
from nav_core.examples.velocity_obstacle import VelocityObstacle
from nav_core.navigators import (
    BatchNavigator,
    Navigator,
    SocialForce,
    load_navigator,
    navigator_for,
    step_batch,
    step_navigator,
)
from nav_core.sim import run_trial, run_trials

WALLS = np.array([[[-50.0, -1.6], [50.0, -1.6]], [[-50.0, 1.6], [50.0, 1.6]]])
SPEC = "nav_core.examples.velocity_obstacle:VelocityObstacle"


class Straight:
    """The smallest navigator: 1 m/s straight ahead, no breakdown."""

    def step(self, state, ped_pos, ped_vel, walls, goal, dt):
        from nav_core.navigators import command_output

        self.seen = len(ped_pos)
        return command_output(state, ped_pos, ped_vel, len(walls), 1.0, 0.0)


def test_the_paper_variants_behind_the_protocol_are_navigate_itself():
    state = RobotState(0.0, 0.1, 0.0, 1.0, 0.0)
    ped, vel = np.array([[6.0, 0.2]]), np.array([[-1.3, 0.0]])
    for variant in Variant:
        nav = navigator_for(variant.value)
        assert isinstance(nav, SocialForce) and isinstance(nav, BatchNavigator)
        direct = navigate(state, ped, vel, WALLS, [30, 0], params_for(variant), variant)
        via = step_navigator(nav, state, ped, vel, WALLS, [30, 0])
        assert (via.v_cmd, via.omega_cmd) == (direct.v_cmd, direct.omega_cmd)


def test_load_navigator_instantiates_a_class_and_checks_the_protocol():
    nav = load_navigator(SPEC)
    assert isinstance(nav, VelocityObstacle) and isinstance(nav, Navigator)


@pytest.mark.parametrize("spec,message", [
    ("velocity_obstacle", "expected 'package.module:Name'"),
    ("nav_core.no_such_module:X", "cannot import 'nav_core.no_such_module' (ModuleNotFoundError"),
    ("nav_core.examples.velocity_obstacle:Nope", "has no 'Nope'"),
    ("nav_core.params:Params", "is not a Navigator"),
    ("math:pi", "is not a Navigator"),
])
def test_a_bad_navigator_spec_is_one_line_saying_what_is_wrong(spec, message):
    with pytest.raises(ValueError) as err:
        load_navigator(spec)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith("navigator: ")


def test_any_navigator_gets_the_input_rule_masked_rows_out_non_finite_refused():
    nav = Straight()
    state = RobotState(0.0, 0.0, 0.0, 1.0, 0.0)
    ped = np.array([[5.0, 0.0], [math.nan, math.nan]])
    vel = np.array([[-1.0, 0.0], [0.0, 0.0]])
    out = step_navigator(nav, state, ped, vel, WALLS, [30, 0], ped_seen=np.array([True, False]))
    assert nav.seen == 1 and out.pttc.shape == (2,) and out.pttc[1] == math.inf
    assert math.isclose(out.pttc[0], 25.0 / (5.0 * 2.0))  # |d|²/(d·v_rel), d = (-5, 0), v_rel = (-2, 0)
    with pytest.raises(ValueError, match=r"^ped_pos\[1\]: not finite"):
        step_navigator(nav, state, ped, vel, WALLS, [30, 0])


def test_a_navigator_without_step_batch_is_stepped_robot_by_robot_in_a_batch():
    nav = Straight()
    out = step_batch(nav, np.zeros(3), np.zeros(3), np.zeros(3), np.ones(3), np.zeros(3),
                     np.zeros((3, 1, 2)) + [5.0, 0.0], np.zeros((3, 1, 2)), WALLS, np.tile([30.0, 0.0], (3, 1)))
    np.testing.assert_array_equal(out.v_cmd, [1.0, 1.0, 1.0])
    assert out.f_soc.shape == (3, 1, 2) and out.pttc.shape == (3, 1)


def test_the_velocity_obstacle_batch_equals_its_single_step():
    vo = VelocityObstacle()
    rng = np.random.default_rng(3)
    b, n = 4, 3
    x, y = rng.uniform(0, 5, b), rng.uniform(-1, 1, b)
    theta, v, omega = rng.uniform(-0.3, 0.3, b), rng.uniform(0, 1.5, b), np.zeros(b)
    pos, vel = rng.uniform(3, 12, (b, n, 2)) * [1, 0.2], rng.normal(0, 1, (b, n, 2))
    goal = np.tile([30.0, 0.0], (b, 1))
    batch = vo.step_batch(x, y, theta, v, omega, pos, vel, WALLS, goal, 0.02)
    for i in range(b):
        one = vo.step(RobotState(x[i], y[i], theta[i], v[i], omega[i]), pos[i], vel[i], WALLS, goal[i], 0.02)
        assert math.isclose(one.v_cmd, batch.v_cmd[i]) and math.isclose(one.omega_cmd, batch.omega_cmd[i])


def test_the_velocity_obstacle_yields_to_a_pedestrian_on_a_collision_course():
    vo = VelocityObstacle()
    state = RobotState(0.0, 0.0, 0.0, 1.5, 0.0)
    free = vo.step(state, np.zeros((0, 2)), np.zeros((0, 2)), WALLS, np.array([30.0, 0.0]), 0.02)
    # Head-on at 3 m, closing at 2.8 m/s: straight on would hit within the horizon.
    blocked = vo.step(state, np.array([[3.0, 0.0]]), np.array([[-1.3, 0.0]]), WALLS, np.array([30.0, 0.0]), 0.02)
    assert free.omega_cmd == 0.0 and free.v_cmd == 1.5  # nothing in the way: straight on at v_max
    assert abs(blocked.omega_cmd) > 0.5 or blocked.v_cmd < 1.5
    vx, vy = blocked.v_des
    assert abs(math.atan2(vy, vx)) > math.radians(10) or math.hypot(vx, vy) < 0.5


def test_the_velocity_obstacle_passes_the_paper_trial_and_batches_like_single_runs():
    single = run_trial("facing", SPEC, seed=2)
    assert single.variant == "VO" and single.reached_goal and not single.collided
    assert single.metrics.D_min > 0.6  # the 0.6 m of the two bodies, with room to spare
    batch = run_trials([("facing", None, 2), ("facing", None, 5)], VelocityObstacle())
    np.testing.assert_allclose(batch[0].robot_xy, single.robot_xy, rtol=0, atol=1e-12)
