"""Curvature of sampled paths (paper §V-B, ρ_max): Taubin fits over 20 cm arc-length windows."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from nav_core.curvature import max_curvature, taubin_fit, window_curvatures

RATE = 50.0  # Hz, the control/recording rate


def circle_path(radius, speed, duration=6.0, centre=(3.0, -2.0), phase=0.3, clockwise=False):
    """Samples at RATE of a robot driving a circle of `radius` at constant `speed`."""
    t = np.arange(0.0, duration, 1.0 / RATE)
    ang = phase + (-1 if clockwise else 1) * speed * t / radius
    return np.c_[centre[0] + radius * np.cos(ang), centre[1] + radius * np.sin(ang)]


def rotate(xy, phi):
    c, s = np.cos(phi), np.sin(phi)
    return xy @ np.array([[c, s], [-s, c]])


@pytest.mark.parametrize("radius", [0.5, 1.0, 3.0])
@pytest.mark.parametrize("speed", [0.3, 1.0, 2.0])
@pytest.mark.parametrize("clockwise", [False, True])
def test_circle_gives_inverse_radius(radius, speed, clockwise):
    xy = circle_path(radius, speed, clockwise=clockwise)
    _, kappa = window_curvatures(xy, 0.2)
    assert kappa.size > 10
    np.testing.assert_allclose(kappa, 1.0 / radius, rtol=1e-8)
    assert max_curvature(xy) == pytest.approx(1.0 / radius, rel=1e-8)


@pytest.mark.parametrize("speed", [0.2, 1.0, 2.0])
def test_straight_line_gives_zero(speed):
    t = np.arange(0.0, 5.0, 1.0 / RATE)
    direction = np.array([np.cos(0.7), np.sin(0.7)])
    xy = np.array([12.0, -4.0]) + (speed * t)[:, None] * direction
    assert max_curvature(xy) == pytest.approx(0.0, abs=1e-9)


def test_varying_speed_and_stops_on_a_line_give_zero():
    s = np.concatenate([np.linspace(0, 1, 40), np.full(100, 1.0), np.linspace(1, 1.5, 300),
                        1.5 + 1e-7 * np.arange(50), np.linspace(1.5 + 5e-6, 3, 20)])
    xy = np.c_[s, 0.5 * s - 1.0]
    assert max_curvature(xy) == pytest.approx(0.0, abs=1e-9)


def test_standing_still_adds_no_arc_length():
    xy = circle_path(1.0, 1.0, duration=3.0)
    paused = np.concatenate([xy[:70], np.repeat(xy[70:71], 200, axis=0), xy[70:]])
    s_a, k_a = window_curvatures(xy)
    s_b, k_b = window_curvatures(paused)
    np.testing.assert_allclose(s_b, s_a, atol=1e-12)
    np.testing.assert_allclose(k_b, k_a, rtol=1e-12)


def test_line_then_arc_localises_the_turn():
    radius = 0.5
    line = np.c_[np.arange(-2.0, 0.0, 0.02), np.zeros(100)]  # ends at the arc's tangent point
    ang = np.arange(0.0, np.pi, 0.02 / radius)
    arc = np.c_[radius * np.sin(ang), radius - radius * np.cos(ang)]
    s, kappa = window_curvatures(np.concatenate([line, arc]), 0.2)
    s_turn = 2.0  # arc length where the arc starts
    on_line = s < s_turn - 0.1 - 1e-9
    on_arc = (s > s_turn + 0.1 + 1e-9) & (s < s_turn + np.pi * radius - 0.2)
    assert on_line.sum() > 50 and on_arc.sum() > 30
    np.testing.assert_allclose(kappa[on_line], 0.0, atol=1e-9)
    np.testing.assert_allclose(kappa[on_arc], 1 / radius, rtol=1e-8)
    assert max_curvature(np.concatenate([line, arc])) == pytest.approx(1 / radius, rel=1e-6)


def test_windows_lie_inside_the_path():
    # a straight run whose final sample hooks 3 mm sideways: a truncated end window would see
    # a tight 3-point arc; full centred windows stay at least half a window from the ends
    x = np.arange(0.0, 1.0, 0.02)
    xy = np.c_[x, np.zeros_like(x)]
    xy[-1, 1] = 0.003
    s, kappa = window_curvatures(xy, 0.2)
    length = np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))
    assert s.min() >= 0.1 - 1e-9 and s.max() <= length - 0.1 + 1e-9
    assert s.size == np.sum((x >= 0.1 - 1e-9) & (x <= length - 0.1 + 1e-9))
    assert kappa.max() < 0.2 * circumcurvature(*xy[-3:])


def test_coarse_sampling_still_uses_three_points():
    ang = np.arange(0.0, 2.0, 0.15)  # 15 cm between samples on R = 1: one sample per window
    xy = np.c_[np.cos(ang), np.sin(ang)]
    np.testing.assert_allclose(window_curvatures(xy, 0.2)[1], 1.0, rtol=1e-9)


def test_slow_motion_windows_are_thinned_but_exact():
    xy = circle_path(0.8, 0.01, duration=40.0)  # 0.2 mm per sample: ~1000 samples per window
    _, kappa = window_curvatures(xy, 0.2, max_points=64)
    np.testing.assert_allclose(kappa, 1 / 0.8, rtol=1e-6)


def test_short_path_is_one_window_and_degenerate_paths():
    # three points on a circle of radius 2, spanning less than one window
    ang = np.array([0.0, 0.02, 0.05])
    xy = np.c_[2 * np.cos(ang), 2 * np.sin(ang)]
    s, kappa = window_curvatures(xy, 0.2)
    assert s.shape == (1,) and kappa[0] == pytest.approx(0.5, rel=1e-9)
    assert np.isnan(max_curvature(np.zeros((10, 2))))  # never moved
    assert max_curvature(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])) == 0.0  # one segment


def circumcurvature(a, b, c):
    """4·area / (|ab| |bc| |ca|): curvature of the circle through three points."""
    area2 = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    return 2 * area2 / (np.linalg.norm(b - a) * np.linalg.norm(c - b) * np.linalg.norm(a - c))


coord = st.floats(-5.0, 5.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=3, max_size=3))
def test_three_points_give_the_circumcircle(pts):
    p = np.array(pts)
    sides = [np.linalg.norm(p[i] - p[(i + 1) % 3]) for i in range(3)]
    assume(min(sides) > 1e-2)
    expected = circumcurvature(*p)
    assume(expected > 1e-3)  # clearly not collinear
    _, kappa = taubin_fit(p)
    assert kappa == pytest.approx(expected, rel=1e-7)


def geometric_fit(p):
    """Independent reference: orthogonal-distance circle fit with scipy."""
    def res(c):
        return np.hypot(p[:, 0] - c[0], p[:, 1] - c[1]) - c[2]
    c0 = np.r_[p.mean(axis=0), np.std(p)]
    sol = least_squares(res, c0 + [0.1, 0.1, 0.0], xtol=1e-14, ftol=1e-14)
    return sol.x


def test_taubin_is_close_to_the_geometric_fit_on_noisy_data():
    rng = np.random.default_rng(4)
    ang = np.linspace(0.2, 1.9, 150)
    p = np.c_[1.5 + 2.0 * np.cos(ang), -1 + 2.0 * np.sin(ang)] + rng.normal(0, 0.01, (150, 2))
    centre, kappa = taubin_fit(p)
    ref = geometric_fit(p)
    np.testing.assert_allclose(centre, ref[:2], atol=2e-3)
    assert 1 / kappa == pytest.approx(ref[2], rel=1e-3)


def kasa_curvature(p):
    a = np.c_[p, np.ones(len(p))]
    d, e, f = np.linalg.lstsq(a, -(p ** 2).sum(axis=1), rcond=None)[0]
    return 1.0 / np.sqrt(d * d / 4 + e * e / 4 - f)


def test_taubin_is_less_biased_than_kasa_on_short_noisy_arcs():
    # 11 samples over 20 cm of a 1 m circle, 2 mm noise: Kåsa underestimates the radius
    rng = np.random.default_rng(11)
    ang = np.linspace(0, 0.2, 11)
    clean = np.c_[np.cos(ang), np.sin(ang)]
    noisy = clean[None] + rng.normal(0, 0.002, (4000, 11, 2))
    _, k_taubin = taubin_fit(noisy)
    k_kasa = np.array([kasa_curvature(x) for x in noisy])
    bias_taubin = abs(np.median(k_taubin) - 1.0)
    bias_kasa = abs(np.median(k_kasa) - 1.0)
    assert bias_taubin < 0.5 * bias_kasa


def random_path(seed, n=300):
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(0, 0.08, n))
    # Steps of at least 1 mm: scaled by 0.1 they stay far above STILL_EPS (1 µm, a physical
    # threshold that does not scale), which would otherwise drop a sample from one path only.
    step = rng.uniform(0.001, 0.04, n)
    return np.cumsum(np.c_[step * np.cos(heading), step * np.sin(heading)], axis=0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.floats(-np.pi, np.pi), st.floats(-100, 100), st.floats(-100, 100))
def test_rigid_motion_invariance(seed, phi, dx, dy):
    xy = random_path(seed)
    moved = rotate(xy, phi) + [dx, dy]
    s_a, k_a = window_curvatures(xy)
    s_b, k_b = window_curvatures(moved)
    assert s_a.shape == s_b.shape
    np.testing.assert_allclose(k_b, k_a, rtol=1e-6, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.1, 10.0))
def test_scaling_path_and_window_scales_curvature(seed, c):
    xy = random_path(seed)
    k_a = max_curvature(xy, 0.2)
    k_b = max_curvature(c * xy, 0.2 * c)
    assert k_b == pytest.approx(k_a / c, rel=1e-6, abs=1e-9)


def test_mask_ignores_padding():
    ang = np.linspace(0, 1, 7)
    p = np.c_[0.5 * np.cos(ang), 0.5 * np.sin(ang)]
    padded = np.concatenate([p, np.full((3, 2), np.nan)])
    mask = np.r_[np.ones(7, bool), np.zeros(3, bool)]
    _, kappa = taubin_fit(padded, mask)
    assert kappa == pytest.approx(2.0, rel=1e-10)


@pytest.mark.parametrize("bad, name", [
    (np.zeros((5, 3)), "xy"), (np.zeros(5), "xy"), (np.array([[0, 0], [np.nan, 1.0]]), "xy"),
])
def test_bad_paths_raise(bad, name):
    with pytest.raises(ValueError, match=name):
        window_curvatures(bad)


def test_bad_window_and_fit_inputs_raise():
    xy = circle_path(1.0, 1.0)
    for w in (0.0, -0.2, np.nan):
        with pytest.raises(ValueError, match="window"):
            window_curvatures(xy, w)
    with pytest.raises(ValueError, match="points"):
        taubin_fit(np.zeros((2, 2)) + [[0, 0], [1, 1]])
    with pytest.raises(ValueError, match="points"):
        taubin_fit(np.ones((4, 2)))
    with pytest.raises(ValueError, match="mask"):
        taubin_fit(np.zeros((4, 2)), np.ones(3, bool))


def test_max_curvature_is_the_largest_window_fit_exactly():
    # max_curvature fits only the windows a cheap estimate cannot rule out: its value must
    # be the largest of all windows' exact fits, bit for bit, on turns, straights, stops and
    # slow (thinned) stretches; the estimate (array or compiled) must lie within its bound.
    from nav_core.curvature import _estimates, _windows

    paths = [circle_path(0.8, 0.01, duration=8.0), circle_path(2.0, 1.0),
             np.c_[np.linspace(0, 3, 200), np.zeros(200)]]
    for seed in range(30):
        rng = np.random.default_rng(seed)
        heading = np.cumsum(rng.normal(0, rng.choice([1e-4, 0.08, 0.3]), 400))
        step = rng.uniform(0.0005, 0.04, 400) * rng.choice([0.005, 1.0], 400, p=[0.2, 0.8])
        paths.append(np.cumsum(np.c_[step * np.cos(heading), step * np.sin(heading)], axis=0)
                     + rng.uniform(-20, 20, 2))
    from nav_core import curvature_kernel
    from nav_core.curvature import _GRAM_EPS

    for xy in paths:
        _, kappa = window_curvatures(xy)
        assert max_curvature(xy) == kappa.max()
        assert max_curvature(xy, compiled=True) == kappa.max()
        w = _windows(xy, 0.2, 128)
        for est, err in (_estimates(w),
                         curvature_kernel.estimates(w.p, w.lo, w.hi, w.m, w.stride, _GRAM_EPS)):
            assert np.all(np.abs(est - kappa) <= err)
