"""The lockstep batch's robot step compiled (numba): the exact arcs of ``step_poses``.

Why it exists: ``nav_core.dynamics.step_poses`` and the robots' velocity the pedestrians
see are ~25 numpy calls per tick whatever the batch's size, a twentieth of a sweep's tick
at tens of trials. This is the same arithmetic as one loop over the robots, compiled once
(``cache=True``) and only when a batch of two or more first needs it.

It gives ``step_poses``' and ``wrap_angles``' numbers bit for bit (tests/nav_core/
test_lockstep.py): every expression in the same order, ``math.sin`` / ``math.cos`` are
the C library's, as numpy's are here, and fmod is exact wherever it is computed.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import numpy as np

__all__ = ["advance"]

_COMPILE_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def _compiled():
    from numba import njit  # here, not at import: numba takes a second to import

    with _COMPILE_LOCK:
        return njit(cache=True)(_advance)


def advance(robot: np.ndarray, v_cmd: np.ndarray, omega_cmd: np.ndarray,
            dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``robot`` (L, 5) rows (x, y, θ, v, ω) → the next rows (x, y, θ moved along the arc
    of (v_cmd, ω_cmd) over ``dt``, then v_cmd, ω_cmd) and what the pedestrians see of the
    rows given this tick, (L, 4): x, y and the velocity (v cos θ, v sin θ)."""
    out = np.empty(robot.shape)
    vel = np.empty((robot.shape[0], 4))
    _compiled()(np.ascontiguousarray(robot, float), np.ascontiguousarray(v_cmd, float),
                np.ascontiguousarray(omega_cmd, float), float(dt), out, vel)
    return out, vel


def _advance(robot, v_cmd, omega_cmd, dt, out, vel):
    two_pi = 2.0 * math.pi
    for b in range(robot.shape[0]):
        x, y, theta, v0 = robot[b, 0], robot[b, 1], robot[b, 2], robot[b, 3]
        vel[b, 0] = x
        vel[b, 1] = y
        vel[b, 2] = v0 * math.cos(theta)
        vel[b, 3] = v0 * math.sin(theta)
        v, omega = v_cmd[b], omega_cmd[b]
        dtheta = omega * dt
        if abs(dtheta) < 1e-9:  # step_poses' straight branch
            mid = theta + 0.5 * dtheta
            dx = v * dt * math.cos(mid)
            dy = v * dt * math.sin(mid)
        else:
            r = v / omega
            turned = theta + dtheta
            dx = r * (math.sin(turned) - math.sin(theta))
            dy = -r * (math.cos(turned) - math.cos(theta))
        # wrap_angles: CPython's math.remainder by 2π, with −π sent to π
        t = theta + dtheta
        a = abs(t)
        m = np.fmod(a, two_pi)
        c = two_pi - m
        if m < c:
            rem = m
        elif m > c:
            rem = -c
        else:
            rem = m - 2.0 * np.fmod(0.5 * (a - m), two_pi)
        wrapped = math.copysign(1.0, t) * rem
        out[b, 0] = x + dx
        out[b, 1] = y + dy
        out[b, 2] = math.pi if wrapped == -math.pi else wrapped
        out[b, 3] = v
        out[b, 4] = omega
