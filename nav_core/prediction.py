"""Social force of each variant, including the predictive average (paper eq. 12–14).

PSFM and PTSFM replace f_soc,j by its average along the constant-velocity
prediction d_j(τ) = d_j(0) − v_j τ (docs/model.md, "Prediction sign": the physical sign;
the relative velocity stays constant over the horizon):

    uniform, eq. (13):  f_pred = (1/T_h) ∫₀^{T_h} f_soc(d_j(τ)) dτ
    decay,   eq. (14):  f_pred = ∫₀^∞ e^{−τ} f_soc(d_j(τ)) dτ

Quadrature. The TSFM integrand peaks sharply near closest approach (up to
e^{T_cr/β_T} ≈ 2.7·10⁵ N), where plain Gauss–Legendre in τ does not converge. Write
the prediction in the pair's own frame: along-track offset a = d·ê (ê = v_j/|v_j|,
a > 0 approaching) and miss distance h ⊥ ê, so a(τ) = a₀ − |v_j| τ. Substituting
a = h·sinh(u) spreads nodes logarithmically away from closest approach (a = 0,
u = 0) at the scale of the miss distance. The horizon is split into smooth panels at
the law's features: SFM at closest approach (u = 0), at the PTTC minimum (a = h) and
at |a| = L, the law's length scale (β for SFM, |v_j|·β_T for TSFM); TSFM, which is 0
past closest approach, from a = 0 on, at a = h and a = L, where its steep ramp inside
a < h begins (a = h²/L) and halfway up that ramp in log a; with eq. (14)'s decaying
weight also at τ = 1, 4 and 16 s. Each panel gets ``params.quad_nodes`` Gauss–Legendre
nodes (24 give < 1e-6 relative error against ``scipy.integrate.quad``, ~1e-11 where
quad itself is that exact; see tests/nav_core/test_prediction.py); only panels the
horizon reaches get nodes, and all pairs are evaluated in one flat call. The miss
distance is floored at 1e-7 L (``_H_FLOOR``), which makes |d(τ)| = h cosh u exactly.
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
# Floor on the miss distance h as a fraction of the law's length scale L (under a
# micrometre): nodes are placed and the integrand is evaluated at max(h, 1e-7 L), so an
# exact collision course (h = 0) still has finite panels. The average moves by a few
# 1e-7 relative at most (tests/nav_core/test_prediction.py).
_H_FLOOR = 1e-7


@lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes/weights on [−1, 1] (a pure memo of a constant table)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def social_forces(variant: Variant, d: np.ndarray, v_rel: np.ndarray,
                  params: Params, *, compiled: bool = False) -> np.ndarray:
    """Social force on the robot from each pedestrian [N], same shape as ``d``.

    ``d`` (N, 2) pedestrian→robot [m], ``v_rel`` (N, 2) = u_ped − v_robot [m/s].
    SFM eq. (10), TSFM eq. (11); PSFM/PTSFM the horizon average eq. (13), or the
    decaying weight eq. (14) when ``params.weighting == "decay"``. Any leading
    shape broadcasts, e.g. (G, N, 2) for a grid of robot positions. ``compiled`` runs the
    predictive average compiled (nav_core.pred_kernel), with the same numbers.
    """
    variant = Variant(variant)
    if not variant.predictive:
        d, v_rel = _as_pairs(d, v_rel)
        if compiled:
            from nav_core import pred_kernel

            return pred_kernel.instantaneous(d.reshape(-1, 2), v_rel.reshape(-1, 2),
                                             variant.uses_pttc, params).reshape(d.shape)
        return instantaneous_force(variant, d, v_rel, params)
    return predicted_force(variant, d, v_rel, params, compiled=compiled)


def _as_pairs(d, v_rel) -> tuple[np.ndarray, np.ndarray]:
    """``d`` and ``v_rel`` as float arrays of ``d``'s shape (``v_rel`` broadcast to it)."""
    d = np.asarray(d, dtype=float)
    v_rel = np.asarray(v_rel, dtype=float)
    if v_rel.shape != d.shape:
        v_rel = np.broadcast_to(v_rel, d.shape)
    return d, v_rel


def predicted_force(variant: Variant, d: np.ndarray, v_rel: np.ndarray,
                    params: Params, *, compiled: bool = False) -> np.ndarray:
    """Predicted social force, eq. (13) or (14), of ``variant``'s family [N].

    With ``weighting == "uniform"`` and T_h = 0 this is the instantaneous law
    (the limit of eq. (13) as T_h → 0). ``compiled``: the same computation compiled
    (nav_core.pred_kernel, bit for bit this one) when every pair moves.
    """
    d, v_rel = _as_pairs(d, v_rel)
    decay = params.weighting == "decay"
    if not decay and params.t_h <= 0.0:
        return instantaneous_force(variant, d, v_rel, params)
    horizon = DECAY_HORIZON if decay else params.t_h
    uses_pttc = Variant(variant).uses_pttc
    shape = d.shape
    if compiled and d.size and params.quad_nodes <= 128:
        from nav_core import pred_kernel

        x, wq = _gauss_legendre(params.quad_nodes)
        f = pred_kernel.predicted(d.reshape(-1, 2), v_rel.reshape(-1, 2), uses_pttc, decay,
                                  horizon, params, x, wq)
        if f is not None:  # None: a pair at rest, which the arrays below handle
            return f.reshape(shape)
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
    # closest approach (a = 0), at the PTTC minimum (a = h) and at |a| = L. TSFM's force is
    # 0 once the pair recedes (a < 0, eq. 11), so its panels start at a = 0 at the
    # earliest; inside a < h it ramps up steeply, t_c ≈ h²/(w a): cut where that ramp
    # turns on (a = h²/L, if below a = h) and halfway up it in log a. (The h²/a term's pole
    # at a = 0 lies just before the ramp: over one panel, 24 nodes missed 3e-6 of a near
    # miss's cross-track force, split 1e-13; tests/nav_core/test_prediction.py.) Found in
    # a, then mapped to u = arcsinh(a/h) at once (monotonic, so the order and the clipping
    # carry over).
    a1 = a0 - w * horizon
    edges = np.empty((m, 9 if decay else 6))  # filled column by column: np.column_stack costs more
    if decay:
        # e^{−τ} of eq. (14) falls off over τ ~ 1 s, a length w in a, which no edge above
        # follows for a slow pair (24 nodes missed 5e-3 at 4 cm/s): cut at τ = 1, 4, 16 s too.
        edges[:, 6], edges[:, 7], edges[:, 8] = a0 - w, a0 - 4.0 * w, a0 - 16.0 * w
    if uses_pttc:
        a1 = np.maximum(a1, 0.0)
        ramp = h * np.minimum(h / scale, 1.0)
        edges[:, 0], edges[:, 1], edges[:, 2] = a1, ramp, np.sqrt(ramp * h)
    else:
        edges[:, 0], edges[:, 1], edges[:, 2] = a1, -scale, 0.0
    edges[:, 3], edges[:, 4], edges[:, 5] = h, scale, a0
    np.maximum(edges, a1[:, None], out=edges)  # clip to [a₁, a₀] (np.clip costs more here)
    np.minimum(edges, a0[:, None], out=edges)
    edges.sort(axis=1)
    edges = np.arcsinh(edges / h_nodes[:, None])
    # Only panels of nonzero width cost nodes: most pairs never reach closest approach
    # within the horizon, which empties most panels (and all of a receding pair's, TSFM).
    lo, hi = edges[:, :-1], edges[:, 1:]
    active = hi > lo
    pair, panel = np.nonzero(active)
    lo, hi = lo[pair, panel], hi[pair, panel]

    # The integrand at u = mid + half·x on each active panel. Its miss distance is floored as
    # the nodes' are (h_nodes): then |d(τ)| = h cosh u exactly, and the Jacobian dτ/du =
    # h cosh(u)/w cancels the unit vector's 1/|d|, leaving f = (1/T) Σ half·wq·mag·(a, h)/w.
    x, wq = _gauss_legendre(params.quad_nodes)
    half = 0.5 * (hi - lo)
    u = half[:, None] * x
    u += (0.5 * (hi + lo))[:, None]
    exp_u = np.exp(u)  # the substitution's one exp: sinh and cosh follow from e^{±u}
    inv_exp_u = 1.0 / exp_u
    hn = h_nodes[pair]
    half_h = (0.5 * hn)[:, None]
    a = half_h * (exp_u - inv_exp_u)  # h·sinh(u)
    if uses_pttc:
        # t_c = |d|²/(d·v_j) = (a² + h²)/(w a), eq. (5); a ≥ 0 on these panels. h²/a is
        # capped at 1e290 (a pedestrian abreast now, a₀ ≈ 1e-300, or a node rounding a to 0
        # would overflow it): any t_c that large gives a force of exactly 0, as it is there.
        h2 = (hn * hn)[:, None]
        tc = (a + h2 / np.maximum(a, 1e-290 * h2)) * (1.0 / w[pair])[:, None]
        mag = tsfm_magnitude(tc, params)
    else:
        mag = sfm_magnitude(half_h * (exp_u + inv_exp_u), params)  # |d(τ)| = h·cosh(u)
    # Quadrature weight × the time weight of eq. (13)/(14) over w (the Jacobian's rest).
    panel_coeff = half / w[pair]
    g = (panel_coeff if decay else panel_coeff / horizon)[:, None] * wq
    if decay:
        g *= np.exp(-(a0[pair, None] - a) / w[pair, None])  # e^{−τ}, eq. (14)
    g *= mag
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
