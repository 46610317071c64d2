"""Force laws (eq. 5, 9, 10, 11) against hand computations and invariants."""

import math
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nav_core import Params, Variant, boundary_forces, pttc, social_forces
from nav_core.forces import sfm_force, tsfm_magnitude

P = Params()
coord = st.floats(-20, 20, allow_nan=False)
vel = st.floats(-3, 3, allow_nan=False)
points = arrays(float, st.tuples(st.integers(1, 6), st.just(2)), elements=coord)


def rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def test_pttc_hand_values():
    # Head-on at 4 m closing at 2 m/s: 2 s. Receding or tangential: inf.
    d = np.array([[4.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    v = np.array([[2.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(pttc(d, v), [2.0, np.inf, np.inf])
    # Oblique: |d|² / (d·v) = 25 / (3·1 + 4·2) = 25/11.
    np.testing.assert_allclose(pttc([[3.0, 4.0]], [[1.0, 2.0]]), [25 / 11])


def test_sfm_hand_value():
    f = social_forces(Variant.SFM, [[3.0, 4.0]], [[0.0, 0.0]], P)[0]
    mag = 183.5 * math.exp(-5.0 / 1.9)
    np.testing.assert_allclose(f, mag * np.array([0.6, 0.8]), rtol=1e-12)


def test_tsfm_hand_value_and_receding_zero():
    d, v = np.array([[0.0, 2.0]]), np.array([[0.0, 1.0]])  # t_c = 4/2 = 2 s
    f = social_forces(Variant.TSFM, d, v, P)[0]
    np.testing.assert_allclose(f, [0.0, math.exp(-(2.0 - 2.5) / 0.2)], rtol=1e-12)
    assert np.all(social_forces(Variant.TSFM, d, -v, P) == 0.0)


def test_force_cap_limits_magnitude():
    capped = P.replace(force_cap=50.0)
    f = social_forces(Variant.TSFM, [[0.0, 0.2]], [[0.0, 2.0]], capped)[0]
    assert math.isclose(np.linalg.norm(f), 50.0)


def test_boundary_hand_values():
    walls = np.array([[[-10.0, 1.6], [10.0, 1.6]], [[-10.0, -1.6], [10.0, -1.6]],
                      [[5.0, 0.0], [5.0, 0.0001]]])
    f = boundary_forces(np.array([0.0, 0.6]), walls, P)
    np.testing.assert_allclose(f[0], [0.0, -300 * math.exp(-1.0 / 0.5)], rtol=1e-12)
    np.testing.assert_allclose(f[1], [0.0, 300 * math.exp(-2.2 / 0.5)], rtol=1e-12)
    # Beyond a segment's end the nearest point is the end itself.
    end = boundary_forces(np.array([12.0, 1.6 - 2.0]), walls[:1], P)[0]
    e = np.array([2.0, -2.0]) / math.sqrt(8)
    np.testing.assert_allclose(end, 300 * math.exp(-math.sqrt(8) / 0.5) * e, rtol=1e-12)


def test_boundary_point_segment_robot_on_a_wall_and_grids():
    # A point-like segment pushes from the point; a centre on a wall has no direction: 0, not NaN.
    point = np.array([[[3.0, 4.0], [3.0, 4.0]]])
    np.testing.assert_allclose(boundary_forces(np.zeros(2), point, P)[0],
                               300 * math.exp(-5.0 / 0.5) * np.array([-0.6, -0.8]), rtol=1e-12)
    wall = np.array([[[-1.0, 0.0], [1.0, 0.0]]])
    assert np.all(boundary_forces(np.array([0.3, 0.0]), wall, P) == 0.0)
    # A grid of G positions against shared walls, and against walls of its own per position,
    # equals one position at a time.
    grid = np.array([[0.0, 0.6], [12.0, -0.4], [0.3, 0.0]])
    walls = np.array([[[-10.0, 1.6], [10.0, 1.6]], [[-10.0, -1.6], [10.0, -1.6]]])
    one_by_one = np.stack([boundary_forces(g, walls, P) for g in grid])
    np.testing.assert_array_equal(boundary_forces(grid, walls, P), one_by_one)
    own = np.stack([walls, walls + 0.5, walls - 0.5])
    np.testing.assert_array_equal(boundary_forces(grid, own, P)[1], boundary_forces(grid[1], walls + 0.5, P))
    assert boundary_forces(grid, np.zeros((0, 2, 2)), P).shape == (3, 0, 2)
    # A centre a hair (1e-307 m) off a wall: the force stays finite, straight off the wall.
    f = boundary_forces(np.array([0.3, 1e-307]), wall, P)[0]
    np.testing.assert_allclose(f, [0.0, 300.0], rtol=1e-12)


def test_tsfm_magnitude_of_a_grazing_pair_is_zero_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow in the exponent for t_c near the float range
        assert np.all(tsfm_magnitude(np.array([1e308, np.inf, 1e3]), P) == 0.0)
    assert math.isclose(float(tsfm_magnitude(np.array([2.5 + 0.2]), P)[0]), math.exp(-1.0))


@settings(max_examples=60, deadline=None)
@given(points, st.lists(vel, min_size=2, max_size=2), st.sampled_from(list(Variant)))
def test_direction_along_e_j(d, u, variant):
    v_rel = np.broadcast_to(np.array(u), d.shape)
    f = social_forces(variant, d, v_rel, Params(t_h=0.0))  # instantaneous laws
    cross = d[:, 0] * f[:, 1] - d[:, 1] * f[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9 * (1 + np.abs(f).max()))
    assert np.all(np.einsum("ij,ij->i", d, f) >= 0)  # repulsive: along +e_j


@settings(max_examples=40, deadline=None)
@given(points, arrays(float, (2,), elements=vel), st.floats(-math.pi, math.pi),
       arrays(float, (2,), elements=coord), st.sampled_from(list(Variant)))
def test_rotation_and_translation_invariance(ped, robot_v, phi, shift, variant):
    robot = np.array([1.0, -2.0])
    ped_v = np.tile([0.7, -0.3], (len(ped), 1))
    d, v_rel = robot - ped, ped_v - robot_v
    f = social_forces(variant, d, v_rel, P)
    # Translating everything leaves d, v_rel and so the forces unchanged.
    d_t = (robot + shift) - (ped + shift)
    np.testing.assert_allclose(social_forces(variant, d_t, v_rel, P), f, atol=1e-7, rtol=1e-9)
    R = rot(phi)
    f_r = social_forces(variant, d @ R.T, v_rel @ R.T, P)
    np.testing.assert_allclose(f_r, f @ R.T, rtol=1e-7, atol=1e-7 * (1 + np.abs(f).max()))


@settings(max_examples=40, deadline=None)
@given(points, st.randoms(use_true_random=False), st.sampled_from(list(Variant)))
def test_permuting_pedestrians_permutes_forces(d, rnd, variant):
    v_rel = np.column_stack([np.linspace(-1, 1, len(d)), np.linspace(1, -2, len(d))])
    perm = list(range(len(d)))
    rnd.shuffle(perm)
    f = social_forces(variant, d, v_rel, P)
    np.testing.assert_array_equal(social_forces(variant, d[perm], v_rel[perm], P), f[perm])


@settings(max_examples=40, deadline=None)
@given(points, arrays(float, (2,), elements=vel))
def test_receding_pedestrians_give_zero_tsfm_force(d, u):
    v_rel = np.broadcast_to(u, d.shape)
    receding = np.einsum("ij,ij->i", d, v_rel) <= 0
    f = social_forces(Variant.TSFM, d, v_rel, P)
    assert np.all(f[receding] == 0.0)
    assert np.all(np.isinf(pttc(d, v_rel)[receding]))


def test_a_vanishing_offset_still_gives_a_unit_direction():
    # |d| ~ 1e-200: d·d underflows to 0, the direction must not blow up (the force stays α).
    params = Params()
    f = sfm_force(np.array([[1e-200, 0.0], [0.0, -1e-300], [0.0, 0.0]]), params)
    np.testing.assert_allclose(f, [[params.alpha, 0.0], [0.0, -params.alpha], [0.0, 0.0]])
