"""Cluster-bootstrap confidence intervals and the survey's reliability (α, ICC).

Trials of one participant are not independent, so every interval here resamples
*participants* (the clusters) with replacement, keeping each one's trials together:
``scipy.stats.bootstrap`` draws the participants, seeded, percentile intervals
(percentile rather than BCa because with ten participants and many tied medians the
BCa acceleration is often undefined). For a paired comparison the participant's
cluster is their difference of medians, so resampling differences is resampling
participants. Cronbach's α is recomputed on all rated trials of the drawn
participants. The ICC of each rating is the between-participant share of variance,
σ²_u / (σ²_u + σ²_e), from an intercept-only MixedLM (REML) with a random intercept
per participant.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from scipy import stats as sps

from app.analysis.models import fit_mixed
from app.analysis.paper_stats import RATINGS, Undefined, cronbach_alpha
from app.analysis.repeated import fin
from app.analysis.tidy import TidyTable

N_RESAMPLES = 2000
LEVEL = 0.95
MIN_CLUSTERS = 3


def _median(d: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.median(d, axis=axis)


def rank_biserial_axis(d: np.ndarray, axis: int = -1) -> np.ndarray:
    """``repeated.rank_biserial_paired`` along an axis (for vectorised resampling).

    Zeros tie for the lowest ranks of |d|, so a non-zero difference's rank among the
    non-zero ones is its rank among all minus the number of zeros.
    """
    d = np.moveaxis(np.asarray(d, float), axis, -1)
    ranks = sps.rankdata(np.abs(d), axis=-1) - (d == 0).sum(axis=-1, keepdims=True)
    t_plus = np.where(d > 0, ranks, 0.0).sum(axis=-1)
    t_minus = np.where(d < 0, ranks, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (t_plus - t_minus) / (t_plus + t_minus)


def _interval(res: Any) -> tuple[float | None, float | None]:
    ci = res.confidence_interval
    return fin(ci.low), fin(ci.high)


def paired_cis(d: np.ndarray, seed: int, n_resamples: int = N_RESAMPLES) -> dict[str, Any]:
    """Cluster-bootstrap 95 % CIs of the median difference and of r_rb, from the
    per-participant differences ``d`` (finite)."""
    out: dict[str, Any] = {"median_diff_ci": [None, None], "r_rb_ci": [None, None], "ci_reason": None}
    d = np.asarray(d, float)
    if d.size < MIN_CLUSTERS or not np.isfinite(d).all():
        out["ci_reason"] = f"needs at least {MIN_CLUSTERS} participants with finite differences, got {d.size}"
        return out
    if np.ptp(d) == 0:
        out["ci_reason"] = "every participant's difference is the same"
        return out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, stat in (("median_diff_ci", _median), ("r_rb_ci", rank_biserial_axis)):
            res = sps.bootstrap((d,), stat, n_resamples=n_resamples, vectorized=True,
                                method="percentile", confidence_level=LEVEL,
                                rng=np.random.default_rng(seed))
            out[name] = list(_interval(res))
    return out


def alpha_with_ci(table: TidyTable, seed: int, n_resamples: int = N_RESAMPLES) -> dict[str, Any]:
    """Cronbach's α over the rated trials with all four items, with a participant
    cluster-bootstrap 95 % CI."""
    df = table.frame.dropna(subset=list(RATINGS))
    out: dict[str, Any] = {"value": None, "ci": [None, None], "n": int(len(df)), "k": len(RATINGS),
                           "participants": int(df["participant"].nunique()), "reason": None}
    try:
        out["value"] = fin(cronbach_alpha(df[list(RATINGS)].to_numpy()))
    except Undefined as exc:
        out["reason"] = str(exc)
        return out
    sums = _alpha_sums(df)
    if sums.shape[0] < MIN_CLUSTERS:
        out["reason"] = f"CI needs at least {MIN_CLUSTERS} participants, got {sums.shape[0]}"
        return out

    def stat(ix: np.ndarray, axis: int = -1) -> np.ndarray:
        # ix: resampled participant indices (..., P); the pooled moments of the drawn
        # participants give α without concatenating their trials.
        ix = np.moveaxis(ix, axis, -1).astype(int)
        return _alpha_from_sums(sums[ix].sum(axis=-2))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sps.bootstrap((np.arange(sums.shape[0]),), stat, n_resamples=n_resamples,
                            vectorized=True, method="percentile", confidence_level=LEVEL,
                            rng=np.random.default_rng(seed))
    out["ci"] = list(_interval(res))
    return out


def _alpha_sums(df) -> np.ndarray:
    """Per participant: [n, Σx_i (k), Σx_i² (k), Σtotal, Σtotal²] of the rated trials."""
    rows = []
    for _, g in df.groupby("participant"):
        x = g[list(RATINGS)].to_numpy(float)
        tot = x.sum(axis=1)
        rows.append(np.concatenate([[len(x)], x.sum(0), (x ** 2).sum(0), [tot.sum(), (tot ** 2).sum()]]))
    return np.asarray(rows)


def _alpha_from_sums(m: np.ndarray) -> np.ndarray:
    """Cronbach's α from pooled moments (as ``_alpha_sums``), along the last axis."""
    k = len(RATINGS)
    n, s, q = m[..., 0], m[..., 1:1 + k], m[..., 1 + k:1 + 2 * k]
    st, qt = m[..., 1 + 2 * k], m[..., 2 + 2 * k]
    with np.errstate(invalid="ignore", divide="ignore"):
        item_var = ((q - s ** 2 / n[..., None]) / (n[..., None] - 1)).sum(axis=-1)
        total_var = (qt - st ** 2 / n) / (n - 1)
        return k / (k - 1) * (1.0 - item_var / total_var)


def icc(table: TidyTable, key: str) -> dict[str, Any]:
    """ICC(1) of ``key`` by participant from a random-intercept MixedLM (REML)."""
    df = table.frame.dropna(subset=[key])[["participant", key]]
    out: dict[str, Any] = {"key": key, "icc": None, "participant_var": None, "residual_var": None,
                           "n": int(len(df)), "participants": int(df["participant"].nunique()),
                           "reason": None}
    if out["participants"] < MIN_CLUSTERS:
        out["reason"] = f"needs at least {MIN_CLUSTERS} participants, got {out['participants']}"
        return out
    if df[key].nunique() < 2:
        out["reason"] = "every value is the same"
        return out
    res = fit_mixed(df, key, "1")
    u, e = float(res.cov_re.iloc[0, 0]), float(res.scale)
    out.update(icc=fin(u / (u + e)) if u + e > 0 else None, participant_var=fin(u), residual_var=fin(e))
    return out
