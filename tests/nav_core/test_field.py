"""The force field over a grid equals what nav_core gives a robot placed at each point."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from nav_core import RobotState, navigate
from nav_core.field import SCALINGS, display_vectors, field_grid, force_field
from nav_core.params import Params, Variant, params_for

WALLS = np.array([[[-2.0, -1.6], [16.0, -1.6]], [[-2.0, 1.6], [16.0, 1.6]]])


def _robot_at(g, robot_vel) -> RobotState:
    speed = float(np.hypot(*robot_vel))
    theta = float(np.arctan2(robot_vel[1], robot_vel[0])) if speed > 0 else 0.0
    return RobotState(float(g[0]), float(g[1]), theta, speed, 0.0)


@pytest.mark.parametrize("variant", list(Variant))
def test_field_equals_navigate_at_every_grid_point(variant):
    params = params_for(variant)
    grid = field_grid(WALLS, (4.0, 0.0), spacing=0.5, margin=0.15, half_extent=4.0)
    robot_vel = np.array([1.1, 0.2])
    peds = np.array([[6.0, 0.3], [3.0, -1.0]])
    ped_vel = np.array([[-1.2, 0.0], [0.4, 0.5]])
    field = force_field(grid, robot_vel, peds, ped_vel, WALLS, params, variant)
    assert field.shape == grid.shape
    for g, f in zip(grid, field):
        out = navigate(_robot_at(g, robot_vel), peds, ped_vel, WALLS, np.array([15.0, 0.0]),
                       params, variant)
        expected = out.f_soc.sum(axis=0) + out.f_bnd.sum(axis=0)
        np.testing.assert_allclose(f, expected, rtol=1e-9, atol=1e-9)
        # ... which is F without the desired force.
        np.testing.assert_allclose(f, out.force - out.f_des, rtol=1e-9, atol=1e-7)


def test_sfm_field_matches_closed_form():
    """Eq. (10) + eq. (9) written out by hand for one pedestrian and one straight wall."""
    p = Params()
    wall = np.array([[[-10.0, -1.6], [30.0, -1.6]]])
    grid = np.array([[0.0, 0.0], [1.0, 0.5], [2.5, -1.0], [-3.0, 1.2]])
    ped = np.array([1.5, 0.2])
    field = force_field(grid, [0.7, 0.0], [ped], [[-1.0, 0.0]], wall, p, Variant.SFM)
    for g, f in zip(grid, field):
        d = g - ped
        r = math.hypot(*d)
        social = p.alpha * math.exp(-r / p.beta) * d / r
        dist_wall = g[1] + 1.6  # perpendicular distance to y = -1.6, pointing +y
        boundary = p.alpha_b * math.exp(-dist_wall / p.beta_b) * np.array([0.0, 1.0])
        np.testing.assert_allclose(f, social + boundary, rtol=1e-12)


def test_psfm_field_matches_quad():
    """Eq. (13) by scipy.integrate.quad at a few grid points (no walls)."""
    p = params_for(Variant.PSFM)
    robot_vel = np.array([1.0, 0.0])
    ped, u = np.array([5.0, 0.4]), np.array([-1.3, 0.1])
    grid = np.array([[0.0, 0.0], [2.0, 0.5], [4.0, 1.0], [6.0, -0.3]])
    field = force_field(grid, robot_vel, [ped], [u], np.zeros((0, 2, 2)), p, Variant.PSFM)
    v = u - robot_vel
    for g, f in zip(grid, field):
        def comp(tau, k, g=g):
            d = (g - ped) - v * tau  # physical sign (docs/model.md "Prediction sign")
            r = math.hypot(*d)
            return p.alpha * math.exp(-r / p.beta) * d[k] / r
        expected = [integrate.quad(comp, 0.0, p.t_h, args=(k,), epsabs=1e-12, limit=200)[0] / p.t_h
                    for k in (0, 1)]
        np.testing.assert_allclose(f, expected, rtol=1e-6, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-3, 12), st.floats(-1.5, 1.5)), min_size=0, max_size=4),
    st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=4, max_size=4),
    st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    st.sampled_from(list(Variant)),
)
def test_field_is_sum_of_per_point_forces(peds, vels, robot_vel, variant):
    """Property: the one-call field equals nav_core's per-point forces summed."""
    from nav_core import boundary_forces, social_forces

    params = params_for(variant)
    ped_pos = np.array(peds, dtype=float).reshape(-1, 2)
    ped_vel = np.array(vels[: len(peds)], dtype=float).reshape(-1, 2)
    grid = field_grid(WALLS, (5.0, 0.0), spacing=0.7, margin=0.2, half_extent=5.0)
    field = force_field(grid, robot_vel, ped_pos, ped_vel, WALLS, params, variant)
    for g, f in zip(grid[::5], field[::5]):
        expected = boundary_forces(g, WALLS, params).sum(axis=0)
        if len(ped_pos):
            expected = expected + social_forces(variant, g - ped_pos,
                                                ped_vel - np.asarray(robot_vel), params).sum(axis=0)
        np.testing.assert_allclose(f, expected, rtol=1e-9, atol=1e-9)


def test_field_without_peds_or_walls_is_zero():
    grid = field_grid(np.zeros((0, 2, 2)), (0.0, 0.0), spacing=1.0, half_extent=2.0)
    f = force_field(grid, [0.0, 0.0], np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)),
                    Params(), Variant.TSFM)
    assert f.shape == (25, 2) and not f.any()


@pytest.mark.parametrize("bad, field", [
    (dict(robot_vel=[1.0, 0.0, 0.0]), "robot_vel"),
    (dict(ped_vel=np.zeros((2, 2))), "ped_vel"),
    (dict(grid_xy=np.zeros((3, 3))), "grid_xy"),
    (dict(walls=np.zeros((2, 3))), "walls"),
])
def test_bad_shapes_name_the_field(bad, field):
    args = dict(grid_xy=np.zeros((3, 2)), robot_vel=[0.0, 0.0], ped_pos=np.zeros((1, 2)),
                ped_vel=np.zeros((1, 2)), walls=WALLS, params=Params(), variant=Variant.SFM)
    args.update(bad)
    with pytest.raises(ValueError, match=field):
        force_field(**args)


def test_grid_inside_corridor_on_lattice_and_bounded():
    grid = field_grid(WALLS, (4.0, 0.0), spacing=0.25, margin=0.15, half_extent=3.0)
    assert grid.shape[0] > 0
    assert grid[:, 1].min() >= -1.6 + 0.15 - 1e-9 and grid[:, 1].max() <= 1.6 - 0.15 + 1e-9
    assert grid[:, 0].min() >= 1.0 - 1e-9 and grid[:, 0].max() <= 7.0 + 1e-9
    np.testing.assert_allclose(grid / 0.25, np.round(grid / 0.25), atol=1e-9)
    # The window moves with the centre, the lattice does not.
    moved = field_grid(WALLS, (4.1, 0.0), spacing=0.25, margin=0.15, half_extent=3.0)
    np.testing.assert_allclose(moved / 0.25, np.round(moved / 0.25), atol=1e-9)
    # The point budget coarsens the spacing.
    coarse = field_grid(WALLS, (4.0, 0.0), spacing=0.05, margin=0.15, half_extent=6.0,
                        max_points=300)
    assert 0 < len(coarse) <= 300
    # Outside the corridor: empty.
    assert field_grid(WALLS, (40.0, 0.0), half_extent=3.0).shape == (0, 2)
    with pytest.raises(ValueError, match="spacing"):
        field_grid(WALLS, spacing=0.0)


def test_display_vectors_log_scale():
    f = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, -100.0], [1e4, 0.0], [1e6, 1e6], [np.nan, 1.0]])
    v = display_vectors(f, max_len=2.0, mode="log", ref=1.0, saturation=1e4)
    length = np.linalg.norm(v, axis=1)
    expected = 2.0 * np.minimum(np.log1p(np.array([0, 1, 100, 1e4, math.hypot(1e6, 1e6)]))
                                / math.log1p(1e4), 1.0)
    np.testing.assert_allclose(length[:5], expected, rtol=1e-12)
    assert length[5] == 0.0  # non-finite force drawn as nothing
    # Directions are kept.
    np.testing.assert_allclose(v[2] / length[2], [0.0, -1.0])
    np.testing.assert_allclose(v[4] / length[4], [math.sqrt(0.5), math.sqrt(0.5)])
    # SFM (~10² N) and TSFM (~10⁵ N) magnitudes both get visible, ordered lengths.
    assert 0.3 * 2.0 < length[2] < length[3] <= 2.0


def test_display_vectors_normalized():
    f = np.array([[3.0, 4.0], [0.0, 10.0], [0.0, 0.0]])
    v = display_vectors(f, max_len=1.0, mode="normalized")
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), [0.5, 1.0, 0.0])
    assert not display_vectors(np.zeros((3, 2)), max_len=1.0, mode="normalized").any()
    assert "log" in SCALINGS
    with pytest.raises(ValueError, match="mode"):
        display_vectors(f, max_len=1.0, mode="linear")
