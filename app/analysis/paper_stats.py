"""Study statistics: the paper's Table II, Cronbach's α and item correlations (§V-C).

Pure functions over plain Python/numpy data; nothing here touches storage.

Mann–Whitney convention (used everywhere in pedsafe)
----------------------------------------------------
``mann_whitney(a, b)`` is two-sided. ``U`` is scipy's statistic for the *first*
sample, ``U_a = #{(i, j): a_i > b_j} + ½ #{a_i = b_j}``, and the rank-biserial
correlation is

    r_rb = 1 − 2 U_a / (n_a n_b) = (U_b − U_a) / (n_a n_b)  ∈ [−1, 1],

so **r_rb > 0 means values in ``b`` tend to be larger than in ``a``**. Table II is
computed as ``mann_whitney(baseline, predictive)`` — SFM vs PSFM and TSFM vs PTSFM —
so a positive r_rb says the predictive variant scored higher. That matches the
paper's reading of its Table II (smoothness, SFM vs PSFM: r = 0.16, "smoother
movement for PSFM"; comfort, TSFM vs PTSFM: r = −0.12, TSFM rated best). For the
metrics "higher" is not always "better" (a higher T_p is safer, a higher v_vic
is faster near the pedestrian): r_rb only says which way the values lie.

The p-value follows scipy's own automatic choice, made explicit and reported:
``exact`` when there are no ties and the smaller sample has ≤ 8 values (or both
≤ 8), otherwise ``asymptotic`` (normal approximation with tie correction and
continuity correction).

Which trials count
------------------
Objective metrics come from trials in state ``finished`` or ``rated`` that carry
metrics; ratings from trials in state ``rated`` with all four items present.
Aborted, invalid, interrupted and scheduled trials never count. Missing values
(None/NaN) are dropped per key; ``T_p = +inf`` (never on a collision course) is
kept: ranks handle it, and a non-finite median/quantile is reported as None.
Cronbach's α and the item correlations use rated trials with all four items
(listwise deletion).

Everything returned by ``compute_results`` is JSON-safe: no NaN or inf, None
with a ``reason`` wherever a statistic is undefined.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from itertools import combinations
from typing import Any

import numpy as np
from scipy import stats as sps

from app.common.finite import finite_or_none

METRICS: tuple[str, ...] = ("T_p", "v_vic", "D_min", "D_lat", "rho_max")
RATINGS: tuple[str, ...] = ("comfort", "smoothness", "distance", "speed")
VARIANTS: tuple[str, ...] = ("SFM", "PSFM", "TSFM", "PTSFM")
COMPARISONS: tuple[tuple[str, str], ...] = (("SFM", "PSFM"), ("TSFM", "PTSFM"))

LABELS: dict[str, str] = {
    "T_p": "Minimum PTTC T_p [s]",
    "v_vic": "Speed in vicinity v_vic [m/s]",
    "D_min": "Minimum distance D_min [m]",
    "D_lat": "Lateral distance D_lat [m]",
    "rho_max": "Maximum curvature ρ_max [1/m]",
    "comfort": "Interaction comfort",
    "smoothness": "Movement smoothness",
    "distance": "Distance appropriateness",
    "speed": "Speed comfort",
}

METRIC_STATES = frozenset({"finished", "rated"})
RATED_STATE = "rated"
MIN_N = 2  # per group, below which a test or summary spread is not reported

CONVENTION = (
    "Mann–Whitney U, two-sided (scipy.stats.mannwhitneyu). U is the first "
    "(baseline) variant's statistic; r_rb = 1 − 2U/(n1·n2), positive when the second "
    "(predictive) variant's values tend to be larger. p: exact without ties when a "
    "group has ≤ 8 values, otherwise normal approximation with tie and continuity "
    "correction."
)


class Undefined(ValueError):
    """A statistic is not defined for this data; the message is the reason."""


# ----------------------------------------------------------------------------- helpers




def _clean(values: Iterable[Any], name: str = "values") -> np.ndarray:
    """1-D float array without None/NaN (inf is kept)."""
    out = []
    for v in values:
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name}: expected numbers, got {type(v).__name__}")
        fv = float(v)
        if not math.isnan(fv):
            out.append(fv)
    return np.asarray(out, dtype=float)


# ----------------------------------------------------------------------------- tests


def mann_whitney(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Two-sided Mann–Whitney U test of ``a`` against ``b``.

    Returns ``(U, p, r_rb)`` with U the statistic of ``a`` (pairs a > b, ties ½),
    ``r_rb = 1 − 2U/(n_a n_b)`` (> 0: ``b`` tends larger) and the two-sided p-value
    (method: see ``mw_method``). Raises ``Undefined`` if a sample is empty.
    """
    x = _clean(a, "a")
    y = _clean(b, "b")
    if x.size == 0 or y.size == 0:
        raise Undefined(f"needs at least one value per group (n_a={x.size}, n_b={y.size})")
    method = mw_method(x, y)
    res = sps.mannwhitneyu(x, y, alternative="two-sided", method=method, use_continuity=True)
    u = float(res.statistic)
    r_rb = 1.0 - 2.0 * u / (x.size * y.size)
    return u, float(res.pvalue), r_rb


def mw_method(a: np.ndarray, b: np.ndarray) -> str:
    """The p-value method ``mann_whitney`` uses: "exact" or "asymptotic"."""
    pooled = np.concatenate([a, b])
    ties = np.unique(pooled).size < pooled.size
    if (a.size > 8 and b.size > 8) or ties:
        return "asymptotic"
    return "exact"


def compare(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """JSON-safe Table II cell: U, p, r_rb, n_a, n_b, method, medians, reason."""
    x = _clean(a, "a")
    y = _clean(b, "b")
    cell: dict[str, Any] = {
        "U": None, "p": None, "r_rb": None, "n_a": int(x.size), "n_b": int(y.size),
        "method": None, "reason": None,
    }
    if x.size < MIN_N or y.size < MIN_N:
        cell["reason"] = f"needs at least {MIN_N} values per group (n_a={x.size}, n_b={y.size})"
        return cell
    u, p, r = mann_whitney(x, y)
    cell.update(U=finite_or_none(u), p=finite_or_none(p), r_rb=finite_or_none(r),
                method=mw_method(x, y))
    return cell


# ----------------------------------------------------------------------------- reliability


def _items_matrix(items: Any) -> np.ndarray:
    m = np.asarray(items, dtype=float)
    if m.ndim != 2:
        raise ValueError(f"items: expected a 2-D table (n, k), got shape {m.shape}")
    return m


def cronbach_alpha(items: Any) -> float:
    """Cronbach's α of an (n respondents × k items) table.

    α = k/(k−1) · (1 − Σ_i s²_i / s²_total), with s² the sample variances
    (ddof = 1) of each item and of the row sums. Rows with a missing item are
    dropped. Raises ``ValueError`` for k < 2 and ``Undefined`` for n < 2 or a
    constant total score.
    """
    m = _items_matrix(items)
    n_all, k = m.shape
    if k < 2:
        raise ValueError(f"items: Cronbach's alpha needs at least 2 items, got {k}")
    m = m[~np.isnan(m).any(axis=1)]
    n = m.shape[0]
    if n < 2:
        raise Undefined(f"needs at least 2 complete responses, got {n}")
    item_var = m.var(axis=0, ddof=1).sum()
    total_var = m.sum(axis=1).var(ddof=1)
    if total_var == 0.0:
        raise Undefined("the total score is constant (zero variance)")
    return float(k / (k - 1) * (1.0 - item_var / total_var))


def item_correlations(items: Any, names: Sequence[str] | None = None) -> dict[str, Any]:
    """Pairwise Pearson and Spearman correlations of the columns of ``items`` (n, k).

    Pairwise deletion of missing values. Returns ``{"items": names, "pearson": k×k,
    "spearman": k×k, "pairs": [...]}``; matrix entries are None where undefined
    (a constant column, fewer than 3 pairs); each pair lists r, p and the reason.
    """
    m = _items_matrix(items)
    k = m.shape[1]
    names = list(names) if names is not None else [f"item{i}" for i in range(k)]
    if len(names) != k:
        raise ValueError(f"names: expected {k} names, got {len(names)}")
    pear: list[list[float | None]] = [[1.0 if i == j else None for j in range(k)] for i in range(k)]
    spear: list[list[float | None]] = [[1.0 if i == j else None for j in range(k)] for i in range(k)]
    pairs = []
    for i, j in combinations(range(k), 2):
        ok = ~(np.isnan(m[:, i]) | np.isnan(m[:, j]))
        x, y = m[ok, i], m[ok, j]
        pair: dict[str, Any] = {
            "a": names[i], "b": names[j], "n": int(ok.sum()),
            "pearson": None, "pearson_p": None, "spearman": None, "spearman_p": None,
            "reason": None,
        }
        if x.size < 3:
            pair["reason"] = f"needs at least 3 complete pairs, got {x.size}"
        elif np.ptp(x) == 0 or np.ptp(y) == 0:
            const = names[i] if np.ptp(x) == 0 else names[j]
            pair["reason"] = f"{const} is constant"
        else:
            pr = sps.pearsonr(x, y)
            sr = sps.spearmanr(x, y)
            pair.update(pearson=finite_or_none(pr.statistic), pearson_p=finite_or_none(pr.pvalue),
                        spearman=finite_or_none(sr.statistic), spearman_p=finite_or_none(sr.pvalue))
        pear[i][j] = pear[j][i] = pair["pearson"]
        spear[i][j] = spear[j][i] = pair["spearman"]
        pairs.append(pair)
    return {"items": names, "pearson": pear, "spearman": spear, "pairs": pairs}


# ----------------------------------------------------------------------------- summaries


def summarize(values: Iterable[Any]) -> dict[str, Any]:
    """Median, quartiles (linear interpolation), IQR, min, max, mean and counts.

    None/NaN are dropped (counted in ``n_missing``); +inf counts in ``n`` and
    ``n_inf``. Non-finite results are None. ``n == 0`` gives all None.
    """
    raw = list(values)
    x = _clean(raw)
    out: dict[str, Any] = {
        "n": int(x.size), "n_missing": len(raw) - int(x.size),
        "n_inf": int(np.isinf(x).sum()),
        "median": None, "q1": None, "q3": None, "iqr": None,
        "min": None, "max": None, "mean": None,
    }
    if x.size == 0:
        return out
    xs = np.sort(x)
    with np.errstate(invalid="ignore"):
        q1, med, q3 = (float(_quantile_sorted(xs, q)) for q in (0.25, 0.5, 0.75))
        out.update(
            median=finite_or_none(med), q1=finite_or_none(q1), q3=finite_or_none(q3),
            iqr=finite_or_none(q3 - q1), min=finite_or_none(xs[0]),
            max=finite_or_none(xs[-1]), mean=finite_or_none(xs.mean()),
        )
    return out


def _quantile_sorted(xs: np.ndarray, q: float) -> float:
    # Linear interpolation (numpy's default); written out so inf neighbours give inf, not NaN.
    pos = q * (xs.size - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, xs.size - 1)
    frac = pos - lo
    if frac == 0.0 or xs[lo] == xs[hi]:
        return float(xs[lo])
    return float(xs[lo] + frac * (xs[hi] - xs[lo]))


# ----------------------------------------------------------------------------- the study


def _variant_of(trial: Mapping[str, Any]) -> tuple[str | None, bool]:
    v = trial.get("variant")
    if v:
        return str(getattr(v, "value", v)), False
    code = trial.get("variant_code")
    return (str(code), True) if code else (None, False)


def trial_values(trials: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-variant value lists of the metrics and ratings that count (see module doc).

    Returns ``{"variants": [...], "blinded": bool, "table": {variant: {key: [floats]}},
    "items": [[4 ratings] per rated trial], "counts": {...}}``.
    """
    table: dict[str, dict[str, list[float]]] = {}
    items: list[list[float]] = []
    by_state: dict[str, int] = {}
    by_variant: dict[str, dict[str, int]] = {}
    blinded = False
    simulated = False
    for n, tr in enumerate(trials):
        state = str(tr.get("state", ""))
        by_state[state] = by_state.get(state, 0) + 1
        simulated = simulated or bool(tr.get("simulated", False))
        variant, is_code = _variant_of(tr)
        if variant is None:
            raise ValueError(f"trials[{n}].variant: missing (neither variant nor variant_code)")
        blinded = blinded or is_code
        vt = table.setdefault(variant, {k: [] for k in METRICS + RATINGS})
        vc = by_variant.setdefault(variant, {"trials": 0, "with_metrics": 0, "rated": 0})
        vc["trials"] += 1
        metrics = tr.get("metrics") or {}
        if state in METRIC_STATES and metrics:
            vc["with_metrics"] += 1
            for key in METRICS:
                val = metrics.get(key)
                if val is not None:
                    vt[key].append(float(val))
        ratings = tr.get("ratings") or {}
        if state == RATED_STATE and ratings and all(ratings.get(k) is not None for k in RATINGS):
            vc["rated"] += 1
            row = [float(ratings[k]) for k in RATINGS]
            for key, val in zip(RATINGS, row):
                vt[key].append(val)
            items.append(row)
    known = [v for v in VARIANTS if v in table]
    variants = known + sorted(v for v in table if v not in VARIANTS)
    return {
        "variants": variants, "blinded": blinded, "simulated": simulated,
        "table": {v: table[v] for v in variants}, "items": items,
        "counts": {"trials": len(trials), "by_state": by_state,
                   "by_variant": {v: by_variant[v] for v in variants},
                   "rated_complete": len(items)},
    }


def compute_results(trials: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Everything the results page shows, JSON-safe.

    ``trials``: dicts with ``participant_code``, ``order``, ``variant`` (or
    ``variant_code`` when blinded), ``state``, ``metrics`` {T_p, v_vic, D_min, D_lat,
    rho_max, ...} and ``ratings`` {comfort, smoothness, distance, speed} (None when
    unrated); optional ``simulated``. When only letter codes are known (blinded),
    summaries are per code and Table II is not computed (reason given).
    """
    vals = trial_values(trials)
    table = vals["table"]
    summaries = {v: {k: summarize(table[v][k]) for k in METRICS + RATINGS} for v in vals["variants"]}

    rows = []
    for key in RATINGS + METRICS:
        row: dict[str, Any] = {"key": key, "label": LABELS[key],
                               "kind": "rating" if key in RATINGS else "metric", "cells": {}}
        for a, b in COMPARISONS:
            name = f"{a} vs {b}"
            if vals["blinded"]:
                cell = {"U": None, "p": None, "r_rb": None, "n_a": 0, "n_b": 0,
                        "method": None, "reason": "study is blinded: variants unknown"}
            else:
                cell = compare(table.get(a, {}).get(key, []), table.get(b, {}).get(key, []))
            row["cells"][name] = cell
        rows.append(row)

    items = np.asarray(vals["items"], dtype=float).reshape(-1, len(RATINGS))
    alpha: dict[str, Any] = {"value": None, "n": int(items.shape[0]), "k": len(RATINGS), "reason": None}
    try:
        alpha["value"] = finite_or_none(cronbach_alpha(items))
    except Undefined as exc:
        alpha["reason"] = str(exc)

    return {
        "variants": vals["variants"],
        "blinded": vals["blinded"],
        "simulated": vals["simulated"],
        "metrics": list(METRICS),
        "ratings": list(RATINGS),
        "labels": dict(LABELS),
        "summaries": summaries,
        "table2": {"comparisons": [f"{a} vs {b}" for a, b in COMPARISONS],
                   "rows": rows, "convention": CONVENTION},
        "cronbach_alpha": alpha,
        "correlations": item_correlations(items, RATINGS),
        "counts": vals["counts"],
    }
