"""Objective trial metrics (paper §V-B) against closed forms and hand computations."""

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from nav_core.metrics import TrialMetrics, trial_metrics

FIELDS = {"T_p", "v_vic", "D_min", "D_lat", "rho_max", "path_length", "duration",
          "min_wall_clearance", "time_in_personal_zone", "passed", "t_pass"}


def head_on(vr=1.2, u=1.3, h=0.8, x0=8.5, dt=0.02, duration=8.0):
    """Robot along +x at speed vr from the origin; pedestrian on y = h from x0 walking at -u."""
    t = np.arange(0.0, duration, dt)
    robot = np.c_[vr * t, np.zeros_like(t)]
    ped = np.c_[x0 - u * t, np.full_like(t, h)]
    pvel = np.tile([-u, 0.0], (t.size, 1))
    return dict(t=t, robot_xy=robot, robot_theta=np.zeros_like(t), robot_v=np.full_like(t, vr),
                ped_xy=ped, ped_vel=pvel, start=[0.0, 0.0], goal=[10.0, 0.0])


# ---------------------------------------------------------------- a constructed pass


def test_head_on_pass_closed_forms():
    vr, u, h, x0 = 1.2, 1.3, 0.8, 8.5
    w = vr + u  # closing speed
    sc = head_on(vr, u, h, x0)
    m = trial_metrics(**sc)
    # the gap a(t) = x0 - w t reaches a = h at t = 3.08 s, a sample: t_c = (a² + h²)/(a w) = 2h/w
    assert m.T_p == pytest.approx(2 * h / w, rel=1e-9)
    assert m.passed and m.t_pass == pytest.approx(x0 / w, rel=1e-12)
    assert m.D_lat == pytest.approx(h, rel=1e-12)
    assert m.D_min == pytest.approx(h, rel=1e-12)
    assert m.v_vic == pytest.approx(vr, rel=1e-12)
    # |a| < sqrt(R² - h²) for a time 2 sqrt(R² - h²)/w
    assert m.time_in_personal_zone == pytest.approx(2 * math.sqrt(1.2**2 - h**2) / w, rel=1e-12)
    assert m.path_length == pytest.approx(vr * sc["t"][-1], rel=1e-12)
    assert m.duration == pytest.approx(sc["t"][-1], rel=1e-12)
    assert m.rho_max == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(m.min_wall_clearance)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.2, 2.0), st.floats(0.3, 2.0), st.floats(0.3, 2.0), st.floats(6.0, 9.0),
       st.sampled_from([0.02, 0.05, 0.1]))
def test_sampled_T_p_brackets_the_continuous_minimum(vr, u, h, x0, dt):
    w = vr + u
    m = trial_metrics(**head_on(vr, u, h, x0, dt=dt, duration=(x0 + 3.0) / w))  # passes
    assert m.passed
    # t_c(a) - 2h/w = (a - h)²/(a w), and the nearest sample has |a - h| <= w dt / 2
    gap = w * dt / 2
    assert 2 * h / w - 1e-12 <= m.T_p <= 2 * h / w + gap**2 / ((h - gap) * w) + 1e-12
    assert m.D_min == pytest.approx(h, rel=1e-9)
    assert m.D_lat == pytest.approx(h, rel=1e-9)


def test_coarse_sampling_is_interpolated():
    h, w = 0.8, 2.5
    sc = head_on(h=h, x0=8.0, dt=0.5)  # pass at 3.2 s, between the samples 3.0 s and 3.5 s
    m = trial_metrics(**sc)
    sampled_min = np.linalg.norm(sc["robot_xy"] - sc["ped_xy"], axis=1).min()
    assert sampled_min > h + 0.1  # so the next line tests the interpolation
    assert m.D_min == pytest.approx(h, rel=1e-12)
    assert m.D_lat == pytest.approx(h, rel=1e-12)
    assert m.t_pass == pytest.approx(8.0 / w, rel=1e-12)
    assert m.time_in_personal_zone == pytest.approx(2 * math.sqrt(1.44 - h * h) / w, rel=1e-12)
    assert m.v_vic == pytest.approx(1.2, rel=1e-12)


def test_no_time_in_zone_when_passing_wide():
    m = trial_metrics(**head_on(h=1.5))
    assert m.time_in_personal_zone == 0.0 and m.D_min == pytest.approx(1.5)


def test_dlat_differs_from_dmin_on_an_oblique_path():
    # robot on y = 0.1 x; static pedestrian at (5, 1.5): level with it when x = 5
    t = np.arange(0, 10, 0.02)
    x = 1.0 * t
    robot = np.c_[x, 0.1 * x]
    sc = dict(t=t, robot_xy=robot, robot_theta=np.full_like(t, math.atan(0.1)),
              robot_v=np.full_like(t, math.hypot(1, 0.1)), ped_xy=np.tile([5.0, 1.5], (t.size, 1)),
              ped_vel=np.zeros((t.size, 2)), start=[0, 0], goal=[10, 0])
    m = trial_metrics(**sc)
    assert m.t_pass == pytest.approx(5.0, rel=1e-9)
    assert m.D_lat == pytest.approx(1.0, rel=1e-9)
    assert m.D_min == pytest.approx(1.0 / math.sqrt(1.01), rel=1e-9)  # point-line distance


def test_v_vic_with_accelerating_robot_against_quad():
    # static pedestrian at (X, h); robot x(t) = v0 t + a t²/2 along the axis
    v0, acc, X, h, V = 0.4, 0.3, 9.0, 1.0, 5.0
    t = np.arange(0.0, 12.0, 0.02)
    x = v0 * t + 0.5 * acc * t**2
    sc = dict(t=t, robot_xy=np.c_[x, np.zeros_like(t)], robot_theta=np.zeros_like(t),
              robot_v=v0 + acc * t, ped_xy=np.tile([X, h], (t.size, 1)),
              ped_vel=np.zeros((t.size, 2)), start=[0, 0], goal=[20, 0])
    m = trial_metrics(**sc)

    def time_at(xq):
        return (-v0 + math.sqrt(v0**2 + 2 * acc * xq)) / acc

    t_enter, t_pass = time_at(X - math.sqrt(V**2 - h**2)), time_at(X)
    expected = quad(lambda s: v0 + acc * s, t_enter, t_pass)[0] / (t_pass - t_enter)
    assert m.t_pass == pytest.approx(t_pass, abs=1e-4)
    assert m.v_vic == pytest.approx(expected, rel=1e-4)
    assert m.D_lat == pytest.approx(h, rel=1e-6)
    # T_p: static pedestrian, t_c = (a² + h²)/(a v) with a = X - x, evaluated at the samples
    a = X - x
    ahead = a > 0
    assert m.T_p == pytest.approx(np.min((a[ahead]**2 + h**2) / (a[ahead] * sc["robot_v"][ahead])))


def test_receding_and_reversing_pedestrian():
    sc = head_on()
    sc["ped_xy"] = np.c_[20 + 1.0 * sc["t"], np.full_like(sc["t"], 0.8)]  # ahead, walking away faster
    sc["ped_vel"] = np.tile([1.5, 0.0], (sc["t"].size, 1))
    m = trial_metrics(**sc)
    assert math.isinf(m.T_p) and m.T_p > 0
    assert not m.passed and math.isnan(m.t_pass) and math.isnan(m.D_lat)
    assert math.isnan(m.v_vic)  # never within 5 m


def test_passing_direction_matters():
    t = np.arange(0, 6, 0.02)
    sc = head_on()
    sc.update(t=t, robot_xy=np.c_[1.0 * t, 0 * t], robot_theta=0 * t, robot_v=np.full_like(t, 1.0))
    # overtaken from behind: the pedestrian goes from behind to ahead, the robot never passes it
    sc.update(ped_xy=np.c_[-2 + 2.0 * t, np.full_like(t, 0.7)], ped_vel=np.tile([2.0, 0], (t.size, 1)))
    m = trial_metrics(**sc)
    assert not m.passed and math.isnan(m.D_lat)
    assert m.D_min == pytest.approx(0.7, rel=1e-9)
    # the robot overtakes a slower pedestrian walking the same way: a pass at x0 / (v - u)
    sc.update(ped_xy=np.c_[1.5 + 0.5 * t, np.full_like(t, 0.7)], ped_vel=np.tile([0.5, 0], (t.size, 1)))
    m = trial_metrics(**sc)
    assert m.passed and m.t_pass == pytest.approx(3.0, rel=1e-9)
    assert m.D_lat == pytest.approx(0.7, rel=1e-9)


def test_v_vic_without_pass_runs_to_the_end():
    # pedestrian standing 3 m ahead, robot stops in front of it: never passes
    t = np.arange(0, 4, 0.02)
    v = np.clip(1.0 - 0.5 * t, 0, None)
    x = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    sc = dict(t=t, robot_xy=np.c_[x, 0 * t], robot_theta=0 * t, robot_v=v,
              ped_xy=np.tile([3.0, 0.0], (t.size, 1)), ped_vel=np.zeros((t.size, 2)),
              start=[0, 0], goal=[10, 0])
    m = trial_metrics(**sc)
    assert not m.passed
    assert m.v_vic == pytest.approx(x[-1] / t[-1], rel=1e-9)  # within 5 m from t = 0
    assert m.D_min == pytest.approx(3.0 - x[-1], rel=1e-9)


# ---------------------------------------------------------------- several pedestrians, NaN


def two_pedestrians(h0=2.0, h1=-0.5, x0=(8.5, 7.0), u=(1.3, 0.8), vr=1.2, dt=0.02):
    t = np.arange(0.0, 10.0, dt)
    ped = np.stack([np.c_[x0[j] - u[j] * t, np.full_like(t, (h0, h1)[j])] for j in range(2)], 1)
    vel = np.stack([np.tile([-u[j], 0.0], (t.size, 1)) for j in range(2)], 1)
    return dict(t=t, robot_xy=np.c_[vr * t, 0 * t], robot_theta=0 * t, robot_v=np.full_like(t, vr),
                ped_xy=ped, ped_vel=vel, start=[0, 0], goal=[10, 0])


def test_several_pedestrians_nearest_and_primary():
    sc = two_pedestrians()
    m = trial_metrics(**sc)
    assert m.D_min == pytest.approx(0.5, rel=1e-9)  # pedestrian 1
    assert m.D_lat == pytest.approx(2.0, rel=1e-9)  # pedestrian 0, the primary
    assert m.t_pass == pytest.approx(8.5 / 2.5, rel=1e-12)
    w1 = 1.2 + 0.8
    gap = w1 * 0.02 / 2  # see test_sampled_T_p_brackets_the_continuous_minimum
    assert 2 * 0.5 / w1 - 1e-12 <= m.T_p <= 2 * 0.5 / w1 + gap**2 / ((0.5 - gap) * w1)
    assert m.time_in_personal_zone == pytest.approx(2 * math.sqrt(1.44 - 0.25) / w1, rel=1e-12)


@pytest.mark.parametrize("x1", [7.0, 8.0, 12.0])
def test_personal_zone_time_is_a_union_over_pedestrians(x1):
    sc = two_pedestrians(h0=0.9, h1=-0.6, x0=(8.5, x1), u=(1.3, 1.3))
    w = 2.5
    intervals = [(xc / w - math.sqrt(1.44 - hh**2) / w, xc / w + math.sqrt(1.44 - hh**2) / w)
                 for xc, hh in ((8.5, 0.9), (x1, 0.6))]
    (a0, b0), (a1, b1) = sorted(intervals)
    union = (b0 - a0) + (b1 - a1) - max(0.0, min(b0, b1) - a1)
    m = trial_metrics(**sc)
    assert m.time_in_personal_zone == pytest.approx(union, rel=1e-12)


def test_only_other_pedestrian_passes():
    sc = two_pedestrians(x0=(30.0, 7.0))  # the primary is still far ahead at the end
    m = trial_metrics(**sc)
    assert not m.passed and math.isnan(m.D_lat)
    assert m.D_min == pytest.approx(0.5, rel=1e-9)


def test_nan_gap_across_the_passing_moment_is_bridged():
    sc = head_on(dt=0.02)
    full = trial_metrics(**sc)
    gap = (sc["t"] > 2.9) & (sc["t"] < 3.9)  # pass at 3.4 s and the T_p sample at 3.08 s inside
    sc["ped_xy"] = sc["ped_xy"].copy()
    sc["ped_vel"] = sc["ped_vel"].copy()
    sc["ped_xy"][gap] = np.nan
    sc["ped_vel"][gap] = np.nan
    m = trial_metrics(**sc)
    assert m.t_pass == pytest.approx(full.t_pass, rel=1e-12)
    assert m.D_lat == pytest.approx(0.8, rel=1e-12)
    assert m.D_min == pytest.approx(0.8, rel=1e-12)
    assert m.time_in_personal_zone == pytest.approx(full.time_in_personal_zone, rel=1e-12)
    # T_p only from observed ticks: the last one before the gap, gap a = 8.5 - 2.5 t
    t_obs = sc["t"][~gap]
    a = 8.5 - 2.5 * t_obs
    a = a[a > 0]
    assert m.T_p == pytest.approx(np.min((a**2 + 0.64) / (2.5 * a)), rel=1e-12)
    assert m.T_p > full.T_p + 1e-3


def test_first_sighting_starts_the_vicinity():
    # robot slows linearly; the pedestrian is first seen at t = 2 s, already within 5 m
    sc = head_on()
    t = sc["t"]
    sc["robot_v"] = 1.5 - 0.1 * t
    sc["robot_xy"] = np.c_[1.5 * t - 0.05 * t**2, 0 * t]
    sc["ped_xy"] = np.c_[6.0 - 0.5 * t, np.full_like(t, 0.8)]
    sc["ped_vel"] = np.tile([-0.5, 0.0], (t.size, 1))
    unseen = t < 2.0 - 1e-9
    sc["ped_xy"][unseen] = np.nan
    m = trial_metrics(**sc)
    # passing: 1.5 t - 0.05 t² = 6 - 0.5 t
    t_pass = (2.0 - math.sqrt(4.0 - 4 * 0.05 * 6.0)) / (2 * 0.05)
    assert m.t_pass == pytest.approx(t_pass, abs=1e-5)
    expected = quad(lambda s: 1.5 - 0.1 * s, 2.0, t_pass)[0] / (t_pass - 2.0)
    assert m.v_vic == pytest.approx(expected, rel=1e-6)


def test_nan_only_in_velocity_affects_only_T_p():
    sc = head_on()
    sc["ped_vel"] = sc["ped_vel"].copy()
    sc["ped_vel"][150:160] = np.nan  # includes the T_p sample at t = 3.08 s (index 154)
    m, full = trial_metrics(**sc), trial_metrics(**head_on())
    assert m.T_p > full.T_p
    assert (m.D_min, m.D_lat, m.t_pass) == (full.D_min, full.D_lat, full.t_pass)


@pytest.mark.parametrize("n_ped", [0, 1, 3])
def test_pedestrians_never_seen(n_ped):
    sc = head_on()
    sc["ped_xy"] = np.full((sc["t"].size, n_ped, 2), np.nan)
    sc["ped_vel"] = np.full((sc["t"].size, n_ped, 2), np.nan)
    m = trial_metrics(**sc)
    assert math.isinf(m.T_p) and math.isnan(m.D_min) and math.isnan(m.v_vic)
    assert not m.passed and math.isnan(m.D_lat) and m.time_in_personal_zone == 0.0
    assert m.path_length == pytest.approx(1.2 * sc["t"][-1])


# ---------------------------------------------------------------- walls


def test_wall_clearance_by_hand():
    sc = head_on()
    sc["robot_xy"] = sc["robot_xy"] + [0.0, 0.3]
    walls = [[[-1, 2], [20, 2]], [[-1, -1.5], [20, -1.5]]]
    assert trial_metrics(**sc, walls=walls).min_wall_clearance == pytest.approx(1.7)
    # a wall stub pointing at the path: its end point (5, 1.3) is 1 m from the path y = 0.3
    stub = [[[5, 1.3], [5, 3]]]
    assert trial_metrics(**sc, walls=stub).min_wall_clearance == pytest.approx(1.0)
    assert trial_metrics(**sc, walls=[[0, 5], [1, 5]]).min_wall_clearance == pytest.approx(4.7)
    assert math.isnan(trial_metrics(**sc, walls=np.zeros((0, 2, 2))).min_wall_clearance)


def test_wall_clearance_between_coarse_samples():
    sc = head_on(dt=1.0)  # samples at x = 0, 1.2, 2.4, ...
    # end point (3, 0.5) lies 0.5 above the path, 0.6 m from the nearest sample in x
    m = trial_metrics(**sc, walls=[[[3, 0.5], [3, 4]]])
    assert m.min_wall_clearance == pytest.approx(0.5, rel=1e-12)
    # a wall crossing the path between two samples
    assert trial_metrics(**sc, walls=[[[3, -1], [3.1, 1]]]).min_wall_clearance == 0.0


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31))
def test_wall_clearance_matches_dense_brute_force(seed):
    rng = np.random.default_rng(seed)
    sc = head_on(dt=0.5)
    sc["robot_xy"] = sc["robot_xy"] + rng.normal(0, 0.3, sc["robot_xy"].shape)
    walls = rng.uniform(-2, 12, (3, 2, 2))
    m = trial_metrics(**sc, walls=walls)
    lam = np.linspace(0, 1, 201)
    dense = (sc["robot_xy"][:-1, None] * (1 - lam)[:, None]
             + sc["robot_xy"][1:, None] * lam[:, None]).reshape(-1, 2)
    mu = np.linspace(0, 1, 201)
    wall_pts = (walls[:, None, 0] * (1 - mu)[:, None] + walls[:, None, 1] * mu[:, None]).reshape(-1, 2)
    brute = np.min(np.linalg.norm(dense[:, None] - wall_pts[None], axis=-1))
    # the brute-force grids overestimate by at most half a grid step on each side
    step = (np.max(np.linalg.norm(np.diff(sc["robot_xy"], axis=0), axis=1))
            + np.max(np.linalg.norm(walls[:, 1] - walls[:, 0], axis=1))) / 200
    assert m.min_wall_clearance <= brute + 1e-12
    assert m.min_wall_clearance >= brute - step


# ---------------------------------------------------------------- invariances


def rotate(v, phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.asarray(v, float) @ np.array([[c, s], [-s, c]])


def random_trial(seed, n=250):
    rng = np.random.default_rng(seed)
    dt = rng.uniform(0.01, 0.1, n)
    t = np.concatenate([[0.0], np.cumsum(dt[1:])])
    theta = np.cumsum(rng.normal(0, 0.05, n))
    v = np.abs(1.0 + rng.normal(0, 0.3, n))
    step = np.c_[np.cos(theta), np.sin(theta)] * (v * dt)[:, None]
    robot = np.cumsum(step, axis=0)
    ped = np.array([8.0, rng.uniform(-2, 2)]) + np.cumsum(
        np.c_[-rng.uniform(0.5, 1.5, n), rng.normal(0, 0.02, n)] * dt[:, None], axis=0)
    pvel = np.gradient(ped, t, axis=0)
    ped2 = ped + [rng.uniform(-3, 3), rng.uniform(-3, 3)]
    return dict(t=t, robot_xy=robot, robot_theta=theta, robot_v=v,
                ped_xy=np.stack([ped, ped2], 1), ped_vel=np.stack([pvel, pvel], 1),
                start=[0.0, 0.0], goal=[10.0, 0.0]), rng.uniform(-3, 12, (4, 2, 2))


def well_posed(sc):
    """Exclude trials whose passing coordinate is within rounding of 0 at some sample."""
    s = (sc["ped_xy"][:, 0] - sc["robot_xy"]) @ np.array([1.0, 0.0])
    return np.min(np.abs(s)) > 1e-7


def assert_same(a: TrialMetrics, b: TrialMetrics, names, rel=1e-7, abs_=1e-9):
    for k in names:
        x, y = getattr(a, k), getattr(b, k)
        if isinstance(x, float) and math.isnan(x):
            assert math.isnan(y), k
        else:
            assert y == pytest.approx(x, rel=rel, abs=abs_), k


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.floats(-math.pi, math.pi), st.floats(-50, 50), st.floats(-50, 50))
def test_rigid_motion_invariance(seed, phi, dx, dy):
    sc, walls = random_trial(seed)
    assume(well_posed(sc))
    a = trial_metrics(**sc, walls=walls)
    off = np.array([dx, dy])
    moved = dict(sc, robot_xy=rotate(sc["robot_xy"], phi) + off, robot_theta=sc["robot_theta"] + phi,
                 ped_xy=rotate(sc["ped_xy"], phi) + off, ped_vel=rotate(sc["ped_vel"], phi),
                 start=rotate(sc["start"], phi) + off, goal=rotate(sc["goal"], phi) + off)
    b = trial_metrics(**moved, walls=rotate(walls, phi) + off)
    assert a.passed == b.passed
    assert_same(a, b, FIELDS - {"passed"}, rel=1e-6, abs_=1e-7)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 2**31))
def test_geometric_metrics_ignore_the_time_parametrisation(seed, seed_t):
    sc, walls = random_trial(seed)
    a = trial_metrics(**sc, walls=walls)
    new_t = np.cumsum(np.random.default_rng(seed_t).uniform(0.001, 1.0, sc["t"].size))
    b = trial_metrics(**dict(sc, t=new_t), walls=walls)
    assert a.passed == b.passed
    assert_same(a, b, ["D_min", "D_lat", "rho_max", "path_length", "min_wall_clearance"],
                rel=1e-12, abs_=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.1, 10.0), st.floats(-100.0, 100.0))
def test_affine_time_change_scales_rates(seed, c, t0):
    """t -> c t + t0 with all velocities divided by c: same motion, played c times slower."""
    sc, walls = random_trial(seed)
    a = trial_metrics(**sc, walls=walls)
    slow = dict(sc, t=c * sc["t"] + t0, robot_v=sc["robot_v"] / c, ped_vel=sc["ped_vel"] / c)
    b = trial_metrics(**slow, walls=walls)
    tol = dict(rel=1e-9, abs=1e-9)
    assert b.T_p == pytest.approx(c * a.T_p, **tol)
    assert b.duration == pytest.approx(c * a.duration, **tol)
    assert b.time_in_personal_zone == pytest.approx(c * a.time_in_personal_zone, **tol)
    assert a.passed == b.passed
    if a.passed:
        assert b.t_pass == pytest.approx(c * a.t_pass + t0, **tol)
    if math.isnan(a.v_vic):
        assert math.isnan(b.v_vic)
    else:
        assert b.v_vic == pytest.approx(a.v_vic / c, **tol)
    assert_same(a, b, ["D_min", "D_lat", "rho_max", "path_length"], rel=1e-12, abs_=1e-12)


# ---------------------------------------------------------------- output and input checking


def test_as_dict_is_json_friendly():
    d = trial_metrics(**head_on(h=0.8, x0=30.0)).as_dict()  # no pass: nan fields
    assert set(d) == FIELDS
    assert isinstance(d["passed"], bool)
    assert all(type(v) is float for k, v in d.items() if k != "passed")
    back = json.loads(json.dumps(d))
    assert math.isnan(back["D_lat"]) and back["passed"] is False
    with pytest.raises(dataclasses.FrozenInstanceError):
        trial_metrics(**head_on()).T_p = 1.0  # frozen


def _mutate(name, value):
    sc = head_on(dt=0.5)
    sc[name] = value(sc)
    return sc


BAD = [
    ("t", lambda s: s["t"][:, None]),
    ("t", lambda s: s["t"][::-1]),
    ("t", lambda s: np.zeros(s["t"].size)),
    ("t", lambda s: np.r_[s["t"][:-1], np.nan]),
    ("robot_xy", lambda s: s["robot_xy"][:-1]),
    ("robot_xy", lambda s: s["robot_xy"][:, :1]),
    ("robot_xy", lambda s: np.where(s["robot_xy"] > 3, np.nan, s["robot_xy"])),
    ("robot_theta", lambda s: s["robot_theta"][:-1]),
    ("robot_v", lambda s: s["robot_v"][:, None]),
    ("robot_v", lambda s: np.full_like(s["robot_v"], np.inf)),
    ("ped_xy", lambda s: s["ped_xy"][:-1]),
    ("ped_xy", lambda s: np.zeros((s["t"].size, 3))),
    ("ped_xy", lambda s: np.zeros((s["t"].size, 2, 3))),
    ("ped_vel", lambda s: np.zeros((s["t"].size, 2, 2))),
    ("start", lambda s: [0.0, 0.0, 0.0]),
    ("goal", lambda s: [0.0, 0.0]),
    ("goal", lambda s: [np.nan, 1.0]),
]


@pytest.mark.parametrize("name, value", BAD)
def test_bad_inputs_name_the_argument(name, value):
    with pytest.raises(ValueError, match=name):
        trial_metrics(**_mutate(name, value))


@pytest.mark.parametrize("kw, value", [("walls", np.zeros((2, 3))), ("walls", [[[0, 0], [1, np.nan]]]),
                                       ("vicinity", 0.0), ("personal_zone", -1.0),
                                       ("curvature_window", np.nan)])
def test_bad_options_name_the_argument(kw, value):
    with pytest.raises(ValueError, match=kw):
        trial_metrics(**head_on(dt=0.5), **{kw: value})


def test_single_sample_is_rejected():
    sc = head_on()
    one = {k: (v[:1] if isinstance(v, np.ndarray) else v) for k, v in sc.items()}
    with pytest.raises(ValueError, match="t"):
        trial_metrics(**one)


def test_wall_clearance_screened_is_the_minimum_over_all_step_wall_pairs_bit_for_bit():
    # Only the pairs a bound cannot rule out get the exact distance; the result must be the
    # all-pairs minimum, on wandering and straight paths, crossing walls and point walls.
    from nav_core.metrics import _segment_segment_distance, _wall_clearance

    rng = np.random.default_rng(5)
    for trial in range(120):
        n = int(rng.integers(2, 300))
        xy = np.cumsum(rng.normal(0, rng.choice([0.01, 0.3]), (n, 2)), axis=0)
        walls = rng.uniform(-3, 3, (int(rng.integers(1, 6)), 2, 2))
        if trial % 10 == 0:
            walls[0, 1] = walls[0, 0]
        every = _segment_segment_distance(xy[:-1, None, :], xy[1:, None, :], walls[None, :, 0, :],
                                          walls[None, :, 1, :])
        assert _wall_clearance(xy, walls) == every.min()
