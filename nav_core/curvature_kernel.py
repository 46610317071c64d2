"""ρ_max's window screen compiled (numba): ``nav_core.curvature._estimates`` as one loop.

Why it exists: the screen that spares ``max_curvature`` an SVD per 20 cm window is ~25
array calls per window size and ~60 over all windows, a tenth of a simulated trial's cost
once the simulation itself was compiled. This computes the same estimate and bound per
window in one pass over the path's samples, with no padding. Its numbers are not the array
version's to the bit, and need not be: the bound is a posteriori (the estimate's own
residual, plus the Gram matrix's rounding), so a window the screen keeps is fitted
exactly, and ρ_max is the same whichever screen ran (tests/nav_core/test_curvature.py).
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import numpy as np

__all__ = ["estimates"]

_COMPILE_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def _compiled():
    from numba import njit  # here, not at import: numba takes a second to import

    with _COMPILE_LOCK:
        g = globals()
        if not hasattr(g["_smallest"], "py_func"):  # numba inlines calls to jitted functions
            g["_smallest"] = njit(cache=True)(g["_smallest"])
        return njit(cache=True)(_estimates)


def estimates(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, m: np.ndarray, stride: np.ndarray,
              gram_eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Estimated curvature and its error bound for each window (arguments as in
    ``nav_core.curvature._Windows``)."""
    est = np.empty(len(lo))
    err = np.empty(len(lo))
    _compiled()(np.ascontiguousarray(p, float), np.ascontiguousarray(lo, np.int64),
                np.ascontiguousarray(hi, np.int64), np.ascontiguousarray(m, np.int64),
                np.ascontiguousarray(stride, float), float(gram_eps), est, err)
    return est, err


def _estimates(p, lo, hi, m, stride, gram_eps, est, err):
    for j in range(lo.shape[0]):
        n = m[j]
        # the window's samples, as _Windows.samples picks them
        cx = 0.0
        cy = 0.0
        for q in range(n):
            i = min(lo[j] + np.int64(np.rint(q * stride[j])), hi[j] - 1)
            cx += p[i, 0]
            cy += p[i, 1]
        cx /= n
        cy /= n
        zsum = 0.0
        for q in range(n):
            i = min(lo[j] + np.int64(np.rint(q * stride[j])), hi[j] - 1)
            x = p[i, 0] - cx
            y = p[i, 1] - cy
            zsum += x * x + y * y
        zmean = zsum / n
        scale = 2.0 * math.sqrt(zmean)
        g00 = g01 = g02 = g11 = g12 = g22 = 0.0
        for q in range(n):
            i = min(lo[j] + np.int64(np.rint(q * stride[j])), hi[j] - 1)
            x = p[i, 0] - cx
            y = p[i, 1] - cy
            z0 = (x * x + y * y - zmean) / scale
            g00 += z0 * z0
            g01 += z0 * x
            g02 += z0 * y
            g11 += x * x
            g12 += x * y
            g22 += y * y
        est[j], err[j] = _smallest(g00, g01, g02, g11, g12, g22, scale, gram_eps)


def _smallest(g00, g01, g02, g11, g12, g22, scale, gram_eps):
    """``nav_core.curvature._smallest`` for one window."""
    a00 = g11 * g22 - g12 * g12
    a01 = g02 * g12 - g01 * g22
    a02 = g01 * g12 - g02 * g11
    a11 = g00 * g22 - g02 * g02
    a12 = g01 * g02 - g00 * g12
    a22 = g00 * g11 - g01 * g01
    d0, d1, d2 = abs(a00), abs(a11), abs(a22)
    if d0 >= d1 and d0 >= d2:
        v0, v1, v2 = a00, a01, a02
    elif d1 >= d2:
        v0, v1, v2 = a01, a11, a12
    else:
        v0, v1, v2 = a02, a12, a22
    for _ in range(2):
        norm = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if not norm > 0.0:
            return math.nan, math.inf
        v0, v1, v2 = v0 / norm, v1 / norm, v2 / norm
        v0, v1, v2 = (a00 * v0 + a01 * v1 + a02 * v2, a01 * v0 + a11 * v1 + a12 * v2,
                      a02 * v0 + a12 * v1 + a22 * v2)
    norm = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if not norm > 0.0 or not scale > 0.0:
        return math.nan, math.inf
    v0, v1, v2 = v0 / norm, v1 / norm, v2 / norm
    gv0 = g00 * v0 + g01 * v1 + g02 * v2
    gv1 = g01 * v0 + g11 * v1 + g12 * v2
    gv2 = g02 * v0 + g12 * v1 + g22 * v2
    rho = v0 * gv0 + v1 * gv1 + v2 * gv2
    r0, r1, r2 = gv0 - rho * v0, gv1 - rho * v1, gv2 - rho * v2
    residual = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    trace = g00 + g11 + g22
    s1 = trace - rho
    p = a00 + a11 + a22 - rho * s1
    lam2 = 2.0 * p / (s1 + math.sqrt(max(s1 * s1 - 4.0 * p, 0.0)))
    gap = 0.5 * (lam2 - rho)
    est = 2.0 * abs(v0) / scale
    if not (gap > 0.0 and math.isfinite(est)):
        return est, math.inf
    angle = (residual + gram_eps * trace) / gap
    return est, 3.0 * angle / scale + gram_eps * est
