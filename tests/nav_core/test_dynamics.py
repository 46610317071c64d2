"""Reduced dynamics, eq. (4), saturation and the unicycle pose step vs closed forms."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nav_core import Params, step_pose, step_velocity, wrap_angle

P = Params()
M, B, I = P.mass, P.torque_arm, P.inertia  # noqa: E741 (the paper's I)
free = P.replace(accel_limit=1e9, alpha_limit=1e9, v_limit=1e9, v_min=-1e9, omega_limit=1e9,
                 v_max=1.0)


def test_pure_translation_matches_closed_form():
    v, w, dt, fm = 0.2, 0.0, 0.02, 30.0  # 1.5 m/s² < accel_limit
    for _ in range(50):
        v, w = step_velocity(v, w, fm, 0.0, P, dt)
    assert w == 0.0
    assert math.isclose(v, 0.2 + fm / M * 1.0, rel_tol=1e-12)


def test_pure_rotation_matches_closed_form():
    # F_m = −m b ω² cancels the centripetal term, so v stays 0 and only ω grows.
    v, w, dt, fn = 0.0, 0.1, 0.01, 20.0
    for _ in range(100):
        v, w = step_velocity(v, w, -M * B * w * w, fn, P, dt)
    assert v == 0.0
    assert math.isclose(w, 0.1 + B * fn / (I + M * B * B) * 1.0, rel_tol=1e-12)


def test_energy_conserved_without_force_and_follows_power_with_force():
    def energy(v, w):
        return 0.5 * M * v * v + 0.5 * (I + M * B * B) * w * w

    v, w, dt = 1.0, 0.8, 1e-5
    e0 = energy(v, w)
    for _ in range(20000):  # 0.2 s
        v, w = step_velocity(v, w, 0.0, 0.0, free, dt)
    assert abs(energy(v, w) - e0) / e0 < 1e-4
    # dE/dt = v F_m + b ω F_n (the constraint terms do no work).
    v, w, fm, fn, dt = 1.0, 0.5, 10.0, -4.0, 1e-6
    v1, w1 = step_velocity(v, w, fm, fn, free, dt)
    assert math.isclose((energy(v1, w1) - energy(v, w)) / dt, v * fm + B * w * fn, rel_tol=1e-4)


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 3), st.floats(-2.52, 2.52), st.floats(-1e5, 1e5), st.floats(-1e5, 1e5),
       st.floats(1e-3, 0.1))
def test_saturation_limits_hold(v, w, fm, fn, dt):
    v1, w1 = step_velocity(v, w, fm, fn, P, dt)
    assert P.v_min <= v1 <= P.v_limit and abs(w1) <= P.omega_limit
    assert abs(v1 - v) <= P.accel_limit * dt + 1e-12
    assert abs(w1 - w) <= P.alpha_limit * dt + 1e-12


def test_no_blind_reversing_by_default():
    v, w = 0.1, 0.0
    for _ in range(100):
        v, w = step_velocity(v, w, -1e4, 0.0, P, 0.02)
    assert v == 0.0


def test_constant_command_traces_exact_circle():
    x, y, th, v, w = 1.0, 2.0, 0.3, 1.2, 0.6
    r = v / w
    cx, cy = x - r * math.sin(th), y + r * math.cos(th)
    for _ in range(400):
        x, y, th = step_pose(x, y, th, v, w, 0.05)
        assert math.isclose(math.hypot(x - cx, y - cy), r, rel_tol=1e-9)
    assert math.isclose(wrap_angle(th - (0.3 + 0.6 * 20.0)), 0.0, abs_tol=1e-9)


def test_straight_pose_step_and_wrap():
    assert np.allclose(step_pose(0, 0, math.pi / 2, 2.0, 0.0, 0.5), (0, 1.0, math.pi / 2))
    assert wrap_angle(math.pi) == math.pi and wrap_angle(-math.pi) == math.pi
    assert math.isclose(wrap_angle(3 * math.pi / 2), -math.pi / 2)
