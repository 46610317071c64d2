"""``analyze(table) -> Analysis``: the whole repeated-measures analysis of one study.

One entry point shared by the results page (``GET /api/results``), the exports, the
``pedsafe analyze`` and ``pedsafe campaign`` commands and the power planner, so all of
them show the same numbers. It only combines the pieces: per-participant medians and
paired tests (``repeated``), the factorial models and the order check (``models``),
cluster-bootstrap CIs and reliability (``bootstrap``) and minimal detectable effects
(``power``). The result is JSON-safe (None with a reason wherever a statistic is not
defined); nothing here reads or writes files.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from app.analysis import bootstrap, models, power, repeated
from app.analysis.paper_stats import METRICS, RATINGS
from app.analysis.repeated import fin
from app.analysis.tidy import MEASURES, UNITS, TidyTable, label

__all__ = ["Analysis", "analyze", "likert_counts"]

FAMILY_NOTE = ("Holm-adjusted p (p_holm) is over every paired test shown (all measures × all pairs); "
               "Friedman tests are adjusted as their own family; model and order-effect p are unadjusted.")


@dataclass(frozen=True)
class Analysis:
    """Everything the repeated-measures view shows (see ``analyze``)."""

    blinded: bool
    simulated: bool
    participants: list[str]
    variants: list[str]
    measures: list[dict[str, Any]]
    medians: dict[str, dict[str, dict[str, float | None]]]
    aggregates: dict[str, dict[str, Any]]
    paired: list[dict[str, Any]]
    friedman: dict[str, dict[str, Any]]
    factorial: dict[str, dict[str, Any]]
    order: dict[str, dict[str, Any]]
    reliability: dict[str, Any]
    likert: dict[str, dict[str, list[int]]]
    settings: dict[str, Any]
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def analyze(table: TidyTable, *, pairs: Sequence[tuple[str, str]] = (), seed: int = 0,
            n_resamples: int = bootstrap.N_RESAMPLES, models_on: bool = True) -> Analysis:
    """The repeated-measures analysis of ``table``.

    ``pairs``: comparisons to add to the design's four (or, blinded, the letter pairs).
    ``seed`` seeds every bootstrap. ``models_on=False`` skips the model fits (the
    slow part) — their entries then give that as the reason.
    """
    keys = [k for k in MEASURES if table.has(k)]
    comparisons = repeated.pairs_for(table, pairs)
    medians, aggregates, paired, fried = {}, {}, [], {}
    for key in keys:
        wide = repeated.participant_medians(table, key)
        medians[key] = {p: {v: _median_value(wide.at[p, v]) for v in wide.columns} for p in wide.index}
        aggregates[key] = repeated.aggregate_summary(wide)
        fried[key] = repeated.friedman(wide)
        for a, b, factor in comparisons:
            test = repeated.paired_test(wide[a].to_numpy(), wide[b].to_numpy(), (a, b))
            d = repeated.paired_differences(wide[a].to_numpy(), wide[b].to_numpy())
            row = {"key": key, "factor": factor, **test.as_dict(),
                   **bootstrap.paired_cis(d, seed, n_resamples), **_mde(d)}
            paired.append(row)
    for row, p in zip(paired, repeated.holm([r["p"] for r in paired])):
        row["p_holm"] = p
    for key, p in zip(list(fried), repeated.holm([f["p"] for f in fried.values()])):
        fried[key]["p_holm"] = p

    factorial, order = {}, {}
    for key in keys:
        if models_on:
            factorial[key] = models.factorial(table, key)
            order[key] = models.order_effects(table, key)
        else:
            factorial[key] = {"key": key, "terms": [], "reason": "models were not fitted (models_on=False)"}
            order[key] = {"key": key, "reason": "models were not fitted (models_on=False)"}
        _add_model_mde(factorial[key])

    rated = [k for k in RATINGS if k in keys]
    reliability = {"alpha": bootstrap.alpha_with_ci(table, seed, n_resamples) if len(rated) == len(RATINGS)
                   else {"value": None, "ci": [None, None], "reason": "needs all four rating items"},
                   "icc": {k: bootstrap.icc(table, k) for k in rated} if models_on else {}}
    notes = [FAMILY_NOTE]
    if table.blinded:
        notes.append("The study is blinded: variants are shown by letter, the comparisons are every "
                     "pair of letters and the 2×2 model needs unblinding.")
    return Analysis(
        blinded=table.blinded, simulated=table.simulated, participants=table.participants,
        variants=table.variants,
        measures=[{"key": k, "label": label(k), "unit": UNITS[k],
                   "kind": "rating" if k in RATINGS else "metric"} for k in keys],
        medians=medians, aggregates=aggregates, paired=paired, friedman=fried,
        factorial=factorial, order=order, reliability=reliability,
        likert={k: likert_counts(table, k) for k in rated},
        settings={"seed": seed, "n_resamples": n_resamples, "ci_level": bootstrap.LEVEL,
                  "alpha": 0.05, "power": 0.8, "aggregate": "median of a participant's repeats",
                  "metrics": [k for k in METRICS if k in keys], "ratings": rated},
        notes=notes)


def likert_counts(table: TidyTable, key: str) -> dict[str, list[int]]:
    """Per variant: how many rated trials answered 1, 2, 3, 4, 5 for ``key``."""
    df = table.frame
    return {v: np.bincount(df.loc[df["variant"] == v, key].dropna().astype(int) - 1,
                           minlength=5)[:5].astype(int).tolist() for v in table.variants}


def _median_value(x: float) -> float | None:
    # +inf (T_p never on a collision course) is meaningful; JSON cannot carry it.
    return None if x is None or np.isnan(x) else (fin(x) if np.isfinite(x) else None)


def _mde(d: np.ndarray) -> dict[str, Any]:
    """The minimal detectable difference of this comparison at its participant count."""
    dz = power.mde_paired(int(d.size))
    sd = float(np.std(d, ddof=1)) if d.size >= 2 and np.isfinite(d).all() else float("nan")
    return {"mde_dz": fin(dz), "sd_diff": fin(sd), "mde": fin(dz * sd)}


def _add_model_mde(model: dict[str, Any]) -> None:
    for term in model.get("terms", []):
        term["mde"] = fin(power.mde_coefficient(term["se"])) if term.get("se") is not None else None
