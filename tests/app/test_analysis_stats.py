"""Every statistic of the repeated-measures analysis equals scipy / statsmodels called
directly on the same data (or a closed form), with the per-participant medians computed
independently by plain loops."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from scipy import stats as sps
from statsmodels.miscmodels.ordinal_model import OrderedModel
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.power import TTestPower

from app.analysis import bootstrap, power, repeated
from app.analysis.analyze import analyze
from app.analysis.paper_stats import cronbach_alpha
from app.analysis.tidy import from_records
from tests.app.analysis_support import RATING_KEYS, VARIANTS, medians_by_hand, records


@pytest.fixture(scope="module")
def study():
    rows = records(participants=8, repeats=3, seed=4)
    table = from_records(rows)
    return rows, table, analyze(table, n_resamples=400).as_dict()


def _pair(a, key, x, y):
    return next(t for t in a["paired"] if t["key"] == key and (t["a"], t["b"]) == (x, y))


def test_paired_tests_equal_scipy_wilcoxon_on_participant_medians(study):
    rows, _, a = study
    for key in ("T_p", "D_min"):
        for x, y, _ in repeated.DESIGN_PAIRS:
            ma, mb = medians_by_hand(rows, key, x), medians_by_hand(rows, key, y)
            parts = sorted(ma)
            xa, xb = np.array([ma[p] for p in parts]), np.array([mb[p] for p in parts])
            ref = sps.wilcoxon(xb, xa)  # d = xb − xa, scipy's defaults
            t = _pair(a, key, x, y)
            assert t["n"] == len(parts) and t["method"] == "exact"
            assert t["W"] == pytest.approx(ref.statistic, abs=1e-12)
            assert t["p"] == pytest.approx(ref.pvalue, rel=1e-12)
            assert t["median_diff"] == pytest.approx(np.median(xb - xa), abs=1e-12)
            # r_rb = (T+ − T−)/(T+ + T−) with T+ from scipy's one-sided statistic.
            t_plus = sps.wilcoxon(xb - xa, alternative="greater").statistic
            total = len(parts) * (len(parts) + 1) / 2
            assert t["r_rb"] == pytest.approx((2 * t_plus - total) / total, abs=1e-12)


def test_tied_ratings_use_the_exhaustive_sign_flip_p_that_scipy_gives():
    rng = np.random.default_rng(0)
    for _ in range(25):
        d = rng.integers(-3, 4, rng.integers(3, 13)) / 2
        if not (d != 0).any():
            continue
        t = repeated.paired_test(np.zeros(d.size), d)
        ref = sps.wilcoxon(d, method=sps.PermutationMethod())
        assert t.method == "sign-flip"
        assert t.p == pytest.approx(ref.pvalue, rel=1e-12)
        assert pytest.approx(ref.statistic) == t.W


def test_rank_biserial_with_zeros_and_ties_matches_its_definition():
    d = np.array([0.0, 0.5, -0.5, 1.0, 1.0, -2.0, 0.0, 3.0])
    nz = d[d != 0]
    ranks = sps.rankdata(np.abs(nz))
    want = (ranks[nz > 0].sum() - ranks[nz < 0].sum()) / ranks.sum()
    assert repeated.rank_biserial_paired(d) == pytest.approx(want)
    assert bootstrap.rank_biserial_axis(np.stack([d, d[::-1]]))[0] == pytest.approx(want)
    assert bootstrap.rank_biserial_axis(np.stack([d, d[::-1]]))[1] == pytest.approx(want)


def test_friedman_and_kendalls_w_equal_scipy_and_the_closed_form(study):
    rows, _, a = study
    key = "T_p"
    med = {v: medians_by_hand(rows, key, v) for v in VARIANTS}
    parts = sorted(med["SFM"])
    order = ["SFM", "PSFM", "TSFM", "PTSFM"]
    m = np.array([[med[v][p] for v in order] for p in parts])
    ref = sps.friedmanchisquare(*m.T)
    f = a["friedman"][key]
    assert f["chi2"] == pytest.approx(ref.statistic, rel=1e-12)
    assert f["p"] == pytest.approx(ref.pvalue, rel=1e-12)
    n, k = m.shape
    rank_sums = sps.rankdata(m, axis=1).sum(axis=0)
    w = 12 * ((rank_sums - rank_sums.mean()) ** 2).sum() / (n ** 2 * (k ** 3 - k))  # no ties
    assert f["kendall_w"] == pytest.approx(w, rel=1e-12)


def test_holm_adjustment_is_statsmodels_over_every_paired_test_shown(study):
    _, _, a = study
    ps = [t["p"] for t in a["paired"] if t["p"] is not None]
    want = multipletests(ps, method="holm")[1]
    got = [t["p_holm"] for t in a["paired"] if t["p"] is not None]
    assert got == pytest.approx(list(want), rel=1e-12)
    # Holm by hand: step-down, monotone, capped at 1.
    idx = np.argsort(ps)
    hand = np.empty(len(ps))
    running = 0.0
    for rank, i in enumerate(idx):
        running = max(running, min(1.0, (len(ps) - rank) * ps[i]))
        hand[i] = running
    assert got == pytest.approx(list(hand), rel=1e-12)


def _model_frame(rows, key):
    df = pd.DataFrame(rows)
    df[key] = df[key].astype(float)
    df["pttc_on"] = df["variant"].isin(["TSFM", "PTSFM"]).astype(float)
    df["pred_on"] = df["variant"].isin(["PSFM", "PTSFM"]).astype(float)
    df["t"] = df["pttc_on"] - 0.5
    df["q"] = df["pred_on"] - 0.5
    df["r"] = df["round"].astype(float) - 1
    return df


def test_mixed_model_equals_statsmodels_mixedlm_and_the_balanced_closed_form(study):
    rows, _, a = study
    df = _model_frame(rows, "T_p")
    ref = smf.mixedlm("T_p ~ t * q + r", df, groups=df["participant"]).fit(reml=True)
    terms = {t["term"]: t for t in a["factorial"]["T_p"]["terms"]}
    for ours, theirs in (("pttc", "t"), ("prediction", "q"), ("pttc:prediction", "t:q"), ("round", "r")):
        assert terms[ours]["estimate"] == pytest.approx(ref.fe_params[theirs], abs=1e-6)
        assert terms[ours]["se"] == pytest.approx(ref.bse_fe[theirs], rel=1e-4)
        assert terms[ours]["p"] == pytest.approx(ref.pvalues[theirs], rel=1e-3, abs=1e-9)
        lo, hi = ref.conf_int().loc[theirs]
        assert (terms[ours]["ci_low"], terms[ours]["ci_high"]) == pytest.approx((lo, hi), abs=1e-5)
    # Balanced within-participant design: the PTTC main effect is the difference of means.
    diff = df.loc[df.pttc_on == 1, "T_p"].mean() - df.loc[df.pttc_on == 0, "T_p"].mean()
    assert terms["pttc"]["estimate"] == pytest.approx(diff, abs=1e-6)


def test_ordinal_model_equals_statsmodels_orderedmodel_with_clustered_errors(study):
    rows, _, a = study
    df = _model_frame(rows, "comfort")
    exog = pd.DataFrame({"t": df.t, "q": df.q, "tq": df.t * df.q, "r": df.r})
    ref = OrderedModel(df["comfort"].astype(int), exog, distr="logit").fit(
        method="bfgs", disp=False, maxiter=500, cov_type="cluster",
        cov_kwds={"groups": pd.factorize(df["participant"])[0]})
    terms = {t["term"]: t for t in a["factorial"]["comfort"]["terms"]}
    for i, ours in enumerate(("pttc", "prediction", "pttc:prediction", "round")):
        assert terms[ours]["estimate"] == pytest.approx(ref.params.iloc[i], abs=1e-4)
        assert terms[ours]["se"] == pytest.approx(ref.bse.iloc[i], rel=1e-3)
        assert terms[ours]["p"] == pytest.approx(ref.pvalues.iloc[i], rel=1e-2, abs=1e-6)


def test_order_effects_equal_a_direct_mixedlm_with_position_and_preceding_variant(study):
    rows, table, a = study
    df = table.frame[table.frame["previous"] != ""].copy()
    ref = smf.mixedlm("T_p ~ C(variant) + position + C(previous)", df, groups=df["participant"]).fit(reml=True)
    o = a["order"]["T_p"]
    assert o["position_slope"] == pytest.approx(ref.fe_params["position"], abs=1e-6)
    assert o["position_p"] == pytest.approx(ref.pvalues["position"], rel=1e-3)
    names = [n for n in ref.fe_params.index if n.startswith("C(previous)")]
    b = ref.fe_params[names].to_numpy()
    cov = ref.cov_params().loc[names, names].to_numpy()
    chi2 = float(b @ np.linalg.solve(cov, b))
    assert o["previous_df"] == len(names) == 3
    assert o["previous_chi2"] == pytest.approx(chi2, rel=1e-4)
    assert o["previous_p"] == pytest.approx(sps.chi2.sf(chi2, len(names)), rel=1e-3)
    # The preceding variant is the participant's previous trial by order.
    first = table.frame.sort_values("order").groupby("participant").head(2)
    for _, g in first.groupby("participant"):
        assert g["previous"].iloc[0] == "" and g["previous"].iloc[1] == g["variant"].iloc[0]


def test_bootstrap_cis_equal_scipy_bootstrap_resampling_participants(study):
    rows, table, a = study
    ma, mb = medians_by_hand(rows, "T_p", "SFM"), medians_by_hand(rows, "T_p", "TSFM")
    d = np.array([mb[p] - ma[p] for p in sorted(ma)])
    ref = sps.bootstrap((d,), np.median, n_resamples=400, method="percentile",
                        rng=np.random.default_rng(0))
    t = _pair(a, "T_p", "SFM", "TSFM")
    assert t["median_diff_ci"] == pytest.approx([ref.confidence_interval.low, ref.confidence_interval.high])
    # α: the vectorised pooled-moments statistic equals recomputing α on the drawn
    # participants' trials (scipy's non-vectorised bootstrap, same seed).
    groups = [g[list(RATING_KEYS)].to_numpy() for _, g in table.frame.groupby("participant")]
    ref = sps.bootstrap((np.arange(len(groups)),),
                        lambda ix: cronbach_alpha(np.concatenate([groups[int(i)] for i in ix])),
                        n_resamples=400, vectorized=False, method="percentile",
                        rng=np.random.default_rng(0))
    al = a["reliability"]["alpha"]
    assert al["value"] == pytest.approx(cronbach_alpha(table.frame[list(RATING_KEYS)].to_numpy()))
    assert al["ci"] == pytest.approx([ref.confidence_interval.low, ref.confidence_interval.high], rel=1e-9)


def test_icc_equals_the_one_way_anova_estimator_on_balanced_data(study):
    _, table, a = study
    for key in RATING_KEYS:
        df = table.frame[["participant", key]]
        groups = [g[key].to_numpy() for _, g in df.groupby("participant")]
        k = len(groups[0])
        grand = df[key].mean()
        msb = k * sum((g.mean() - grand) ** 2 for g in groups) / (len(groups) - 1)
        msw = sum(((g - g.mean()) ** 2).sum() for g in groups) / (len(df) - len(groups))
        icc = (msb - msw) / (msb + (k - 1) * msw)
        if icc > 0:  # REML = ANOVA estimator away from the boundary
            assert a["reliability"]["icc"][key]["icc"] == pytest.approx(icc, rel=1e-4)


def test_mde_gives_80_percent_power_by_the_noncentral_t_closed_form():
    for n in (6, 10, 24):
        dz = power.mde_paired(n)
        n_eff = n * 3 / math.pi
        crit = sps.t.ppf(0.975, n_eff - 1)
        nc = dz * math.sqrt(n_eff)
        pw = sps.nct.sf(crit, n_eff - 1, nc) + sps.nct.cdf(-crit, n_eff - 1, nc)
        assert pw == pytest.approx(0.8, abs=1e-6)
        assert TTestPower().power(dz, n_eff, 0.05) == pytest.approx(0.8, abs=1e-6)
    assert math.isnan(power.mde_paired(2))
    se = 0.1
    assert power.mde_coefficient(se) == pytest.approx((sps.norm.ppf(0.975) + sps.norm.ppf(0.8)) * se)
    # Power counts both tails; the far one adds ~1e-6 at the MDE.
    assert power.power_coefficient(power.mde_coefficient(se), se) == pytest.approx(0.8, abs=1e-5)


def test_blinded_study_shows_letters_and_gives_reasons_instead_of_the_model():
    a = analyze(from_records(records(participants=5, repeats=2, blinded=True)), n_resamples=200).as_dict()
    assert a["blinded"] and a["variants"] == ["A", "B", "C", "D"]
    assert {(t["a"], t["b"]) for t in a["paired"] if t["key"] == "T_p"} == {
        ("A", "B"), ("A", "C"), ("A", "D"), ("B", "C"), ("B", "D"), ("C", "D")}
    assert all(set(v) <= set("ABCD") for k in a["medians"] for v in a["medians"][k].values())
    assert "blinded" in a["factorial"]["T_p"]["reason"] and a["factorial"]["T_p"]["terms"] == []
    assert a["order"]["T_p"]["reason"] is None  # the carry-over check needs no unblinding


def test_too_few_participants_give_reasons_never_errors():
    rows = [r for r in records(participants=2, repeats=1) if r["participant"] == "S01"]
    a = analyze(from_records(rows), n_resamples=100).as_dict()
    t = _pair(a, "T_p", "SFM", "TSFM")
    assert t["p"] is None and "at least 2 participants" in t["reason"]
    assert a["friedman"]["T_p"]["p"] is None and a["friedman"]["T_p"]["reason"]
    assert "at least 3 participants" in a["factorial"]["T_p"]["reason"]
    assert a["reliability"]["alpha"]["ci"] == [None, None]
    assert a["reliability"]["icc"]["comfort"]["reason"]
    one = analyze(from_records(rows[:1]), n_resamples=50).as_dict()
    assert one["variants"] == ["SFM"] or len(one["variants"]) == 1
    assert one["paired"] == [] and one["friedman"]["T_p"]["reason"]
