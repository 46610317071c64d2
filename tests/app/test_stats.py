"""app.analysis.paper_stats against independent computations (brute force, hand arithmetic, numpy/scipy)."""

from __future__ import annotations

import json
import math
from itertools import combinations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps
from scipy.special import ndtr

from app.analysis import paper_stats as stats


def brute_u(a, b):
    """U of a: count of pairs a_i > b_j plus half the ties, by explicit enumeration."""
    return sum(1.0 if x > y else 0.5 if x == y else 0.0 for x in a for y in b)


def exact_p_by_enumeration(a, b):
    """Two-sided exact p: enumerate every split of the pooled sample (no ties)."""
    pooled = list(a) + list(b)
    n, na = len(pooled), len(a)
    u_obs = brute_u(a, b)
    mean = na * (n - na) / 2.0
    dev_obs = abs(u_obs - mean)
    hits = total = 0
    for idx in combinations(range(n), na):
        s = set(idx)
        aa = [pooled[i] for i in idx]
        bb = [pooled[i] for i in range(n) if i not in s]
        total += 1
        if abs(brute_u(aa, bb) - mean) >= dev_obs - 1e-12:
            hits += 1
    return min(1.0, hits / total)


def asymptotic_p_by_hand(a, b):
    """Normal approximation with tie correction and continuity correction 0.5."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n1, n2 = a.size, b.size
    n = n1 + n2
    u = brute_u(a, b)
    mu = n1 * n2 / 2.0
    _, counts = np.unique(np.concatenate([a, b]), return_counts=True)
    tie = (counts**3 - counts).sum()
    sigma = math.sqrt(n1 * n2 / 12.0 * ((n + 1) - tie / (n * (n - 1))))
    z = (abs(u - mu) - 0.5) / sigma
    return 2.0 * (1.0 - ndtr(z))


# ----------------------------------------------------------------------------- Mann–Whitney


def test_u_and_r_by_brute_force_and_sign_convention():
    a = [1.0, 2.0, 3.0, 4.0]  # baseline
    b = [3.0, 5.0, 6.0, 7.0, 8.0]  # "predictive", clearly larger
    u, p, r = stats.mann_whitney(a, b)
    assert u == brute_u(a, b) == 1.5  # 4 > 3 counts 1, the tie 3 = 3 counts 1/2
    assert r == pytest.approx(1 - 2 * 1.5 / 20) == 0.85  # positive: b tends larger
    u2, p2, r2 = stats.mann_whitney(b, a)
    assert u2 == brute_u(b, a) == 18.5
    assert r2 == pytest.approx(-r)
    assert p2 == pytest.approx(p)


def test_exact_p_matches_enumeration():
    a = [0.3, 1.2, 2.5, 4.1]
    b = [1.0, 3.3, 5.2, 6.0, 7.7]
    assert stats.mw_method(np.array(a), np.array(b)) == "exact"
    _, p, _ = stats.mann_whitney(a, b)
    assert p == pytest.approx(exact_p_by_enumeration(a, b), rel=1e-12)


def test_asymptotic_p_with_ties_matches_hand_formula():
    rng = np.random.default_rng(3)
    a = rng.integers(1, 6, size=25).astype(float)
    b = rng.integers(2, 6, size=30).astype(float)
    assert stats.mw_method(a, b) == "asymptotic"
    u, p, r = stats.mann_whitney(a, b)
    assert u == brute_u(a, b)
    assert p == pytest.approx(asymptotic_p_by_hand(a, b), rel=1e-9)
    ref = sps.mannwhitneyu(a, b, alternative="two-sided")
    assert p == pytest.approx(ref.pvalue, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(1, 5), min_size=1, max_size=12),
    st.lists(st.integers(1, 5), min_size=1, max_size=12),
)
def test_u_property_brute_force(a, b):
    u, p, r = stats.mann_whitney(a, b)
    assert u == pytest.approx(brute_u(a, b))
    assert -1.0 <= r <= 1.0
    assert r == pytest.approx((brute_u(b, a) - brute_u(a, b)) / (len(a) * len(b)))
    assert 0.0 <= p <= 1.0


def test_mann_whitney_empty_and_missing():
    with pytest.raises(stats.Undefined):
        stats.mann_whitney([], [1, 2])
    u, _, _ = stats.mann_whitney([1.0, None, float("nan"), 2.0], [3.0, 4.0])
    assert u == 0.0  # None/NaN dropped, 2 x 2 pairs all a < b
    with pytest.raises(ValueError, match="a"):
        stats.mann_whitney(["x"], [1.0])


def test_compare_small_groups_reason():
    cell = stats.compare([1.0], [2.0, 3.0])
    assert cell["U"] is None and cell["p"] is None and cell["r_rb"] is None
    assert "at least 2" in cell["reason"]
    assert cell["n_a"] == 1 and cell["n_b"] == 2


def test_inf_is_ranked_not_dropped():
    a = [1.0, 2.0, 3.0]
    b = [4.0, math.inf, 5.0]
    u, p, r = stats.mann_whitney(a, b)
    assert u == 0.0 and r == 1.0
    assert p == pytest.approx(exact_p_by_enumeration(a, [4.0, 6.0, 5.0]))


# ----------------------------------------------------------------------------- Cronbach's alpha


def test_cronbach_alpha_hand_computed():
    # 4 respondents x 3 items.
    items = [[1, 2, 2],
             [2, 2, 3],
             [3, 4, 3],
             [4, 4, 5]]
    # item means: 2.5, 3, 3.25
    # item 1 deviations -1.5,-.5,.5,1.5 -> SS = 2.25+.25+.25+2.25 = 5     -> s2 = 5/3
    # item 2 deviations -1,-1,1,1       -> SS = 4                         -> s2 = 4/3
    # item 3 deviations -1.25,-.25,-.25,1.75 -> SS = 1.5625+.0625+.0625+3.0625 = 4.75 -> s2 = 4.75/3
    # sum of item variances = (5 + 4 + 4.75)/3 = 13.75/3
    # totals: 5, 7, 10, 13; mean 8.75; deviations -3.75,-1.75,1.25,4.25
    #   SS = 14.0625 + 3.0625 + 1.5625 + 18.0625 = 36.75 -> s2 = 36.75/3
    # alpha = 3/2 * (1 - 13.75/36.75) = 1.5 * 23/36.75 = 34.5/36.75
    expected = 34.5 / 36.75
    assert stats.cronbach_alpha(items) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(0.938775510, rel=1e-8)


def test_cronbach_alpha_edges():
    with pytest.raises(stats.Undefined, match="at least 2"):
        stats.cronbach_alpha([[1, 2, 3, 4]])
    with pytest.raises(stats.Undefined, match="constant"):
        stats.cronbach_alpha([[3, 3], [3, 3], [3, 3]])
    with pytest.raises(ValueError, match="items"):
        stats.cronbach_alpha([[1], [2]])
    with pytest.raises(ValueError, match="items"):
        stats.cronbach_alpha([1, 2, 3])
    # One constant item is allowed: it adds nothing to either variance.
    a = stats.cronbach_alpha([[1, 3], [2, 3], [3, 3]])
    # k=2: s2 items = 1 + 0, s2 total = 1 -> alpha = 2 * (1 - 1) = 0
    assert a == pytest.approx(0.0)
    # Rows with a missing value are dropped.
    full = [[1, 2, 2], [2, 2, 3], [3, 4, 3], [4, 4, 5]]
    assert stats.cronbach_alpha(full + [[np.nan, 1, 1]]) == pytest.approx(stats.cronbach_alpha(full))


# ----------------------------------------------------------------------------- correlations


def test_item_correlations_vs_numpy_and_scipy():
    rng = np.random.default_rng(7)
    base = rng.normal(size=40)
    items = np.column_stack([np.clip(np.round(3 + base + rng.normal(scale=s, size=40)), 1, 5)
                             for s in (0.5, 0.8, 1.0, 1.5)])
    out = stats.item_correlations(items, stats.RATINGS)
    ref_p = np.corrcoef(items, rowvar=False)
    ref_s = sps.spearmanr(items).statistic
    for i in range(4):
        for j in range(4):
            assert out["pearson"][i][j] == pytest.approx(ref_p[i, j], rel=1e-10)
            assert out["spearman"][i][j] == pytest.approx(ref_s[i, j], rel=1e-10)
    assert len(out["pairs"]) == 6
    assert out["pairs"][0]["a"] == "comfort" and out["pairs"][0]["b"] == "smoothness"


def test_item_correlations_constant_item():
    items = [[1, 3, 2], [2, 3, 4], [3, 3, 5], [4, 3, 4]]
    out = stats.item_correlations(items, ["a", "b", "c"])
    assert out["pearson"][0][1] is None and out["spearman"][1][2] is None
    reasons = {(p["a"], p["b"]): p["reason"] for p in out["pairs"]}
    assert reasons[("a", "b")] == "b is constant"
    assert reasons[("a", "c")] is None
    assert out["pearson"][0][2] == pytest.approx(np.corrcoef([1, 2, 3, 4], [2, 4, 5, 4])[0, 1])


def test_item_correlations_too_few():
    out = stats.item_correlations([[1, 2], [2, 3]], ["a", "b"])
    assert out["pearson"][0][1] is None
    assert "at least 3" in out["pairs"][0]["reason"]


# ----------------------------------------------------------------------------- summaries


def test_summarize_matches_numpy():
    x = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0, None, float("nan")]
    s = stats.summarize(x)
    clean = np.array([3, 1, 4, 1, 5, 9, 2, 6], float)
    assert s["n"] == 8 and s["n_missing"] == 2
    assert s["median"] == np.median(clean)
    q1, q3 = np.percentile(clean, [25, 75])
    assert s["q1"] == pytest.approx(q1) and s["q3"] == pytest.approx(q3)
    assert s["iqr"] == pytest.approx(q3 - q1)
    assert s["min"] == 1.0 and s["max"] == 9.0 and s["mean"] == pytest.approx(clean.mean())


def test_summarize_empty_and_inf():
    s = stats.summarize([])
    assert s["n"] == 0 and s["median"] is None
    s = stats.summarize([1.0, 2.0, math.inf])
    assert s["n"] == 3 and s["n_inf"] == 1
    assert s["median"] == 2.0 and s["max"] is None and s["mean"] is None
    assert s["q3"] is None  # between 2 and inf
    json.dumps(s, allow_nan=False)


# ----------------------------------------------------------------------------- the study


def make_trials(rng, n_participants=6, blinded=False, simulated=False):
    trials = []
    for p in range(n_participants):
        for order, variant in enumerate(stats.VARIANTS * 2):
            shift = {"SFM": 0.0, "PSFM": 0.2, "TSFM": 0.8, "PTSFM": 1.0}[variant]
            tr = {
                "participant_code": f"P{p:02d}", "order": order, "state": "rated",
                "metrics": {"T_p": 2.0 + shift + rng.normal(scale=0.3),
                            "v_vic": 1.0 - shift / 2 + rng.normal(scale=0.1),
                            "D_min": 1.0 + shift + rng.normal(scale=0.2),
                            "D_lat": 1.1 + shift + rng.normal(scale=0.2),
                            "rho_max": abs(rng.normal(0.5, 0.2)), "path_length": 8.0},
                "ratings": {k: int(rng.integers(1, 6)) for k in stats.RATINGS},
                "simulated": simulated,
            }
            if blinded:
                tr["variant"] = None
                tr["variant_code"] = "ABCD"[stats.VARIANTS.index(variant)]
            else:
                tr["variant"] = variant
            trials.append(tr)
    return trials


def test_compute_results_against_independent_computation():
    rng = np.random.default_rng(11)
    trials = make_trials(rng)
    # Trials that must not count.
    trials.append({"participant_code": "P00", "order": 99, "variant": "SFM", "state": "aborted",
                   "metrics": {"T_p": 100.0}, "ratings": None})
    trials.append({"participant_code": "P00", "order": 98, "variant": "PSFM", "state": "invalid",
                   "metrics": {"T_p": -5.0}, "ratings": {k: 1 for k in stats.RATINGS}})
    finished = {"participant_code": "P01", "order": 97, "variant": "SFM", "state": "finished",
                "metrics": {"T_p": 0.1, "v_vic": 1.0, "D_min": 1.0, "D_lat": 1.0, "rho_max": 0.1},
                "ratings": None}
    trials.append(finished)
    res = stats.compute_results(trials)
    json.dumps(res, allow_nan=False)

    assert res["variants"] == list(stats.VARIANTS)
    assert res["counts"]["by_state"] == {"rated": 48, "aborted": 1, "invalid": 1, "finished": 1}
    assert res["counts"]["by_variant"]["SFM"] == {"trials": 14, "with_metrics": 13, "rated": 12}

    def col(variant, key, src, states):
        return [t[src][key] for t in trials if t["variant"] == variant and t["state"] in states
                and t[src] is not None]

    # Metrics include the finished trial; ratings do not.
    sfm_tp = col("SFM", "T_p", "metrics", {"rated", "finished"})
    assert len(sfm_tp) == 13 and 0.1 in sfm_tp
    assert res["summaries"]["SFM"]["T_p"]["median"] == pytest.approx(np.median(sfm_tp))
    assert res["summaries"]["SFM"]["comfort"]["n"] == 12

    rows = {r["key"]: r for r in res["table2"]["rows"]}
    assert list(rows) == list(stats.RATINGS + stats.METRICS)
    for key in stats.RATINGS + stats.METRICS:
        src = "ratings" if key in stats.RATINGS else "metrics"
        states = {"rated"} if src == "ratings" else {"rated", "finished"}
        for a, b in stats.COMPARISONS:
            xa, xb = col(a, key, src, states), col(b, key, src, states)
            cell = rows[key]["cells"][f"{a} vs {b}"]
            ref = sps.mannwhitneyu(xa, xb, alternative="two-sided")
            assert cell["U"] == pytest.approx(brute_u(xa, xb))
            assert cell["p"] == pytest.approx(ref.pvalue, rel=1e-10)
            assert cell["r_rb"] == pytest.approx(1 - 2 * brute_u(xa, xb) / (len(xa) * len(xb)))
            assert (cell["n_a"], cell["n_b"]) == (len(xa), len(xb))

    # TSFM/PTSFM got a +0.8 shift in T_p: PSFM-vs-SFM small, and the clear trend direction.
    assert rows["D_min"]["cells"]["SFM vs PSFM"]["r_rb"] > 0

    items = np.array([[t["ratings"][k] for k in stats.RATINGS] for t in trials if t["state"] == "rated"],
                     float)
    k = 4
    alpha_ref = k / (k - 1) * (1 - items.var(axis=0, ddof=1).sum() / items.sum(axis=1).var(ddof=1))
    assert res["cronbach_alpha"]["value"] == pytest.approx(alpha_ref)
    assert res["cronbach_alpha"]["n"] == 48
    ref_corr = np.corrcoef(items, rowvar=False)
    assert res["correlations"]["pearson"][0][3] == pytest.approx(ref_corr[0, 3])


def test_compute_results_blinded_and_empty():
    rng = np.random.default_rng(5)
    res = stats.compute_results(make_trials(rng, n_participants=2, blinded=True, simulated=True))
    assert res["blinded"] and res["simulated"]
    assert res["variants"] == ["A", "B", "C", "D"]
    cell = res["table2"]["rows"][0]["cells"]["SFM vs PSFM"]
    assert cell["p"] is None and "blinded" in cell["reason"]

    empty = stats.compute_results([])
    json.dumps(empty, allow_nan=False)
    assert empty["variants"] == []
    assert empty["cronbach_alpha"]["value"] is None
    assert "at least 2" in empty["cronbach_alpha"]["reason"]
    assert all(c["reason"] for r in empty["table2"]["rows"] for c in r["cells"].values())

    with pytest.raises(ValueError, match=r"trials\[0\].variant"):
        stats.compute_results([{"state": "rated"}])


def test_compute_results_constant_ratings_json_safe():
    trials = [{"participant_code": "P1", "order": i, "variant": v, "state": "rated",
               "metrics": {"T_p": math.inf, "v_vic": 1.0, "D_min": 1.0, "D_lat": 1.0, "rho_max": 0.0},
               "ratings": {k: 3 for k in stats.RATINGS}}
              for i, v in enumerate(stats.VARIANTS * 3)]
    res = stats.compute_results(trials)
    json.dumps(res, allow_nan=False)
    assert res["cronbach_alpha"]["value"] is None and "constant" in res["cronbach_alpha"]["reason"]
    assert all(p["pearson"] is None for p in res["correlations"]["pairs"])
    cell = res["table2"]["rows"][0]["cells"]["SFM vs PSFM"]
    assert cell["p"] == 1.0 and cell["r_rb"] == 0.0  # all ties: no difference
    assert res["summaries"]["SFM"]["T_p"]["median"] is None
    assert res["summaries"]["SFM"]["T_p"]["n_inf"] == 3
