"""The simulated pedestrian: passing clearance, walls, other pedestrians, traits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from nav_core.pedestrian import (
    DEFAULT_MODEL,
    P_RIGHT,
    PLAIN_HELBING,
    TRAIT_RANGES,
    PedestrianTraits,
    PedModel,
    _accel,  # noqa: E402  (the vectorized core)
    draw_traits,
    neighbour_pairs,
    pedestrian_accel,
    pedestrian_step,
    stack_traits,
)

HALL = np.array([[[-5.0, -1.6], [35.0, -1.6]], [[-5.0, 1.6], [35.0, 1.6]]])
NO_WALLS = np.zeros((0, 2, 2))
FAR = np.array([1e4, 1e4])
DT = 0.02


def straight_robot_pass(seed: int, model: PedModel, v_robot: float):
    """A robot drives straight down the hall's centre line at ``v_robot`` toward a
    pedestrian 30 m away. Returns (min centre distance, the pedestrian's final y, traits)."""
    rng = np.random.default_rng(seed)
    traits = draw_traits(rng)
    y0 = rng.uniform(-0.3, 0.3)
    pos, vel, goal = np.array([[30.0, y0]]), np.zeros((1, 2)), np.array([[-3.0, y0]])
    robot, robot_vel = np.array([0.0, 0.0]), np.array([v_robot, 0.0])
    d_min, y_at_pass = math.inf, math.nan
    for _ in range(int(40 / DT)):
        pos, vel = pedestrian_step(pos, vel, goal, traits, robot, robot_vel, HALL, DT, rng, model)
        robot = robot + robot_vel * DT
        d = float(np.hypot(*(pos[0] - robot)))
        if d < d_min:
            d_min, y_at_pass = d, float(pos[0, 1])
        if pos[0, 0] < robot[0] - 3.0:
            break
    return d_min, y_at_pass, traits


@pytest.fixture(scope="module")
def passes():
    seeds = range(24)
    out = {}
    for name, model in (("bicycle", DEFAULT_MODEL), ("helbing", PLAIN_HELBING)):
        for v in (1.0, 2.0):
            out[name, v] = [straight_robot_pass(s, model, v) for s in seeds]
    return out


@pytest.mark.parametrize("v_robot", [1.0, 2.0])
def test_pedestrian_passes_a_straight_robot_with_plausible_clearance(passes, v_robot):
    d = np.array([p[0] for p in passes["bicycle", v_robot]])
    assert d.min() > 0.6, d
    # Comfortable, bicycle-like passes: about a metre centre to centre. The 3.2 m hall
    # caps the lateral room at ~1.0 m beside a robot on the centre line.
    assert 0.85 <= np.median(d) <= 1.2, np.median(d)
    assert d.max() <= 1.3


@pytest.mark.parametrize("v_robot", [1.0, 2.0])
def test_plain_helbing_walker_passes_much_closer(passes, v_robot):
    anticipating = np.array([p[0] for p in passes["bicycle", v_robot]])
    plain = np.array([p[0] for p in passes["helbing", v_robot]])
    # docs/model.md ("The simulated pedestrian"): a plain Helbing walker passes at 0.1-0.3 m,
    # closer than 0.6 m in every trial.
    assert plain.max() < 0.6, plain
    assert anticipating.min() > plain.max()
    assert np.median(anticipating) - np.median(plain) > 0.5


def test_side_preference_decides_head_on_passes(passes):
    # Walking toward -x, a pedestrian's right is +y.
    for _d, y, traits in passes["bicycle", 1.0]:
        assert np.sign(y) == -traits.side, (y, traits.side)


def _onset_distance(model: PedModel) -> float:
    pos, vel, goal = np.array([[30.0, 0.05]]), np.array([[-1.3, 0.0]]), np.array([[-3.0, 0.05]])
    robot, robot_vel = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    for _ in range(3000):
        pos, vel = pedestrian_step(pos, vel, goal, PedestrianTraits(), robot, robot_vel, HALL, DT,
                                   None, model)
        robot = robot + robot_vel * DT
        if abs(vel[0, 1]) > 0.05:
            return float(np.hypot(*(pos[0] - robot)))
    return 0.0


def test_reaction_starts_well_before_a_helbing_walker_reacts():
    assert _onset_distance(DEFAULT_MODEL) > 6.0
    assert _onset_distance(PLAIN_HELBING) < 1.5


def test_robot_behind_is_ignored_until_heard():
    # Pedestrian walking +x; a robot 5 m behind closing at 1 m/s is outside the field of
    # view and the hearing range: no lateral reaction. In front (t* = 3.5 s) it reacts.
    traits = PedestrianTraits(side=-1)
    common = dict(pos=[[0.0, 0.0]], vel=[[1.0, 0.0]], goals=[[20.0, 0.0]], traits=traits,
                  walls=NO_WALLS)
    behind = pedestrian_accel(robot_pos=[-5.0, 0.05], robot_vel=[2.0, 0.0], **common)
    ahead = pedestrian_accel(robot_pos=[3.5, 0.05], robot_vel=[0.0, 0.0], **common)
    near_behind = pedestrian_accel(robot_pos=[-1.5, 0.05], robot_vel=[2.0, 0.0], **common)
    assert abs(behind[0, 1]) < 1e-6
    assert abs(ahead[0, 1]) > 0.1
    assert abs(near_behind[0, 1]) > 0.1


def test_wall_force_matches_hand_computation():
    # Standing at the goal (v_des = 0, v = 0), robot far: only the wall acts.
    d = 0.5
    acc = pedestrian_accel([[3.0, 1.6 - d]], [[0.0, 0.0]], [[3.1, 1.6 - d]], PedestrianTraits(),
                           FAR, [0.0, 0.0], HALL[1:], DEFAULT_MODEL)
    m = DEFAULT_MODEL
    expected = m.a_wall * math.exp((m.radius - d) / m.b_wall)
    assert acc[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert acc[0, 1] == pytest.approx(-expected, rel=1e-12)


def test_wall_force_near_segment_end_points_from_the_end_point():
    wall = np.array([[[0.0, 0.0], [2.0, 0.0]]])
    p = np.array([3.0, 0.4])  # beyond the end (2, 0)
    acc = pedestrian_accel([p], [[0.0, 0.0]], [p + [0.1, 0.0]], PedestrianTraits(), FAR,
                           [0.0, 0.0], wall, DEFAULT_MODEL)
    r = p - [2.0, 0.0]
    dist = np.hypot(*r)
    expected = DEFAULT_MODEL.a_wall * math.exp((DEFAULT_MODEL.radius - dist) / DEFAULT_MODEL.b_wall)
    np.testing.assert_allclose(acc[0], expected * r / dist, rtol=1e-12)


def test_pedestrian_repulsion_matches_hand_computation():
    # Two people standing at their goals facing +x (goal just ahead), 0.8 m apart along y.
    m = DEFAULT_MODEL
    pos = np.array([[0.0, 0.0], [0.0, 0.8]])
    goals = pos + [0.1, 0.0]
    acc = pedestrian_accel(pos, np.zeros((2, 2)), goals, PedestrianTraits(), FAR, [0.0, 0.0],
                           NO_WALLS, m)
    # The other is at 90° to the heading: w = λ + (1 − λ)/2.
    w = m.anisotropy + (1 - m.anisotropy) * 0.5
    f = m.a_ped * math.exp((2 * m.radius - 0.8) / m.b_ped) * w
    np.testing.assert_allclose(acc, [[0.0, -f], [0.0, f]], atol=1e-12)


def test_body_force_acts_only_while_bodies_overlap():
    m = DEFAULT_MODEL
    w = m.anisotropy + (1 - m.anisotropy) * 0.5
    for d in (0.4, 0.5, 0.6):
        pos = np.array([[0.0, 0.0], [0.0, d]])
        acc = pedestrian_accel(pos, np.zeros((2, 2)), pos + [0.1, 0.0], PedestrianTraits(), FAR,
                               [0.0, 0.0], NO_WALLS, m)
        f = m.a_ped * math.exp((2 * m.radius - d) / m.b_ped) * w \
            + m.k_body * max(2 * m.radius - d, 0.0)
        assert acc[1, 1] == pytest.approx(f, rel=1e-12)


def test_dense_counterflow_crowd_stays_physical():
    from nav_core.scenarios import make_scenario
    from nav_core.sim import run_trial

    r = run_trial(make_scenario("crowd", 0, n_peds=30), "SFM", seed=0, metrics=False)
    p = r.ped_pos
    d = np.hypot(*(p[:, :, None, :] - p[:, None, :, :]).transpose(3, 0, 1, 2))
    d[:, np.arange(30), np.arange(30)] = np.inf
    assert d.min() > 2 * DEFAULT_MODEL.radius - 0.05  # at most 5 cm of compression
    assert np.all(np.abs(p[..., 1]) < 2.5 - DEFAULT_MODEL.radius)  # inside the 5 m hall


def test_anisotropy_weights_people_in_front_more():
    m = DEFAULT_MODEL
    goals = np.array([[-5.0, 0.0], [5.0, 0.0]])  # ped 0 faces away from ped 1
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    # Walking apart (so no anticipation), ped 1 faces away from ped 0 too.
    vel = np.array([[-0.01, 0.0], [0.01, 0.0]])
    back = pedestrian_accel(pos, vel, goals, PedestrianTraits(relaxation_time=1e6), FAR,
                            [0.0, 0.0], NO_WALLS, m)
    mag = m.a_ped * math.exp((2 * m.radius - 1.0) / m.b_ped)
    assert back[0, 0] == pytest.approx(-mag * m.anisotropy, rel=1e-3)


def test_two_pedestrians_meeting_head_on_avoid_each_other():
    for sides in ((-1, -1), (1, 1), (-1, 1)):
        rng = np.random.default_rng(7)
        pos = np.array([[0.0, 0.0], [12.0, 0.0]])
        vel = np.array([[1.2, 0.0], [-1.2, 0.0]])
        goals = np.array([[20.0, 0.0], [-8.0, 0.0]])
        traits = [PedestrianTraits(side=sides[0]), PedestrianTraits(side=sides[1])]
        d_min = math.inf
        for _ in range(800):
            pos, vel = pedestrian_step(pos, vel, goals, traits, FAR, [0.0, 0.0], NO_WALLS, DT, rng)
            d_min = min(d_min, float(np.hypot(*(pos[0] - pos[1]))))
        assert d_min > 2 * DEFAULT_MODEL.radius + 0.1, (sides, d_min)
        assert pos[0, 0] > 15 and pos[1, 0] < -3  # both got past


def test_pedestrian_pushed_toward_a_wall_stays_off_it():
    # Goal straight through the wall: the wall must hold the body off.
    pos, vel = np.array([[3.0, 0.0]]), np.zeros((1, 2))
    goal = np.array([[3.0, 5.0]])
    for _ in range(500):
        pos, vel = pedestrian_step(pos, vel, goal, PedestrianTraits(), FAR, [0.0, 0.0], HALL, DT)
        assert 1.6 - pos[0, 1] > DEFAULT_MODEL.radius
    assert abs(vel[0, 1]) < 0.05  # came to rest against it


def test_evading_pedestrian_near_a_wall_does_not_hit_it():
    # Walking along the wall, the robot approaching on the open side pushes them wallward.
    for seed in range(5):
        rng = np.random.default_rng(seed)
        pos, vel, goal = np.array([[30.0, 1.0]]), np.zeros((1, 2)), np.array([[-3.0, 1.0]])
        robot, robot_vel = np.array([0.0, 0.5]), np.array([1.5, 0.0])
        for _ in range(1500):
            pos, vel = pedestrian_step(pos, vel, goal, PedestrianTraits(side=-1), robot, robot_vel,
                                       HALL, DT, rng)
            robot = robot + robot_vel * DT
            assert 1.6 - pos[0, 1] > DEFAULT_MODEL.radius


def test_pedestrian_stops_at_goal():
    pos, vel, goal = np.array([[0.0, 0.0]]), np.zeros((1, 2)), np.array([[4.0, 0.0]])
    for _ in range(1000):
        pos, vel = pedestrian_step(pos, vel, goal, PedestrianTraits(), FAR, [0.0, 0.0], NO_WALLS,
                                   DT)
    assert np.hypot(*(pos[0] - goal[0])) < 0.5
    assert np.hypot(*vel[0]) < 1e-3


def test_free_walker_reaches_desired_speed_with_its_relaxation_time():
    # Relaxation v(t) = v0 (1 − e^{−t/τ}) in free space (semi-implicit Euler, small dt).
    traits = PedestrianTraits(desired_speed=1.2, relaxation_time=0.5)
    pos, vel, goal = np.array([[0.0, 0.0]]), np.zeros((1, 2)), np.array([[100.0, 0.0]])
    dt = 0.001
    for _ in range(500):
        pos, vel = pedestrian_step(pos, vel, goal, traits, FAR, [0.0, 0.0], NO_WALLS, dt)
    assert vel[0, 0] == pytest.approx(1.2 * (1 - math.exp(-1.0)), rel=2e-3)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 6))
def test_permuting_pedestrians_permutes_accelerations(seed, n):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-4, 4, (n, 2))
    vel = rng.uniform(-1.5, 1.5, (n, 2))
    goals = rng.uniform(-10, 10, (n, 2))
    traits = draw_traits(rng, n)
    robot, robot_vel = rng.uniform(-3, 3, 2), rng.uniform(-1, 1, 2)
    perm = rng.permutation(n)
    acc = pedestrian_accel(pos, vel, goals, traits, robot, robot_vel, HALL)
    acc_p = pedestrian_accel(pos[perm], vel[perm], goals[perm], [traits[i] for i in perm],
                             robot, robot_vel, HALL)
    np.testing.assert_allclose(acc_p, acc[perm], rtol=1e-12, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-math.pi, math.pi), st.floats(-20, 20),
       st.floats(-20, 20))
def test_acceleration_is_rotation_and_translation_invariant(seed, angle, tx, ty):
    rng = np.random.default_rng(seed)
    n = 3
    pos = rng.uniform(-3, 3, (n, 2))
    vel = rng.uniform(-1.5, 1.5, (n, 2))
    goals = rng.uniform(-10, 10, (n, 2))
    walls = rng.uniform(-5, 5, (2, 2, 2))
    traits = draw_traits(rng, n)
    robot, robot_vel = rng.uniform(-3, 3, 2), rng.uniform(-1, 1, 2)
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    t = np.array([tx, ty])
    acc = pedestrian_accel(pos, vel, goals, traits, robot, robot_vel, walls)
    acc_t = pedestrian_accel(pos @ R.T + t, vel @ R.T, goals @ R.T + t, traits, R @ robot + t,
                             R @ robot_vel, walls @ R.T + t)
    np.testing.assert_allclose(acc_t, acc @ R.T, rtol=1e-7, atol=1e-7)


def test_far_apart_pedestrians_step_as_if_alone():
    rng = np.random.default_rng(3)
    pos = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]])
    vel = rng.uniform(-1, 1, (3, 2))
    goals = pos + rng.uniform(-10, 10, (3, 2))
    traits = draw_traits(rng, 3)
    together = pedestrian_step(pos, vel, goals, traits, FAR, [0.0, 0.0], NO_WALLS, DT)
    for i in range(3):
        alone = pedestrian_step(pos[i:i + 1], vel[i:i + 1], goals[i:i + 1], traits[i], FAR,
                                [0.0, 0.0], NO_WALLS, DT)
        np.testing.assert_allclose(together[0][i], alone[0][0], rtol=1e-13)
        np.testing.assert_allclose(together[1][i], alone[1][0], rtol=1e-13)


def test_noise_is_reproducible_per_seed_and_absent_without_rng():
    args = ([[0.0, 0.0]], [[1.0, 0.0]], [[10.0, 0.0]], PedestrianTraits(), FAR, [0.0, 0.0],
            NO_WALLS, DT)
    a = pedestrian_step(*args, np.random.default_rng(1))
    b = pedestrian_step(*args, np.random.default_rng(1))
    c = pedestrian_step(*args, np.random.default_rng(2))
    d0 = pedestrian_step(*args)
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    assert not np.array_equal(a[1], d0[1])
    np.testing.assert_array_equal(d0[1], pedestrian_step(*args)[1])
    quiet = pedestrian_step(*args, np.random.default_rng(1), dataclasses.replace(DEFAULT_MODEL,
                                                                                 noise=0.0))
    np.testing.assert_array_equal(quiet[1], d0[1])


def test_speed_never_exceeds_cap():
    rng = np.random.default_rng(0)
    n = 20
    pos = rng.uniform(-2, 2, (n, 2))
    vel = np.zeros((n, 2))
    goals = rng.uniform(-10, 10, (n, 2))
    traits = draw_traits(rng, n)
    ta = stack_traits(traits, n)
    for _ in range(200):
        pos, vel = pedestrian_step(pos, vel, goals, traits, [0.0, 0.0], [1.0, 0.0], HALL, DT, rng)
        assert np.all(np.hypot(vel[:, 0], vel[:, 1])
                      <= DEFAULT_MODEL.speed_cap * ta.desired_speed + 1e-12)


# ------------------------------------------------------------------ traits


def test_trait_draws_are_reproducible_per_seed():
    a = draw_traits(np.random.default_rng(11), 5)
    b = draw_traits(np.random.default_rng(11), 5)
    c = draw_traits(np.random.default_rng(12), 5)
    assert a == b
    assert a != c


def test_trait_draws_stay_in_documented_ranges_and_distributions():
    traits = stack_traits(draw_traits(np.random.default_rng(0), 4000), 4000)
    for name, (lo, hi) in TRAIT_RANGES.items():
        values = getattr(traits, name)
        assert values.min() >= lo and values.max() <= hi, name
    assert set(np.unique(traits.side)) == {-1.0, 1.0}
    n_right = int((traits.side == -1).sum())
    assert stats.binomtest(n_right, 4000, P_RIGHT).pvalue > 1e-3
    assert n_right > 2000  # right-keeping is the more common habit
    lo, hi = TRAIT_RANGES["clearance"]
    assert stats.kstest(traits.clearance, stats.uniform(lo, hi - lo).cdf).pvalue > 1e-3
    # N(1.30, 0.12) clipped to [1.1, 1.5]: the clipped mean is still 1.30 by symmetry.
    assert abs(traits.desired_speed.mean() - 1.30) < 0.01


@pytest.mark.parametrize("field, value", [("desired_speed", -1.0), ("relaxation_time", 0.0),
                                          ("clearance", math.nan), ("reaction_range", "far"),
                                          ("side", 0), ("side", True)])
def test_invalid_traits_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PedestrianTraits(**{field: value})


def test_invalid_inputs_raise_naming_the_argument():
    ok = dict(pos=[[0.0, 0.0]], vel=[[0.0, 0.0]], goals=[[1.0, 0.0]], traits=PedestrianTraits(),
              robot_pos=[5.0, 0.0], robot_vel=[0.0, 0.0], walls=NO_WALLS, dt=DT)
    with pytest.raises(ValueError, match="dt"):
        pedestrian_step(**{**ok, "dt": 0.0})
    with pytest.raises(ValueError, match="vel"):
        pedestrian_step(**{**ok, "vel": [[0.0, 0.0], [1.0, 1.0]]})
    with pytest.raises(ValueError, match="traits"):
        pedestrian_step(**{**ok, "traits": [PedestrianTraits()] * 2})
    with pytest.raises(ValueError, match="robot_pos"):
        pedestrian_step(**{**ok, "robot_pos": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="anisotropy"):
        PedModel(anisotropy=2.0)
    with pytest.raises(ValueError, match="n"):
        draw_traits(np.random.default_rng(0), -1)


def test_no_pedestrians_is_a_no_op():
    pos, vel = pedestrian_step(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), [],
                               [0.0, 0.0], [1.0, 0.0], HALL, DT)
    assert pos.shape == (0, 2) and vel.shape == (0, 2)


@pytest.mark.parametrize("n", [2, 30, 64, 65, 400])
def test_neighbour_pairs_match_brute_force(n):
    rng = np.random.default_rng(n)
    px, py = rng.uniform(0, 60, n), rng.uniform(-5, 5, n)
    px[: n // 4] = px[0]  # ties in x must not lose pairs
    i, j, dx, dy, d2 = neighbour_pairs(px, py, 6.0)
    found = set(zip(i.tolist(), j.tolist()))
    expected = {(a, b) for a in range(n) for b in range(n)
                if a != b and (px[b] - px[a]) ** 2 + (py[b] - py[a]) ** 2 < 36.0}
    assert found == expected
    np.testing.assert_allclose(dx, px[j] - px[i])
    np.testing.assert_allclose(dy, py[j] - py[i])
    np.testing.assert_allclose(d2, dx * dx + dy * dy)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**31 - 1), st.booleans(), st.integers(0, 3))
def test_single_pedestrian_float_path_matches_vectorized_model(seed, anticipation, n_walls):
    # nav_core.ped_one transcribes the vectorized _accel for N = 1; they must agree.
    rng = np.random.default_rng(seed)
    model = dataclasses.replace(DEFAULT_MODEL, anticipation=anticipation)
    scale = rng.choice([0.5, 3.0, 15.0])
    pos = rng.uniform(-scale, scale, (1, 2))
    vel = rng.uniform(-1.5, 1.5, (1, 2)) * rng.choice([0.0, 1.0])
    goals = pos + rng.uniform(-10, 10, (1, 2)) * rng.choice([0.01, 1.0])
    walls = rng.uniform(-scale, scale, (n_walls, 2, 2))
    traits = stack_traits(draw_traits(rng), 1)
    robot, robot_vel = rng.uniform(-scale, scale, 2), rng.uniform(-2, 2, 2)
    ax, ay = _accel(pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], goals[:, 0], goals[:, 1], traits,
                    robot[0], robot[1], robot_vel[0], robot_vel[1], walls, model)
    one = pedestrian_accel(pos, vel, goals, traits, robot, robot_vel, walls, model)
    np.testing.assert_allclose(one[0], [ax[0], ay[0]], rtol=1e-10, atol=1e-10)
    # The full step with noise, against the vectorized acceleration plus the same draws.
    a = pedestrian_step(pos, vel, goals, traits, robot, robot_vel, walls, DT,
                        np.random.default_rng(seed), model)
    xi = np.random.default_rng(seed).normal(0.0, model.noise, size=(2, 1))[:, 0]
    v_new = vel[0] + (np.array([ax[0], ay[0]]) + xi) * DT
    v_new *= min(1.0, model.speed_cap * traits.desired_speed[0] / np.hypot(*v_new))
    np.testing.assert_allclose(a[1][0], v_new, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(a[0][0], pos[0] + v_new * DT, rtol=1e-9, atol=1e-10)
