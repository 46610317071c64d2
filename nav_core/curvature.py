"""Path curvature from Taubin circle fits over moving arc-length windows.

The paper's ρ_max (§V-B, Fig. objboxes(e)) is "the smallest arc fitted to the robot's trajectory
using a moving window of length 20 cm". Here: the path is walked in arc length, each sample with
a full 20 cm window centred on it gets a least-squares circle, and the window's curvature is
1/R [1/m]. The fit is Taubin's algebraic fit (G. Taubin, IEEE TPAMI 13(11), 1991), in the
SVD form of N. Chernov, "Circular and Linear Regression" (CRC 2010), ``TaubinSVD``. Kåsa's fit
is not used: it is biased towards small circles on short, noisy arcs, which is exactly the regime
of a 20 cm window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Consecutive samples closer than this [m] are one point: standing still adds no arc length.
STILL_EPS = 1e-6

# Windows are processed in chunks of at most this many padded points (bounded memory).
_CHUNK_POINTS = 1 << 18


def taubin_fit(points, mask=None) -> tuple[np.ndarray, np.ndarray]:
    """Taubin circle fit, batched over leading axes.

    points: (..., M, 2) [m]; mask: (..., M) bool, True for real points (default: all), so
    windows of different lengths can share one padded array. Each fit needs >= 3 real points,
    not all coincident (ValueError otherwise).

    Returns ``(centre, kappa)``: centre (..., 2) [m] (non-finite for collinear points) and
    curvature kappa = 1/R (...,) [1/m], exactly 0 for collinear points.

    Fits A·z + B·x + C·y + D = 0 (z = x² + y², centred data) minimising the algebraic distance
    under Taubin's constraint 4A²·mean(z) + B² + C² = 1; with the scaling below the solution is
    the right singular vector of [z0, x, y] for the smallest singular value.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim < 2 or p.shape[-1] != 2:
        raise ValueError(f"points: expected shape (..., M, 2), got {p.shape}")
    w = np.ones(p.shape[:-1], dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if w.shape != p.shape[:-1]:
        raise ValueError(f"mask: expected shape {p.shape[:-1]}, got {w.shape}")
    wf = w.astype(float)
    n = wf.sum(axis=-1)
    if np.any(n < 3):
        raise ValueError("points: a circle fit needs at least 3 points")
    p = np.where(w[..., None], p, 0.0)  # padding may hold NaN; keep it out of the sums
    centroid = (p * wf[..., None]).sum(axis=-2) / n[..., None]
    xy = (p - centroid[..., None, :]) * wf[..., None]  # padded rows are exactly 0
    z = np.sum(xy * xy, axis=-1)
    zmean = z.sum(axis=-1) / n
    if np.any(zmean <= 0.0):
        raise ValueError("points: all points of a fit coincide")
    scale = 2.0 * np.sqrt(zmean)
    z0 = (z - zmean[..., None]) / scale[..., None] * wf  # zero rows do not change the SVD
    _, _, vh = np.linalg.svd(np.stack([z0, xy[..., 0], xy[..., 1]], axis=-1), full_matrices=False)
    a0, b, c = np.moveaxis(vh[..., -1, :], -1, 0)
    a = a0 / scale
    # D = -A·mean(z), so B² + C² - 4AD = b² + c² + a0² = 1 (unit singular vector) and
    # R = sqrt(B² + C² - 4AD) / (2|A|) gives κ = 2|A|: no division, exactly 0 on a line.
    kappa = 2.0 * np.abs(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = centroid - np.stack([b, c], axis=-1) / (2.0 * a[..., None])
    return centre, kappa


def _distinct_path(xy: np.ndarray) -> np.ndarray:
    """Drop samples within STILL_EPS of their predecessor; returns (K, 2)."""
    if xy.shape[0] == 0:
        return xy
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    keep = np.concatenate([[True], step > STILL_EPS])
    return xy[keep]


def window_curvatures(xy, window: float = 0.2, *, max_points: int = 128
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Curvature of moving arc-length windows along a sampled path.

    xy: (T, 2) robot positions [m] in time order; window: window length in arc length [m]
    (paper: 0.2 m). Samples closer than STILL_EPS to their predecessor are dropped first.

    Each remaining sample i defines a centred window: the samples whose arc length lies within
    window/2 of s_i (always including i-1 and i+1, so coarse sampling still gives 3 points).
    Only windows that fit inside the path [0, s_end] are used; if none does (a path shorter
    than one window, or very coarse sampling), the whole path is one window. A window with more
    than ``max_points`` samples (slow motion) is thinned to ``max_points`` samples evenly spaced
    in index, which keeps the cost bounded and leaves a circle fit unbiased.

    Returns ``(s_centre (W,), kappa (W,))``: arc length of each window's centre sample [m] and
    its curvature [1/m]. Empty arrays when fewer than 3 distinct samples exist.
    """
    w = _windows(xy, window, max_points)
    if w is None:
        return np.zeros(0), np.zeros(0)
    return w.s[w.centres], _fit(w, np.arange(w.centres.size))


@dataclass(frozen=True)
class _Windows:
    """The windows of a path: distinct samples ``p`` (K, 2) at arc lengths ``s`` (K,); window
    j centred on sample ``centres[j]``, its samples ``lo[j]`` … ``hi[j] - 1`` thinned to
    ``m[j]`` at index ``stride[j]``; ``width`` the padded width of every fit."""

    p: np.ndarray
    s: np.ndarray
    centres: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    m: np.ndarray
    stride: np.ndarray
    width: int

    def samples(self, j: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Windows ``j``'s points padded to ``width`` (len(j), width, 2) and their mask."""
        q = np.arange(width)
        idx = self.lo[j, None] + np.rint(q[None, :] * self.stride[j, None]).astype(np.int64)
        idx = np.minimum(idx, self.hi[j, None] - 1)
        return self.p[idx], q[None, :] < self.m[j, None]


def _windows(xy, window: float, max_points: int) -> _Windows | None:
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy: expected shape (T, 2), got {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("xy: contains non-finite values")
    if not (np.isfinite(window) and window > 0):
        raise ValueError(f"window: must be a positive length [m], got {window}")
    if int(max_points) < 3:
        raise ValueError(f"max_points: must be >= 3, got {max_points}")
    max_points = int(max_points)
    p = _distinct_path(xy)
    k = p.shape[0]
    if k < 3:
        return None
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    half = 0.5 * window
    tol = 1e-9 * max(1.0, window)  # arc lengths of "nice" samples land on window edges
    centres = np.arange(1, k - 1)
    full = (s[centres] - half >= -tol) & (s[centres] + half <= s[-1] + tol)
    centres = centres[full]
    if centres.size == 0:
        lo = np.array([0])
        hi = np.array([k])
        centres = np.array([int(np.searchsorted(s, 0.5 * s[-1]).clip(1, k - 2))])
    else:
        lo = np.minimum(np.searchsorted(s, s[centres] - half - tol, side="left"), centres - 1)
        hi = np.maximum(np.searchsorted(s, s[centres] + half + tol, side="right"), centres + 2)
    count = hi - lo
    m = np.minimum(count, max_points)
    stride = np.where(count > max_points, (count - 1) / (max_points - 1), 1.0)
    return _Windows(p, s, centres, lo, hi, m, stride, int(m.max()))


def _fit(w: _Windows, j: np.ndarray) -> np.ndarray:
    """Taubin curvature of windows ``j`` (each fit at the common width: a window's value
    does not depend on which others are fitted with it)."""
    kappa = np.empty(j.size)
    chunk = max(1, _CHUNK_POINTS // w.width)
    for j0 in range(0, j.size, chunk):
        points, mask = w.samples(j[j0:j0 + chunk], w.width)
        _, kappa[j0:j0 + chunk] = taubin_fit(points, mask)
    return kappa


# Rounding of the Gram matrix relative to its trace: a few ε per entry, taken ~500× over.
_GRAM_EPS = 1e-13


def _estimates(w: _Windows) -> tuple[np.ndarray, np.ndarray]:
    """Each window's Taubin curvature estimated from the 3×3 Gram matrix G of the same
    centred, scaled data, and a bound on its difference from ``taubin_fit``'s (the SVD's).

    The solution is G's eigenvector of the smallest eigenvalue: the dominant one of G's
    adjugate (eigenvalues λ₁λ₂ ≥ λ₁λ₃ ≥ λ₂λ₃), refined by two power steps, all in closed
    form over every window at once (an eigensolver per window costs ~2 µs each, which is
    what this replaces). Its error is bounded a posteriori: the angle to the true vector is
    at most (|G v − ρ v| + the Gram matrix's rounding) / (λ₂ − ρ) (ρ the Rayleigh quotient,
    λ₂ from the characteristic polynomial), so an inaccurate estimate (a degenerate window)
    only widens its bound. Windows are grouped by size, so that a slow window's 128
    samples do not pad the others'."""
    est = np.empty(w.centres.size)
    err = np.empty(w.centres.size)
    size = np.ceil(np.log2(w.m)).astype(int)
    for b in np.unique(size):
        j = np.flatnonzero(size == b)
        points, mask = w.samples(j, int(w.m[j].max()))
        wf = mask.astype(float)
        n = w.m[j].astype(float)
        centroid = (points * wf[..., None]).sum(axis=-2) / n[:, None]
        xy = (points - centroid[:, None, :]) * wf[..., None]
        px, py = xy[..., 0], xy[..., 1]
        z = px * px + py * py
        zmean = z.sum(axis=-1) / n
        scale = 2.0 * np.sqrt(zmean)
        z0 = (z - zmean[:, None]) / scale[:, None] * wf
        g = np.array([(z0 * z0).sum(-1), (z0 * px).sum(-1), (z0 * py).sum(-1),
                      (px * px).sum(-1), (px * py).sum(-1), (py * py).sum(-1)])
        est[j], err[j] = _smallest(g, scale)
    return est, err


def _smallest(g: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Curvature 2|v₀|/scale from G's smallest eigenvector v, and its error bound; ``g`` the
    six entries (00, 01, 02, 11, 12, 22) of each window's G, (6, W)."""
    g00, g01, g02, g11, g12, g22 = g
    adj = np.array([[g11 * g22 - g12 * g12, g02 * g12 - g01 * g22, g01 * g12 - g02 * g11],
                    [g02 * g12 - g01 * g22, g00 * g22 - g02 * g02, g01 * g02 - g00 * g12],
                    [g01 * g12 - g02 * g11, g01 * g02 - g00 * g12, g00 * g11 - g01 * g01]])
    v = adj[:, np.argmax(np.abs(adj[[0, 1, 2], [0, 1, 2]]), axis=0), np.arange(g.shape[1])]
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(2):
            v = np.einsum("ijw,jw->iw", adj, v / np.sqrt((v * v).sum(0)))
        v = v / np.sqrt((v * v).sum(0))
        mat = np.array([[g00, g01, g02], [g01, g11, g12], [g02, g12, g22]])
        gv = np.einsum("ijw,jw->iw", mat, v)
        rho = (v * gv).sum(0)
        residual = np.sqrt(((gv - rho * v) ** 2).sum(0))
        trace = g00 + g11 + g22
        s1 = trace - rho  # ≈ λ₁ + λ₂
        p = adj[0, 0] + adj[1, 1] + adj[2, 2] - rho * s1  # ≈ λ₁λ₂
        lam2 = 2.0 * p / (s1 + np.sqrt(np.maximum(s1 * s1 - 4.0 * p, 0.0)))
        angle = (residual + _GRAM_EPS * trace) / (0.5 * (lam2 - rho))
        est = 2.0 * np.abs(v[0]) / scale
        # a non-finite or negative bound (a degenerate window) is no bound at all
        bound = np.where(angle >= 0, 2.0 * 1.5 * angle / scale, np.inf) + _GRAM_EPS * est
    return est, np.where(np.isfinite(est), bound, np.inf)


def max_curvature(xy, window: float = 0.2, *, compiled: bool = False) -> float:
    """ρ_max [1/m] of a path (paper §V-B): the largest window curvature.

    0.0 for a single straight segment (two distinct samples); NaN if the robot never moved.
    The maximum of ``window_curvatures``' values, fitted exactly only for the windows that
    can hold it: a cheap estimate with an error bound rules out the others (``compiled``:
    the estimate compiled, nav_core.curvature_kernel; the same ρ_max).
    """
    xy = np.asarray(xy, dtype=float)
    w = _windows(xy, window, 128)
    if w is None:
        return 0.0 if _distinct_path(xy).shape[0] == 2 else float("nan")
    if compiled:
        from nav_core import curvature_kernel

        est, err = curvature_kernel.estimates(w.p, w.lo, w.hi, w.m, w.stride, _GRAM_EPS)
    else:
        est, err = _estimates(w)
    floor = np.max(est - err)
    candidates = np.flatnonzero(~(est + err < floor))  # NaN estimates stay candidates
    return float(_fit(w, candidates).max())
