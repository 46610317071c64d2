"""The predictive average of eq. (13)/(14) compiled (numba), for the simulator's batches.

Why it exists: ``nav_core.prediction.predicted_force`` is ~60 numpy calls per tick whatever
the number of pairs, and at the tens of trials a sweep's lockstep batch holds those calls,
not the quadrature, were its cost (the largest single item of a sweep's profile). This is
the same computation as a loop over pairs, panels and nodes, compiled once (``cache=True``)
and only when a batch first needs it, so importing nav_core does not import numba.

It gives ``predicted_force``'s numbers bit for bit (tests/nav_core/test_prediction.py):
every expression in the same order; ``math.exp`` / ``math.asinh`` are the C library's, as
numpy's are here; numpy's complex products and moduli use fused multiply-adds (its SIMD
loops: re = fma(a_r, b_r, −a_i b_i), im = fma(a_r, b_i, a_i b_r); |z| = m·√fma(r, r, 1)),
so those are written with LLVM's ``fma``; each node sum is numpy's pairwise sum over
a row and each panel sum ``np.bincount``'s running sum from 0. A call with a pair at rest
relative to the robot (|v_rel| ≤ 1e-9 m/s) is left to the numpy version. The plain laws,
eq. (10) and (11), are here too (``instantaneous``): at a few pairs per lane their numpy
calls cost more than their arithmetic as well.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import numpy as np

__all__ = ["instantaneous", "predicted"]

_TINY = float(np.finfo(float).tiny)

_COMPILE_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def _compiled():
    from numba import njit, types
    from numba.extending import intrinsic

    @intrinsic
    def fma(typingctx, x, y, z):
        def codegen(context, builder, signature, args):
            return builder.fma(*args)
        return types.float64(types.float64, types.float64, types.float64), codegen

    with _COMPILE_LOCK:
        g = globals()
        g["_fma"] = fma
        for name in ("_cabs", "_pairwise"):
            if not hasattr(g[name], "py_func"):
                g[name] = njit(cache=True)(g[name])
        return njit(cache=True)(_kernel), njit(cache=True)(_instant_kernel)


def predicted(d: np.ndarray, v_rel: np.ndarray, uses_pttc: bool, decay: bool, horizon: float,
              params, x_nodes: np.ndarray, w_nodes: np.ndarray) -> np.ndarray | None:
    """``predicted_force``'s (M, 2) result for (M, 2) pairs ``d``, ``v_rel``; None if a
    pair is at rest relative to the robot (the numpy version handles those)."""
    out = np.empty(d.shape)
    moving = _compiled()[0](np.ascontiguousarray(d, float), np.ascontiguousarray(v_rel, float),
                            uses_pttc, decay, float(horizon), float(params.beta),
                            float(params.beta_t), float(params.t_cr), float(params.alpha),
                            float(params.force_cap), np.ascontiguousarray(x_nodes, float),
                            np.ascontiguousarray(w_nodes, float), out)
    return out if moving else None


def instantaneous(d: np.ndarray, v_rel: np.ndarray, uses_pttc: bool, params) -> np.ndarray:
    """``nav_core.forces.instantaneous_force``'s (M, 2) result (eq. 10 or 11) for (M, 2)
    pairs, bit for bit."""
    out = np.empty(d.shape)
    _compiled()[1](np.ascontiguousarray(d, float), np.ascontiguousarray(v_rel, float), uses_pttc,
                   float(params.beta), float(params.beta_t), float(params.t_cr),
                   float(params.alpha), float(params.force_cap), out)
    return out


def _instant_kernel(d, v_rel, uses_pttc, beta, beta_t, t_cr, alpha, force_cap, out):
    capped = force_cap != math.inf
    for j in range(d.shape[0]):
        dx, dy = d[j, 0], d[j, 1]
        r = _cabs(dx, dy)  # forces._unit: |d| and d / max(|d|, TINY)
        rr = max(r, _TINY)
        ex, ey = dx / rr, dy / rr
        if uses_pttc:  # forces.pttc and tsfm_magnitude
            rate = dx * v_rel[j, 0] + dy * v_rel[j, 1]
            tc = (dx * dx + dy * dy) / rate if rate > 0 else math.inf
            tc = min(tc, t_cr + 750.0 * beta_t)
            mag = math.exp((t_cr - tc) * (1.0 / beta_t))
        else:  # sfm_magnitude
            mag = alpha * math.exp(r * (-1.0 / beta))
        if capped:
            mag = min(mag, force_cap)
        out[j, 0] = mag * ex
        out[j, 1] = mag * ey


def _fma(x, y, z):  # replaced by LLVM's fused multiply-add when compiled
    raise NotImplementedError


def _cabs(re, im):
    """numpy's |re + i·im| for finite values: m·√fma(r, r, 1), m the larger magnitude."""
    x = abs(re)
    y = abs(im)
    m = max(x, y)
    if m == 0.0:
        return 0.0
    r = min(x, y) / m
    return m * math.sqrt(_fma(r, r, 1.0))


def _pairwise(a, n):
    """numpy's pairwise sum of a row of ``n`` ≤ 128 values (8 accumulators, then the rest)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


def _kernel(d, v_rel, uses_pttc, decay, horizon, beta, beta_t, t_cr, alpha, force_cap, xq, wq, out):
    n_q = xq.shape[0]
    n_e = 9 if decay else 6
    edges = np.empty(n_e)
    ga = np.empty(n_q)
    gg = np.empty(n_q)
    capped = force_cap != math.inf
    for j in range(d.shape[0]):
        if not _cabs(v_rel[j, 0], v_rel[j, 1]) > 1e-9:  # prediction._STILL
            return False
    for j in range(d.shape[0]):
        dr, di, vr, vi = d[j, 0], d[j, 1], v_rel[j, 0], v_rel[j, 1]
        w = _cabs(vr, vi)
        # ê = v/|v| as numpy divides a complex by a real: (a + b·0)·(1/w)
        inv = 1.0 / w
        er = (vr + vi * 0.0) * inv
        ei = (vi - vr * 0.0) * inv
        # d·conj(ê), numpy's complex product
        nei = -ei
        a0 = _fma(dr, er, -(di * nei))
        signed_h = _fma(dr, nei, di * er)
        h = abs(signed_h)
        scale = w * beta_t if uses_pttc else beta
        floor = 1e-7 * scale
        h_nodes = h if h >= floor else floor
        a1 = a0 - w * horizon
        if decay:
            edges[6] = a0 - w
            edges[7] = a0 - 4.0 * w
            edges[8] = a0 - 16.0 * w
        if uses_pttc:
            a1 = max(a1, 0.0)
            ramp = h * min(h / scale, 1.0)
            edges[0] = a1
            edges[1] = ramp
            edges[2] = math.sqrt(ramp * h)
        else:
            edges[0] = a1
            edges[1] = -scale
            edges[2] = 0.0
        edges[3] = h
        edges[4] = scale
        edges[5] = a0
        for k in range(n_e):
            e = edges[k]
            e = e if e >= a1 else a1
            edges[k] = e if e <= a0 else a0
        for k in range(1, n_e):  # insertion sort of a few values
            e = edges[k]
            m = k - 1
            while m >= 0 and edges[m] > e:
                edges[m + 1] = edges[m]
                m -= 1
            edges[m + 1] = e
        for k in range(n_e):
            edges[k] = math.asinh(edges[k] / h_nodes)
        half_h = 0.5 * h_nodes
        h2 = h_nodes * h_nodes
        inv_w = 1.0 / w
        along = 0.0
        across = 0.0
        for p in range(n_e - 1):
            lo, hi = edges[p], edges[p + 1]
            if not hi > lo:
                continue
            half = 0.5 * (hi - lo)
            mid = 0.5 * (hi + lo)
            coeff = half / w
            if not decay:
                coeff = coeff / horizon
            for q in range(n_q):
                u = half * xq[q] + mid
                exp_u = math.exp(u)
                inv_exp_u = 1.0 / exp_u
                a = half_h * (exp_u - inv_exp_u)
                if uses_pttc:
                    tc = (a + h2 / max(a, 1e-290 * h2)) * inv_w
                    tc = min(tc, t_cr + 750.0 * beta_t)
                    mag = math.exp((t_cr - tc) * (1.0 / beta_t))
                else:
                    mag = alpha * math.exp(half_h * (exp_u + inv_exp_u) * (-1.0 / beta))
                if capped:
                    mag = min(mag, force_cap)
                g = coeff * wq[q]
                if decay:
                    g *= math.exp(-(a0 - a) / w)
                g *= mag
                ga[q] = g * a
                gg[q] = g
            along += _pairwise(ga, n_q)
            across += _pairwise(gg, n_q)
        across = across * signed_h
        # (along + i·across)·ê, numpy's complex product (1j·across is exactly (0, across))
        cr = along + (0.0 * across - 0.0)
        ci = 0.0 + (0.0 * 0.0 + across)
        out[j, 0] = _fma(cr, er, -(ci * ei))
        out[j, 1] = _fma(cr, ei, ci * er)
    return True
