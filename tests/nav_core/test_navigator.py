"""navigate(): eq. (1), (6)–(8) assembled correctly, and input validation."""

import math

import numpy as np
import pytest

from nav_core import Params, RobotState, Variant, navigate, params_for
from nav_core.dynamics import step_velocity

WALLS = np.array([[[-50.0, -1.6], [50.0, -1.6]], [[-50.0, 1.6], [50.0, 1.6]]])


def test_free_corridor_centre_line():
    p = Params()
    out = navigate(RobotState(0, 0, 0, 1.0, 0), np.zeros((0, 2)), np.zeros((0, 2)), WALLS,
                   [30, 0], p, Variant.SFM)
    wall_mag = 300 * math.exp(-1.6 / 0.5)
    assert math.isclose(out.s, 2 * wall_mag)
    v_des = 2.0 * math.exp(-out.s / 140.0)
    np.testing.assert_allclose(out.v_des, [v_des, 0.0])
    np.testing.assert_allclose(out.f_des, [20 * (v_des - 1.0) / 0.3, 0.0])
    np.testing.assert_allclose(out.force, out.f_des, atol=1e-12)  # walls cancel
    assert out.f_soc.shape == (0, 2) and out.pttc.shape == (0,)


@pytest.mark.parametrize("variant", list(Variant))
def test_assembly_with_one_pedestrian(variant):
    p = params_for(variant)
    state = RobotState(1.0, 0.4, 0.2, 1.5, -0.1)
    ped, ped_v = np.array([[8.0, -0.2]]), np.array([[-1.3, 0.0]])
    out = navigate(state, ped, ped_v, WALLS, [30, 0], p, variant)
    heading = np.array([math.cos(0.2), math.sin(0.2)])
    normal = np.array([-heading[1], heading[0]])
    assert math.isclose(out.s, np.linalg.norm(out.f_soc[0]) + np.linalg.norm(out.f_bnd, axis=1).sum())
    e_des = (np.array([30, 0]) - [1.0, 0.4]) / np.linalg.norm(np.array([30, 0]) - [1.0, 0.4])
    np.testing.assert_allclose(out.v_des, 2.0 * math.exp(-out.s / 140) * e_des)
    np.testing.assert_allclose(out.force, out.f_des + out.f_soc.sum(0) + out.f_bnd.sum(0))
    assert math.isclose(out.f_m, out.force @ heading) and math.isclose(out.f_n, out.force @ normal)
    d = np.array([1.0, 0.4]) - ped[0]
    v_rel = ped_v[0] - 1.5 * heading
    assert math.isclose(out.pttc[0], d @ d / (d @ v_rel))
    assert (out.v_cmd, out.omega_cmd) == step_velocity(1.5, -0.1, out.f_m, out.f_n, p, 0.02)


def test_pttc_variants_brake_earlier_than_distance_variants():
    # A pedestrian 6 m ahead closing at 3 m/s (t_c = 2 s < T_cr): TSFM's force is
    # large while SFM's is moderate, so TSFM's desired speed is lower.
    state = RobotState(0, 0, 0, 2.0, 0)
    ped, ped_v = np.array([[6.0, 0.3]]), np.array([[-1.0, 0.0]])
    sfm = navigate(state, ped, ped_v, WALLS, [30, 0], params_for(Variant.SFM), Variant.SFM)
    tsfm = navigate(state, ped, ped_v, WALLS, [30, 0], params_for(Variant.TSFM), Variant.TSFM)
    assert np.linalg.norm(tsfm.v_des) < np.linalg.norm(sfm.v_des)


@pytest.mark.parametrize("kwargs,field", [
    (dict(ped_pos=np.zeros((2, 3))), "ped_pos"),
    (dict(ped_vel=np.zeros((3, 2))), "ped_vel"),
    (dict(walls=np.zeros((2, 3))), "walls"),
    (dict(goal=[1, 2, 3]), "goal"),
])
def test_bad_shapes_name_the_argument(kwargs, field):
    args = dict(ped_pos=np.zeros((2, 2)) + [5, 0], ped_vel=np.zeros((2, 2)), walls=WALLS, goal=[30, 0])
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        navigate(RobotState(), args["ped_pos"], args["ped_vel"], args["walls"], args["goal"],
                 Params(), Variant.SFM)


NAV_FIELDS = ("force", "f_des", "f_soc", "f_bnd", "v_des", "pttc", "s", "f_m", "f_n", "v_cmd", "omega_cmd")


def _robots_and_pedestrians(seed: int, b: int, n: int, ahead: tuple[float, float]):
    """``b`` robots near the corridor's start and ``n`` pedestrians each, ``ahead`` [m] along
    x and walking towards them; every robot's goal at (30, 0)."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0, 10, b), rng.uniform(-1, 1, b)
    theta, v, omega = rng.uniform(-0.5, 0.5, b), rng.uniform(0, 2, b), rng.uniform(-1, 1, b)
    ped_pos = np.stack([rng.uniform(*ahead, (b, n)), rng.uniform(-1.5, 1.5, (b, n))], axis=-1)
    ped_vel = np.stack([rng.uniform(-1.5, 0, (b, n)), rng.uniform(-0.2, 0.2, (b, n))], axis=-1)
    return x, y, theta, v, omega, ped_pos, ped_vel, np.tile([30.0, 0.0], (b, 1))


@pytest.mark.parametrize("variant", list(Variant))
def test_batch_equals_one_robot_at_a_time(variant):
    from nav_core.navigator import navigate_batch

    b = 6
    x, y, theta, v, omega, ped_pos, ped_vel, goal = _robots_and_pedestrians(7, b, 3, ahead=(5, 20))
    p = params_for(variant)
    batch = navigate_batch(x, y, theta, v, omega, ped_pos, ped_vel, WALLS, goal, p, variant)
    for i in range(b):
        one = navigate(RobotState(x[i], y[i], theta[i], v[i], omega[i]), ped_pos[i], ped_vel[i],
                       WALLS, goal[i], p, variant)
        for field in NAV_FIELDS:
            np.testing.assert_allclose(getattr(batch, field)[i], getattr(one, field),
                                       rtol=1e-12, atol=1e-12, err_msg=field)


def test_lanes_of_their_own_params_and_variant_equal_each_lane_batched_alone_bit_for_bit():
    import dataclasses

    from nav_core.navigator import navigate_batch, navigate_lanes

    b = 9
    x, y, theta, v, omega, ped_pos, ped_vel, goal = _robots_and_pedestrians(11, b, 2, ahead=(3, 12))
    walls = np.broadcast_to(WALLS, (b, *np.shape(WALLS)))
    # Blocks that differ in the law's constants (eq. 4, 6-9) as well as in the social force.
    lanes = [(0, 3, params_for(Variant.SFM), Variant.SFM),
             (3, 4, dataclasses.replace(params_for(Variant.PTSFM), v_max=1.1, mass=25.0,
                                        alpha_b=80.0, accel_limit=0.7), Variant.PTSFM),
             (4, 7, dataclasses.replace(params_for(Variant.TSFM), beta_b=0.3, omega_limit=1.0),
              Variant.TSFM),
             (7, 9, params_for(Variant.PSFM), Variant.PSFM)]
    got = navigate_lanes(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, lanes)
    for lo, hi, params, variant in lanes:
        r = slice(lo, hi)
        want = navigate_batch(x[r], y[r], theta[r], v[r], omega[r], ped_pos[r], ped_vel[r],
                              walls[r], goal[r], params, variant)
        for field in NAV_FIELDS:
            np.testing.assert_array_equal(getattr(got, field)[r], getattr(want, field),
                                          err_msg=f"{variant.value} {field}")


@pytest.mark.parametrize("field", ["x", "y", "theta", "v", "omega"])
def test_a_non_finite_state_is_an_error_naming_the_field(field):
    state = RobotState(**{**dict(x=0.0, y=0.0, theta=0.0, v=1.0, omega=0.0), field: math.inf})
    with pytest.raises(ValueError, match=f"state.{field}"):
        navigate(state, np.zeros((0, 2)), np.zeros((0, 2)), WALLS, [30, 0], Params(), Variant.PSFM)


def test_a_float32_state_gives_float64_results():
    f32 = np.float32
    state = RobotState(f32(1.0), f32(0.4), f32(0.2), f32(1.5), f32(-0.1))
    out = navigate(state, [[8.0, -0.2]], [[-1.3, 0.0]], WALLS, [30, 0], Params(), Variant.SFM)
    assert out.force.dtype == np.float64 and out.v_des.dtype == np.float64 and out.f_des.dtype == np.float64
