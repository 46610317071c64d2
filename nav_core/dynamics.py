"""Reduced nonholonomic dynamics, eq. (4), and the base's saturation.

    m v̇ − m b ω² = F_m
    (I + m b²) ω̇ + m b ω v = b F_n

The virtual force can exceed 10³ N on a 20 kg virtual mass (TSFM near a
pedestrian), so unsaturated integration at 50 Hz is meaningless: like the Scout
Mini's own controller, accelerations are clipped to ``accel_limit`` /
``alpha_limit`` and velocities to ``[v_min, v_limit]`` / ``±omega_limit``.
"""

from __future__ import annotations

import math

import numpy as np

from nav_core.params import Params


def accelerations(v: float, omega: float, f_m: float, f_n: float,
                  params: Params) -> tuple[float, float]:
    """(v̇ [m/s²], ω̇ [rad/s²]) of eq. (4) before saturation."""
    m, b = params.mass, params.torque_arm
    v_dot = (f_m + m * b * omega * omega) / m
    omega_dot = (b * f_n - m * b * omega * v) / (params.inertia + m * b * b)
    return v_dot, omega_dot


def step_velocity(v: float, omega: float, f_m: float, f_n: float,
                  params: Params, dt: float) -> tuple[float, float]:
    """One explicit Euler step of eq. (4) with acceleration and velocity limits.

    ``v`` [m/s], ``omega`` [rad/s] the current velocity; ``f_m``, ``f_n`` [N] the
    force along and normal to the heading; ``dt`` [s]. Returns the saturated
    ``(v, omega)`` command. Floats give floats; equal-shaped arrays (a batch of
    robots) give arrays.
    """
    if not dt > 0:
        raise ValueError(f"dt: must be > 0, got {dt!r}")
    v_dot, omega_dot = accelerations(v, omega, f_m, f_n, params)
    v_dot = _clip(v_dot, -params.accel_limit, params.accel_limit)
    omega_dot = _clip(omega_dot, -params.alpha_limit, params.alpha_limit)
    v_new = _clip(v + v_dot * dt, params.v_min, params.v_limit)
    omega_new = _clip(omega + omega_dot * dt, -params.omega_limit, params.omega_limit)
    if isinstance(v_new, float) or np.ndim(v_new) == 0:
        return float(v_new), float(omega_new)
    return v_new, omega_new


def _clip(x, lo: float, hi: float):
    if isinstance(x, float):  # one robot, in the control loop: comparisons (NaN passes, as in numpy)
        return lo if x < lo else hi if x > hi else x
    # np.clip's wrappers cost ~10 us a call; two ufuncs do the same for lo <= hi.
    return np.minimum(np.maximum(x, lo), hi)


def wrap_angle(theta: float) -> float:
    """Wrap an angle [rad] to (−π, π]."""
    wrapped = math.remainder(theta, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def step_pose(x: float, y: float, theta: float, v: float, omega: float,
              dt: float) -> tuple[float, float, float]:
    """Exact unicycle motion over ``dt`` [s] at constant ``v`` [m/s], ``omega`` [rad/s].

    Follows the arc of radius v/ω (a straight segment when ω ≈ 0), so a constant
    command traces a true circle however coarse ``dt`` is.
    """
    dtheta = omega * dt
    if abs(dtheta) < 1e-9:
        # Second-order expansion of the arc; exact to O(dθ²) at tiny turn rates.
        mid = theta + 0.5 * dtheta
        dx, dy = v * dt * math.cos(mid), v * dt * math.sin(mid)
    else:
        r = v / omega
        dx = r * (math.sin(theta + dtheta) - math.sin(theta))
        dy = -r * (math.cos(theta + dtheta) - math.cos(theta))
    return x + dx, y + dy, wrap_angle(theta + dtheta)


def wrap_angles(theta: np.ndarray) -> np.ndarray:
    """``wrap_angle`` elementwise, bit for bit: CPython's ``math.remainder`` (IEEE
    remainder by 2π, from ``fmod``), with −π sent to π."""
    two_pi = 2.0 * math.pi
    a = np.abs(theta)
    m = np.fmod(a, two_pi)
    c = two_pi - m
    r = np.where(m < c, m, np.where(m > c, -c, m - 2.0 * np.fmod(0.5 * (a - m), two_pi)))
    wrapped = np.copysign(1.0, theta) * r
    return np.where(wrapped == -math.pi, math.pi, wrapped)


def step_poses(x: np.ndarray, y: np.ndarray, theta: np.ndarray, v: np.ndarray,
               omega: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``step_pose`` for B robots at once ((B,) arrays), bit for bit the same arcs."""
    dtheta = omega * dt
    mid = theta + 0.5 * dtheta
    with np.errstate(divide="ignore", invalid="ignore"):  # ω = 0 takes the straight branch
        r = v / omega
        turned = theta + dtheta
        arc_x = r * (np.sin(turned) - np.sin(theta))
        arc_y = -r * (np.cos(turned) - np.cos(theta))
    straight = np.abs(dtheta) < 1e-9
    dx = np.where(straight, v * dt * np.cos(mid), arc_x)
    dy = np.where(straight, v * dt * np.sin(mid), arc_y)
    return x + dx, y + dy, wrap_angles(theta + dtheta)
