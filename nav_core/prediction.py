"""Social force of each variant, including the predictive average (paper eq. 12–14).

PSFM and PTSFM replace f_soc,j by its average along the constant-velocity
prediction d_j(τ) = d_j(0) − v_j τ (DESIGN.md: the physical sign; the relative
velocity stays constant over the horizon):

    uniform, eq. (13):  f_pred = (1/T_h) ∫₀^{T_h} f_soc(d_j(τ)) dτ
    decay,   eq. (14):  f_pred = ∫₀^∞ e^{−τ} f_soc(d_j(τ)) dτ

Quadrature. The TSFM integrand peaks sharply near closest approach (up to
e^{T_cr/β_T} ≈ 2.7·10⁵ N), where plain Gauss–Legendre in τ does not converge. Write
the prediction in the pair's own frame: along-track offset a = d·ê (ê = v_j/|v_j|,
a > 0 approaching) and miss distance h ⊥ ê, so a(τ) = a₀ − |v_j| τ. Substituting
a = h·sinh(u) spreads nodes logarithmically away from closest approach (a = 0,
u = 0) at the scale of the miss distance. Splitting at u = 0 (closest approach,
where SFM has a cusp and TSFM switches off), at the PTTC minimum (a = h), where
the TSFM ramp inside a < h begins (a = h²/L) and at |a| = ±L, the law's own length
scale (β for SFM, |v_j|·β_T for TSFM), leaves six smooth panels, each integrated
with ``params.quad_nodes`` Gauss–Legendre nodes (32 give < 1e-6 relative error
against ``scipy.integrate.quad``, see tests/nav_core/test_prediction.py). Only
panels the horizon reaches get nodes; all pairs are evaluated in one flat call.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from nav_core.forces import as_complex, instantaneous_force, sfm_magnitude, tsfm_magnitude
from nav_core.params import Params, Variant

# e^{-τ} weight of eq. (14) is truncated here [s]: e^{-40}·e^{12.5} ≈ 1e-12 N.
DECAY_HORIZON = 40.0
# Relative speeds below this [m/s] leave d(τ) constant over any horizon.
_STILL = 1e-9
# Node-placement floor on h as a fraction of the law's length scale L, so that an
# exact collision course (h = 0) still has finite panels.
_H_FLOOR = 1e-7


@lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes/weights on [−1, 1] (a pure memo of a constant table)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def social_forces(variant: Variant, d: np.ndarray, v_rel: np.ndarray,
                  params: Params) -> np.ndarray:
    """Social force on the robot from each pedestrian [N], same shape as ``d``.

    ``d`` (N, 2) pedestrian→robot [m], ``v_rel`` (N, 2) = u_ped − v_robot [m/s].
    SFM eq. (10), TSFM eq. (11); PSFM/PTSFM the horizon average eq. (13), or the
    decaying weight eq. (14) when ``params.weighting == "decay"``. Any leading
    shape broadcasts, e.g. (G, N, 2) for a grid of robot positions.
    """
    variant = Variant(variant)
    if not variant.predictive:
        return instantaneous_force(variant, *_as_pairs(d, v_rel), params)
    return predicted_force(variant, d, v_rel, params)


def _as_pairs(d, v_rel) -> tuple[np.ndarray, np.ndarray]:
    """``d`` and ``v_rel`` as float arrays of ``d``'s shape (``v_rel`` broadcast to it)."""
    d = np.asarray(d, dtype=float)
    v_rel = np.asarray(v_rel, dtype=float)
    if v_rel.shape != d.shape:
        v_rel = np.broadcast_to(v_rel, d.shape)
    return d, v_rel


def predicted_force(variant: Variant, d: np.ndarray, v_rel: np.ndarray,
                    params: Params) -> np.ndarray:
    """Predicted social force, eq. (13) or (14), of ``variant``'s family [N].

    With ``weighting == "uniform"`` and T_h = 0 this is the instantaneous law
    (the limit of eq. (13) as T_h → 0).
    """
    d, v_rel = _as_pairs(d, v_rel)
    decay = params.weighting == "decay"
    if not decay and params.t_h <= 0.0:
        return instantaneous_force(variant, d, v_rel, params)
    horizon = DECAY_HORIZON if decay else params.t_h
    uses_pttc = Variant(variant).uses_pttc
    shape = d.shape
    # (M,) pairs, any leading shape, each 2-vector as the complex number x + iy: a change
    # of frame is then one product (and far fewer numpy calls, which is what a tick costs).
    dz, vz = as_complex(d).reshape(-1), as_complex(v_rel).reshape(-1)
    m = len(dz)

    # The pair's frame: ê along v_j, n̂ normal to it; d(τ) = a(τ) ê + h n̂ with
    # a(τ) = a₀ − w τ, so the integrand needs only the scalars a and h.
    w = np.abs(vz)
    moving = w > _STILL
    all_moving = moving.all()  # the usual case skips two np.where (a tick pays per numpy call)
    if not all_moving:
        w = np.where(moving, w, 1.0)
    e = vz / w if all_moving else np.where(moving, vz / w, 0.0)  # ê
    local = dz * e.conj()  # d in the pair's frame: a₀ + i·signed_h, n̂ = i·ê
    a0, signed_h = local.real, local.imag
    h = np.abs(signed_h)
    scale = w * params.beta_t if uses_pttc else params.beta
    h_nodes = np.maximum(h, _H_FLOOR * scale)

    # Panels between the horizon's end (a₁ = a₀ − w·horizon) and start (a₀), split at
    # closest approach (a = 0), at the PTTC minimum (a = h) and at |a| = L. TSFM also
    # ramps up steeply inside a < h, where t_c ≈ h²/(w a): cut where that ramp turns on
    # (a = h²/L, if below a = h). Found in a, then mapped to u = arcsinh(a/h) at once
    # (monotonic, so the order and the clipping carry over).
    a1 = a0 - w * horizon
    edges = np.empty((m, 7))  # filled column by column: np.column_stack costs more here
    edges[:, 0], edges[:, 1], edges[:, 2], edges[:, 3] = a1, -scale, 0.0, h * np.minimum(h / scale, 1.0)
    edges[:, 4], edges[:, 5], edges[:, 6] = h, scale, a0
    np.maximum(edges, a1[:, None], out=edges)  # clip to [a₁, a₀] (np.clip costs more here)
    np.minimum(edges, a0[:, None], out=edges)
    edges.sort(axis=1)
    edges = np.arcsinh(edges / h_nodes[:, None])
    # Only panels of nonzero width cost nodes: most pairs never reach closest
    # approach within the horizon, which empties four of the six panels. TSFM's force is
    # 0 once the pair recedes (a < 0, eq. 11), and no panel straddles a = 0 (it is an
    # edge), so its panels past closest approach get no nodes either.
    lo, hi = edges[:, :-1], edges[:, 1:]
    active = hi > lo
    if uses_pttc:
        active &= lo >= 0.0
    pair, panel = np.nonzero(active)
    lo, hi = lo[pair, panel], hi[pair, panel]

    x, wq = _gauss_legendre(params.quad_nodes)
    half = 0.5 * (hi - lo)
    u = (0.5 * (hi + lo))[:, None] + half[:, None] * x  # (P, n) over active panels
    exp_u = np.exp(u)
    inv_exp_u = 1.0 / exp_u
    hn = h_nodes[pair]
    a = (0.5 * hn)[:, None] * (exp_u - inv_exp_u)  # h·sinh(u)
    r2 = a * a + (h * h)[pair, None]
    r = np.sqrt(r2)  # |d(τ)|
    if uses_pttc:
        # t_c = |d|²/(d·v_j) = r²/(w a), approaching only while a > 0.
        tc = np.divide(r2, w[pair, None] * a, out=np.full(r2.shape, np.inf), where=a > 0)
        mag = tsfm_magnitude(tc, params)
    else:
        mag = sfm_magnitude(r, params)
    # Quadrature weight × dτ/du = h cosh(u)/w × the time weight of eq. (13)/(14).
    panel_coeff = half * hn / w[pair]
    coeff = (0.5 * (exp_u + inv_exp_u)) * wq * (panel_coeff if decay else panel_coeff / horizon)[:, None]
    if decay:
        coeff *= np.exp(-(a0[pair, None] - a) / w[pair, None])  # e^{−τ}, eq. (14)
    g = np.divide(coeff * mag, r, out=np.zeros(r.shape), where=r > 0)
    # Row sums, not a BLAS product (whose rounding can depend on where a row sits): a
    # pedestrian's force must not depend on the others, to the last bit.
    along = np.bincount(pair, weights=(g * a).sum(axis=1), minlength=m)  # ê component
    across = np.bincount(pair, weights=g.sum(axis=1), minlength=m) * signed_h  # n̂ component
    f_pred = ((along + 1j * across) * e).view(float).reshape(m, 2)  # back from the pair's frame

    if not all_moving:
        # d(τ) ≡ d(0): the weighted average of a constant is the constant times
        # the weights' total (1 for eq. (13), 1 − e^{−horizon} for eq. (14)).
        total = (1.0 - np.exp(-horizon)) if decay else 1.0
        f_still = instantaneous_force(variant, d.reshape(-1, 2), v_rel.reshape(-1, 2), params) * total
        f_pred = np.where(moving[:, None], f_pred, f_still)
    return f_pred.reshape(shape)
