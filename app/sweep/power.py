"""Simulation-based power: how many participants a study of two variants needs.

A study is the paper's design for one comparison (``a`` vs ``b``): P participants ×
R repeats of each variant, each participant with their own offset.  Trial values are
drawn as ``y = baseline + effect·[variant = b] + u_participant + ε`` with
u ~ N(0, sd_participant²) and ε ~ N(0, sd_residual²); the variance components and,
unless given, the effect come from a pilot table (a campaign's or a sweep's trials)
through a linear mixed model with a random intercept per participant
(``statsmodels`` MixedLM, REML).  Each simulated study goes through an *analysis*, a
function from the study's tidy rows to a p-value; the power at P is the share of
studies with p < alpha, with its Clopper–Pearson interval (``scipy.stats.binomtest``).

The default analysis is the study's per-participant one
(``app.analysis.repeated.paired_test``): each participant's median per variant, the
paired differences, a two-sided Wilcoxon signed-rank test.  ``ANALYSES`` also holds the trial-level Mann–Whitney U of
the paper's Table II, which treats a participant's repeats as independent; comparing
the two shows what that costs.  Studies are spread over the sweep executors in blocks,
each block seeded from (seed, P, block), so the numbers do not depend on the executor.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Rows = Sequence[Mapping[str, Any]]
Analysis = Callable[[Rows, str, str, str], float]


def participant_wilcoxon(rows: Rows, key: str, a: str, b: str) -> float:
    """p of the study's per-participant analysis (``app.analysis.repeated.paired_test``:
    Wilcoxon signed-rank of participants' median ``key``, b − a); 1 where it is undefined."""
    from app.analysis.repeated import paired_test

    by: dict[str, dict[str, list[float]]] = {}
    for r in rows:
        by.setdefault(r["participant"], {}).setdefault(r["variant"], []).append(float(r[key]))
    med_a = [float(np.median(v[a])) if a in v else math.nan for v in by.values()]
    med_b = [float(np.median(v[b])) if b in v else math.nan for v in by.values()]
    p = paired_test(med_a, med_b, (a, b)).p
    return 1.0 if p is None else float(p)


def trial_mann_whitney(rows: Rows, key: str, a: str, b: str) -> float:
    """Two-sided Mann–Whitney U p over trials (the paper's Table II, repeats pooled)."""
    xa = [float(r[key]) for r in rows if r["variant"] == a]
    xb = [float(r[key]) for r in rows if r["variant"] == b]
    from scipy import stats  # here, not at import: `pedsafe --help` builds this command's choices

    return float(stats.mannwhitneyu(xa, xb, alternative="two-sided").pvalue)


ANALYSES: dict[str, Analysis] = {"participant-wilcoxon": participant_wilcoxon,
                                 "trial-mann-whitney": trial_mann_whitney}


@dataclass(frozen=True)
class EffectModel:
    """The truth the studies are drawn from (units of the metric)."""

    baseline: float
    effect: float
    sd_participant: float
    sd_residual: float


def estimate_model(rows: Rows, key: str, a: str, b: str) -> EffectModel:
    """Fixed effect of ``b`` vs ``a`` and the variance components from pilot trials."""
    import pandas as pd
    import statsmodels.formula.api as smf

    df = pd.DataFrame([{"y": float(r[key]), "b": float(r["variant"] == b),
                        "participant": str(r["participant"])}
                       for r in rows if r["variant"] in (a, b)])
    df = df[np.isfinite(df["y"])]
    if df["participant"].nunique() < 2 or set(df["b"]) != {0.0, 1.0}:
        raise ValueError(f"--pilot: needs finite {key} for {a} and {b} from >= 2 participants")
    fit = smf.mixedlm("y ~ b", df, groups=df["participant"]).fit(reml=True)
    return EffectModel(baseline=float(fit.fe_params["Intercept"]), effect=float(fit.fe_params["b"]),
                       sd_participant=math.sqrt(max(float(fit.cov_re.iloc[0, 0]), 0.0)),
                       sd_residual=math.sqrt(float(fit.scale)))


@dataclass(frozen=True)
class PowerTask:
    """``studies`` simulated studies with ``participants`` each (block ``block``)."""

    index: int
    participants: int
    block: int
    studies: int
    repeats: int
    model: EffectModel
    analysis: str
    key: str
    a: str
    b: str
    seed: int


def simulate_study(model: EffectModel, participants: int, repeats: int, a: str, b: str,
                   key: str, rng: np.random.Generator) -> list[dict[str, Any]]:
    """One study's tidy rows (participant, variant, key)."""
    u = rng.normal(0.0, model.sd_participant, participants)
    rows = []
    for p in range(participants):
        for variant, shift in ((a, 0.0), (b, model.effect)):
            for y in model.baseline + shift + u[p] + rng.normal(0.0, model.sd_residual, repeats):
                rows.append({"participant": f"S{p + 1:02d}", "variant": variant, key: float(y)})
    return rows


def run_power_task(task: PowerTask) -> tuple[int, list[float]]:
    """The p-values of a block of studies (a worker's job)."""
    rng = np.random.default_rng([task.seed, task.participants, task.block])
    analysis = ANALYSES[task.analysis]
    return task.index, [analysis(simulate_study(task.model, task.participants, task.repeats,
                                                task.a, task.b, task.key, rng),
                                 task.key, task.a, task.b)
                        for _ in range(task.studies)]


def plan_power(model: EffectModel, participants: Sequence[int], studies: int, repeats: int,
               analysis: str, key: str, a: str, b: str, seed: int,
               block: int = 50) -> list[PowerTask]:
    tasks: list[PowerTask] = []
    for n in participants:
        for k, start in enumerate(range(0, studies, block)):
            tasks.append(PowerTask(len(tasks), n, k, min(block, studies - start), repeats, model,
                                   analysis, key, a, b, seed))
    return tasks


def power_curve(tasks: Sequence[PowerTask], executor, alpha: float = 0.05) -> list[dict]:
    """Per participant count: studies, rejections, power and its 95 % interval."""
    pvalues: dict[int, list[float]] = {}
    by_index = {t.index: t for t in tasks}
    results = dict(executor.map_unordered(run_power_task, tasks))
    for index in sorted(results):  # task order: identical whatever the executor
        pvalues.setdefault(by_index[index].participants, []).extend(results[index])
    from scipy import stats

    out = []
    for n, ps in sorted(pvalues.items()):
        hits = int(sum(p < alpha for p in ps))
        ci = stats.binomtest(hits, len(ps)).proportion_ci(0.95, method="exact")
        out.append({"participants": n, "studies": len(ps), "rejections": hits,
                    "power": hits / len(ps), "ci_low": float(ci.low), "ci_high": float(ci.high)})
    return out
