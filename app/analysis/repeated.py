"""Per-participant aggregates and the paired tests on them (the default analysis).

Each participant meets every variant several times, so the independent units are the
participants, not the trials. Each participant's repeats of a variant are reduced to
their median; the tests compare those medians paired by participant:

* ``paired_test``: Wilcoxon signed-rank (``scipy.stats.wilcoxon``, two-sided, zeros
  dropped as Wilcoxon did; p exact for ≤ 50 pairs without ties or zeros, by every sign
  flip for ≤ 13 non-zero pairs with ties or zeros, normal approximation with tie
  correction otherwise) with the matched-pairs rank-biserial correlation
  ``r = (T+ − T−) / (T+ + T−)`` over the non-zero differences ``d = b − a`` — so, as in
  the paper's Table II, **r > 0 means the second variant's values tend to be larger**.
* ``friedman``: Friedman's χ² across all variants (``scipy.stats.friedmanchisquare``,
  tie-corrected) with Kendall's W = χ² / (n (k − 1)).
* ``holm``: Holm-adjusted p over a family (``statsmodels`` ``multipletests``).

A statistic that the data cannot support comes back with ``reason`` set, never raised.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from app.analysis.tidy import TidyTable

# The four pairs of the 2×2 design: which factor each pair switches on.
DESIGN_PAIRS: tuple[tuple[str, str, str], ...] = (
    ("SFM", "PSFM", "prediction"), ("TSFM", "PTSFM", "prediction"),
    ("SFM", "TSFM", "PTTC"), ("PSFM", "PTSFM", "PTTC"))
MIN_PAIRS = 2  # below this a paired test or its effect size is not reported


def fin(x: Any) -> float | None:
    """A JSON-safe float: None for None, NaN and ±inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class PairedTest:
    """Wilcoxon signed-rank of ``b − a`` over participants. ``W``: scipy's two-sided
    statistic (the smaller rank sum); ``median_diff``: median of the per-participant
    differences (in the measure's unit); ``n``: participants with both values,
    ``n_nonzero``: those whose difference is not zero."""

    a: str
    b: str
    n: int
    n_nonzero: int
    median_diff: float | None
    W: float | None
    p: float | None
    r_rb: float | None
    method: str | None
    reason: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def participant_medians(table: TidyTable, key: str) -> pd.DataFrame:
    """Participants × variants: the median of each participant's values of ``key``
    (NaN where they have none). +inf values take part (a median may be +inf)."""
    df = table.frame[["participant", "variant", key]].dropna(subset=[key])
    wide = df.groupby(["participant", "variant"])[key].median().unstack("variant")
    return wide.reindex(index=table.participants, columns=table.variants)


def paired_differences(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``b − a`` over the participants that have both (and a defined difference)."""
    with np.errstate(invalid="ignore"):
        d = np.asarray(b, float) - np.asarray(a, float)
    return d[~np.isnan(d)]


def rank_biserial_paired(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial r of differences ``d`` (zeros dropped), in [−1, 1].

    Written out because scipy has no function for it: ranks of |d| (average ranks for
    ties), T+ and T− their sums over positive and negative d, r = (T+ − T−)/(T+ + T−).
    """
    d = np.asarray(d, float)
    d = d[d != 0]
    if d.size == 0:
        return math.nan
    ranks = sps.rankdata(np.abs(d))
    t_plus, t_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((t_plus - t_minus) / (t_plus + t_minus))


EXACT_MAX, FLIP_MAX = 50, 13


def wilcoxon_method(d: np.ndarray) -> str:
    """How ``paired_test`` gets p for differences ``d``: "exact" (scipy's exact null,
    no ties or zeros), "sign-flip" (every sign assignment, with ties or zeros) or
    "asymptotic"."""
    nz = d[d != 0]
    ties = np.unique(np.abs(nz)).size < nz.size
    if nz.size < d.size or ties:
        return "sign-flip" if nz.size <= FLIP_MAX else "asymptotic"
    return "exact" if d.size <= EXACT_MAX else "asymptotic"


def signflip_p(d: np.ndarray) -> float:
    """Two-sided p of the signed-rank sum T+ over all 2^m sign flips of the m non-zero
    differences (average ranks for ties).

    Equals ``scipy.stats.wilcoxon(d, method=PermutationMethod())`` (exhaustive for
    m ≤ 13; checked in the tests) but enumerates the flips as one matrix product,
    ~1000× faster than scipy's generic permutation_test, which the results page
    would otherwise wait on once per comparison.
    """
    d = np.asarray(d, float)
    d = d[d != 0]
    r = sps.rankdata(np.abs(d))
    bits = (np.arange(2 ** d.size)[:, None] >> np.arange(d.size)) & 1
    t = bits @ r
    obs = r[d > 0].sum()
    eps = 1e-12 * max(1.0, float(r.sum()))  # ranks are multiples of ½: exact ties compare equal
    return float(min(1.0, 2.0 * min((t >= obs - eps).mean(), (t <= obs + eps).mean())))


def paired_test(a: Sequence[float], b: Sequence[float], names: tuple[str, str] = ("a", "b")) -> PairedTest:
    """Wilcoxon signed-rank test of ``b − a`` (arrays aligned by participant, NaN = missing)."""
    d = paired_differences(np.asarray(a, float), np.asarray(b, float))
    n, nz = int(d.size), int((d != 0).sum())
    base: dict[str, Any] = {"a": names[0], "b": names[1], "n": n, "n_nonzero": nz}
    if n < MIN_PAIRS:
        return PairedTest(**base, median_diff=None, W=None, p=None, r_rb=None, method=None,
                          reason=f"needs at least {MIN_PAIRS} participants with both variants, got {n}")
    med = fin(np.median(d))
    if nz == 0:
        return PairedTest(**base, median_diff=med, W=None, p=None, r_rb=None, method=None,
                          reason="every participant's difference is zero")
    if not np.isfinite(d).all():
        return PairedTest(**base, median_diff=med, W=None, p=None, r_rb=None, method=None,
                          reason="a participant's median is infinite in one variant only")
    method = wilcoxon_method(d)
    res = sps.wilcoxon(d, zero_method="wilcox", alternative="two-sided",
                       method="exact" if method == "exact" else "asymptotic")
    p = signflip_p(d) if method == "sign-flip" else res.pvalue
    return PairedTest(**base, median_diff=med, W=fin(res.statistic), p=fin(p),
                      r_rb=fin(rank_biserial_paired(d)), method=method)


def friedman(wide: pd.DataFrame) -> dict[str, Any]:
    """Friedman χ² over the participants with every variant, and Kendall's W."""
    full = wide.dropna()
    n, k = full.shape
    out: dict[str, Any] = {"variants": list(wide.columns), "n": int(n), "k": int(k), "chi2": None,
                           "df": max(k - 1, 0), "p": None, "kendall_w": None, "reason": None}
    if k < 3:
        out["reason"] = f"needs at least 3 variants, got {k}"
    elif n < 2:
        out["reason"] = f"needs at least 2 participants with every variant, got {n}"
    elif not np.isfinite(full.to_numpy()).all():
        out["reason"] = "a participant's median is infinite"
    elif (full.nunique(axis=1) == 1).all():
        out["reason"] = "every participant's medians are equal across variants"
    else:
        res = sps.friedmanchisquare(*(full[c].to_numpy() for c in full.columns))
        out.update(chi2=fin(res.statistic), p=fin(res.pvalue),
                   kendall_w=fin(res.statistic / (n * (k - 1))))
    return out


def holm(pvalues: Sequence[float | None]) -> list[float | None]:
    """Holm-adjusted p over the defined p-values of a family (None stays None)."""
    idx = [i for i, p in enumerate(pvalues) if p is not None]
    out: list[float | None] = [None] * len(pvalues)
    if idx:
        adj = multipletests([pvalues[i] for i in idx], method="holm")[1]
        for i, p in zip(idx, adj):
            out[i] = float(p)
    return out


def pairs_for(table: TidyTable, extra: Sequence[tuple[str, str]] = ()) -> list[tuple[str, str, str]]:
    """The comparisons to show: the design's four pairs (every letter pair when blinded)
    and any ``extra`` pair asked for, as (a, b, what the pair switches)."""
    variants = table.variants
    if table.blinded:
        base = [(a, b, "letters") for i, a in enumerate(variants) for b in variants[i + 1:]]
    else:
        base = [p for p in DESIGN_PAIRS if p[0] in variants and p[1] in variants]
    seen = {(a, b) for a, b, _ in base}
    for a, b in extra:
        if a not in variants or b not in variants:
            raise ValueError(f"pairs: {a}–{b} names a variant not in the table ({', '.join(variants)})")
        if (a, b) not in seen:
            base.append((a, b, "asked"))
            seen.add((a, b))
    return base


def aggregate_summary(wide: pd.DataFrame) -> dict[str, Any]:
    """Per variant: the median, quartiles and count of the participants' medians."""
    out: dict[str, dict[str, Any]] = {}
    for v in wide.columns:
        x = wide[v].dropna().to_numpy()
        if x.size == 0:
            out[v] = {"n": 0, "median": None, "q1": None, "q3": None}
            continue
        q1, med, q3 = np.quantile(x, [0.25, 0.5, 0.75]) if np.isfinite(x).all() else \
            (math.nan, float(np.median(x)), math.nan)
        out[v] = {"n": int(x.size), "median": fin(med), "q1": fin(q1), "q3": fin(q3)}
    return out
