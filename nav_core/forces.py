"""Force laws of the four navigators (paper §III) and projected time-to-collision.

Every function broadcasts over leading axes: ``d`` of shape (N, 2) gives (N,)
or (N, 2) results, (G, N, 2) gives (G, N) / (G, N, 2), so a whole grid of robot
positions is one call.

Sign conventions (docs/model.md, "Navigators"): ``d = p_robot − p_ped`` points from the
pedestrian to the robot, ``v_rel = u_ped − v_robot``; ``d · v_rel > 0`` means approaching.
"""

from __future__ import annotations

import numpy as np

from nav_core.params import Params, Variant

# The smallest normal float: x / max(y, TINY) is x / y for y ≥ TINY and 0 where x = y = 0
# (a zero vector over its length), without np.divide(where=)'s cost or a warning.
TINY = np.finfo(float).tiny


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # Spelled out for 2-vectors: einsum's dispatch costs more than the arithmetic at N ≤ 10.
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _unit(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(|d|, d/|d|); the unit vector is 0 where |d| = 0 (no defined direction)."""
    # The complex modulus: scaled like hypot (sqrt(d·d) would underflow to 0 below
    # |d| ~ 1e-162), within ~1.5 ulp of it, and several times faster than np.hypot here.
    r = np.abs(as_complex(d))
    return r, d / np.maximum(r, TINY)[..., None]


def pttc(d: np.ndarray, v_rel: np.ndarray) -> np.ndarray:
    """Projected time-to-collision t_c = |d|² / (d · v_rel), eq. (5) [s].

    ``d`` (N, 2) pedestrian→robot [m]; ``v_rel`` (N, 2) = u_ped − v_robot [m/s].
    Returns (N,); +inf where the pair is not approaching (d · v_rel ≤ 0), since the
    formula would otherwise give negative or exploding times for receding pairs.
    """
    d = np.asarray(d, dtype=float)
    v_rel = np.asarray(v_rel, dtype=float)
    rate = _dot(d, v_rel)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.where(rate > 0, _dot(d, d) / rate, np.inf)


def sfm_magnitude(r: np.ndarray, params: Params) -> np.ndarray:
    """|f_soc| of SFM, α exp(−r/β), eq. (10) [N], capped at ``params.force_cap``."""
    return _capped(params.alpha * np.exp(r * (-1.0 / params.beta)), params)


def tsfm_magnitude(tc: np.ndarray, params: Params) -> np.ndarray:
    """|f_soc| of TSFM, exp(−(t_c − T_cr)/β_T), eq. (11) [N], capped at ``force_cap``.

    0 for t_c = +inf (receding); peaks at exp(T_cr/β_T) ≈ 2.7·10⁵ N as t_c → 0.
    """
    # t_c ≈ 1e308 for grazing pairs would overflow the exponent; e^{−750} is already 0.
    tc = np.minimum(tc, params.t_cr + 750.0 * params.beta_t)
    return _capped(np.exp((params.t_cr - tc) * (1.0 / params.beta_t)), params)


def _capped(magnitude: np.ndarray, params: Params) -> np.ndarray:
    # The default cap is +inf: skipping it saves a pass over the predictive average's nodes.
    return magnitude if params.force_cap == np.inf else np.minimum(magnitude, params.force_cap)


def sfm_force(d: np.ndarray, params: Params) -> np.ndarray:
    """SFM social force α exp(−|d|/β) e_j, eq. (10) [N]; ``d`` (..., 2) [m]."""
    r, e = _unit(np.asarray(d, dtype=float))
    return sfm_magnitude(r, params)[..., None] * e


def tsfm_force(d: np.ndarray, v_rel: np.ndarray, params: Params) -> np.ndarray:
    """TSFM social force exp(−(t_c − T_cr)/β_T) e_j, eq. (11) [N]; zero if receding."""
    d = np.asarray(d, dtype=float)
    _, e = _unit(d)
    return tsfm_magnitude(pttc(d, v_rel), params)[..., None] * e


def instantaneous_force(variant: Variant, d: np.ndarray, v_rel: np.ndarray,
                        params: Params) -> np.ndarray:
    """The non-predictive law of ``variant``'s family: eq. (10) or eq. (11)."""
    if Variant(variant).uses_pttc:
        return tsfm_force(d, v_rel, params)
    return sfm_force(d, params)


def boundary_forces(position: np.ndarray, walls: np.ndarray, params: Params) -> np.ndarray:
    """Boundary force α_b exp(−|d_k|/β_b) e_k from each wall segment, eq. (9) [N].

    ``position`` (2,) or (G, 2) robot centre [m]; ``walls`` (K, 2, 2) segments
    [[x0, y0], [x1, y1]] [m], or (G, K, 2, 2) walls per position. ``d_k`` runs from the
    nearest point of segment k to the robot centre (the perpendicular foot when it lies
    on the segment, else the nearer end); a robot centre on a wall gets no force from it
    (no direction). Returns (K, 2) or (G, K, 2).
    """
    d = wall_offsets(position, walls)
    r = np.abs(d)
    # d/r first: (α_b e^{−r/β_b}/r) would overflow for a centre within ~1e-306 m of a wall.
    e = d / np.maximum(r, TINY)
    f = params.alpha_b * np.exp(-r / params.beta_b) * e
    return f.view(float).reshape(*d.shape, 2)


def wall_offsets(position: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """d_k from the nearest point of each segment to ``position``, as complex x + iy [m].

    ``position`` (..., 2), ``walls`` (K, 2, 2) or (..., K, 2, 2) → (..., K) complex.
    (Complex numbers: a projection is then two products, and a tick pays per numpy call.)
    """
    p = as_complex(position)[..., None]
    ends = as_complex(walls)
    a = ends[..., 0]
    ab = ends[..., 1] - a
    ap = p - a
    ab_conj = ab.conj()
    len2 = (ab * ab_conj).real
    along = (ap * ab_conj).real  # (p − a) · (b − a)
    s = along / np.maximum(len2, TINY)  # 0 for a point-like segment (along = 0 too)
    return ap - np.minimum(np.maximum(s, 0.0), 1.0) * ab


def as_complex(a) -> np.ndarray:
    """(..., 2) float pairs as (...) complex numbers x + iy (a view where ``a`` is contiguous).
    The last axis must have length 2; callers check shapes (``nav_core.state``)."""
    return np.ascontiguousarray(a, dtype=float).view(complex)[..., 0]
