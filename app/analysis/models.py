"""The 2×2 factorial (PTTC × prediction) as regression models over every trial.

Metrics: a linear mixed model (``statsmodels`` MixedLM, REML) with a random intercept
per participant and fixed effects PTTC, prediction, their interaction and round::

    y = β0 + β_T·pttc + β_P·prediction + β_TP·pttc·prediction + β_R·(round − 1) + u_participant + ε

pttc and prediction are coded −½ / +½ so β_T and β_P are the main effects averaged over
the other factor (in the measure's unit) and β_TP is the difference of differences.
Only finite values enter (a T_p of +inf, never on a collision course, is left out and
counted). Ratings (ordered 1–5): a cumulative-logit model (``statsmodels``
OrderedModel) with the same fixed effects and participant-clustered (sandwich)
standard errors; its estimates are log cumulative odds ratios. With ten or so
participants clustered errors run small, so the docs say to read them with the
paired tests beside. Estimates carry Wald 95 % CIs and p.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from statsmodels.miscmodels.ordinal_model import OrderedModel

from app.analysis.paper_stats import RATINGS
from app.analysis.repeated import fin
from app.analysis.tidy import TidyTable

TERMS: dict[str, str] = {"pttc": "PTTC", "prediction": "prediction",
                         "pttc:prediction": "PTTC × prediction", "round": "round"}
MIN_GROUPS = 3


def model_frame(table: TidyTable, key: str) -> tuple[pd.DataFrame, int]:
    """Rows with a finite ``key``; round centred on the first (0-based); dropped count."""
    df = table.frame
    have = df[key].notna()
    finite = have & np.isfinite(df[key].where(have, 0.0))
    out = df.loc[finite, ["participant", "variant", "pttc", "prediction", "round", "position",
                          "previous", key]].copy()
    out["round"] = out["round"] - 1
    return out.reset_index(drop=True), int((have & ~finite).sum())


def _reason(table: TidyTable, df: pd.DataFrame) -> str | None:
    if table.blinded:
        return "study is blinded: which letter has PTTC or prediction is unknown"
    if df["participant"].nunique() < MIN_GROUPS:
        return f"needs at least {MIN_GROUPS} participants, got {df['participant'].nunique()}"
    if df["variant"].nunique() < 4:
        return f"needs all four variants, got {', '.join(sorted(df['variant'].unique())) or 'none'}"
    return None


def _fitted(out: dict[str, Any], fit: Callable[[pd.DataFrame, str], Any], df: pd.DataFrame,
            key: str) -> Any | None:
    """``fit(df, key)``, or None with ``out["reason"]`` saying why there is no model: the
    reason already there (blinded, too few participants ...) or the fit's own failure."""
    if out["reason"]:
        return None
    try:
        return fit(df, key)
    except (ValueError, np.linalg.LinAlgError) as exc:
        out["reason"] = f"the model could not be fitted ({exc})"
        return None


def _terms(params: pd.Series, bse: pd.Series, ci: pd.DataFrame, pvalues: pd.Series) -> list[dict]:
    return [{"term": name, "label": TERMS[name], "estimate": fin(params[name]), "se": fin(bse[name]),
             "ci_low": fin(ci.loc[name].iloc[0]), "ci_high": fin(ci.loc[name].iloc[1]),
             "p": fin(pvalues[name])} for name in TERMS if name in params.index]


def fit_mixed(df: pd.DataFrame, key: str, formula_rhs: str = "pttc * prediction + round"):
    """The fitted MixedLM (REML, random intercept per participant) of ``key``."""
    model = smf.mixedlm(f"{key} ~ {formula_rhs}", df, groups=df["participant"])
    best = None
    with warnings.catch_warnings():
        # A participant variance near the boundary (0) warns, and statsmodels' default
        # gradient optimiser can stop short there (a test caught an ICC 2.4× too large);
        # then derivative-free Powell, then Nelder–Mead, and the best REML fit is kept.
        warnings.simplefilter("ignore")
        for method in (None, "powell", "nm"):
            try:
                res = model.fit(reml=True) if method is None else model.fit(reml=True, method=method)
            except (ValueError, np.linalg.LinAlgError):
                continue
            if best is None or (res.converged and (not best.converged or res.llf > best.llf)):
                best = res
            if best.converged:
                break
    if best is None:
        raise ValueError("no optimiser could fit the mixed model")
    return best


def mixed_model(table: TidyTable, key: str) -> dict[str, Any]:
    """The metric's mixed model: terms with estimate, SE, 95 % CI and p; variances."""
    df, dropped = model_frame(table, key)
    out: dict[str, Any] = {"key": key, "model": "linear mixed model (REML), random intercept per participant",
                           "n": int(len(df)), "participants": int(df["participant"].nunique()),
                           "dropped_nonfinite": dropped, "terms": [], "participant_var": None,
                           "residual_var": None, "converged": None, "reason": _reason(table, df)}
    res = _fitted(out, fit_mixed, df, key)
    if res is None:
        return out
    out.update(terms=_terms(res.fe_params, res.bse_fe, res.conf_int().loc[res.fe_params.index],
                            res.pvalues), participant_var=fin(res.cov_re.iloc[0, 0]),
               residual_var=fin(res.scale), converged=bool(res.converged))
    return out


def ordinal_design(df: pd.DataFrame) -> pd.DataFrame:
    """The ordinal model's fixed-effect columns (no intercept: the thresholds are it)."""
    return pd.DataFrame({"pttc": df["pttc"], "prediction": df["prediction"],
                         "pttc:prediction": df["pttc"] * df["prediction"], "round": df["round"]})


def fit_ordinal(df: pd.DataFrame, key: str):
    """The fitted cumulative-logit OrderedModel with participant-clustered covariance."""
    groups = pd.factorize(df["participant"])[0]
    model = OrderedModel(df[key].astype(int), ordinal_design(df), distr="logit")
    with warnings.catch_warnings():
        # Convergence and Hessian warnings: ``converged`` and undefined SEs (None) say it.
        warnings.simplefilter("ignore")
        return model.fit(method="bfgs", disp=False, maxiter=500, cov_type="cluster",
                         cov_kwds={"groups": groups})


def ordinal_model(table: TidyTable, key: str) -> dict[str, Any]:
    """The rating's cumulative-logit model: terms (log odds ratios) with clustered 95 % CIs."""
    df, _ = model_frame(table, key)
    out: dict[str, Any] = {"key": key, "model": "cumulative logit (ordinal), participant-clustered SE",
                           "n": int(len(df)), "participants": int(df["participant"].nunique()),
                           "dropped_nonfinite": 0, "terms": [], "converged": None,
                           "reason": _reason(table, df)}
    if not out["reason"] and df[key].nunique() < 2:
        out["reason"] = "every rating is the same"
    res = _fitted(out, fit_ordinal, df, key)
    if res is None:
        return out
    names = list(ordinal_design(df).columns)
    params = pd.Series(res.params, index=res.model.exog_names)[names]
    bse = pd.Series(res.bse, index=res.model.exog_names)[names]
    pv = pd.Series(res.pvalues, index=res.model.exog_names)[names]
    ci = pd.DataFrame(np.asarray(res.conf_int()), index=res.model.exog_names).loc[names]
    out.update(terms=_terms(params, bse, ci, pv), converged=bool(res.mle_retvals.get("converged", True)))
    return out


def factorial(table: TidyTable, key: str) -> dict[str, Any]:
    """The model for ``key``: ordinal for a rating, mixed for a metric."""
    return ordinal_model(table, key) if key in RATINGS else mixed_model(table, key)


def order_effects(table: TidyTable, key: str) -> dict[str, Any]:
    """Carry-over check: a mixed model of ``key`` on variant (as a factor), position in
    round and the preceding variant; Wald tests of position (1 df) and of the preceding
    variant (joint, one df per level beyond the first). First trials (no preceding
    variant) are left out of the model."""
    df, _ = model_frame(table, key)
    df = df[df["previous"] != ""]
    out: dict[str, Any] = {"key": key, "n": int(len(df)), "position_slope": None,
                           "position_p": None, "previous_chi2": None, "previous_df": None,
                           "previous_p": None, "reason": None}
    if df["participant"].nunique() < MIN_GROUPS:
        out["reason"] = f"needs at least {MIN_GROUPS} participants, got {df['participant'].nunique()}"
        return out
    if df["previous"].nunique() < 2 or df["position"].nunique() < 2 or df[key].nunique() < 2:
        out["reason"] = "position, preceding variant or the measure does not vary"
        return out
    try:
        res = fit_mixed(df, key, "C(variant) + position + C(previous)")
    except (ValueError, np.linalg.LinAlgError) as exc:
        out["reason"] = f"the model could not be fitted ({exc})"
        return out
    names = list(res.fe_params.index)
    out["position_slope"] = fin(res.fe_params["position"])
    out["position_p"] = fin(res.pvalues["position"])
    prev = [i for i, n in enumerate(names) if n.startswith("C(previous)")]
    if prev:
        r = np.zeros((len(prev), len(res.params)))
        for row, col in enumerate(prev):
            r[row, col] = 1.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            w = res.wald_test(r, scalar=True)
        out.update(previous_chi2=fin(w.statistic), previous_df=len(prev), previous_p=fin(w.pvalue))
    return out
