"""Minimal detectable effects and simulated power of the repeated-measures analysis.

Closed forms (fast enough for a power planner to sweep):

* ``mde_paired(n)``: the standardised paired effect d_z = mean(d)/sd(d) that the
  two-sided Wilcoxon signed-rank test over ``n`` participants detects with the given
  power, via the paired t-test's power (``statsmodels`` TTestPower) at the Wilcoxon
  test's asymptotic relative efficiency 3/π under normal differences: the Wilcoxon
  test with n pairs is treated as a t-test with 3n/π pairs. Times the observed sd of
  the differences it is in the measure's unit.
* ``mde_coefficient(se)``: (z₁₋α/₂ + z_power) · SE for a Wald-tested model coefficient
  (the mixed model's PTTC main effect).

``simulate_power`` runs the analysis on synthetic studies with known truth (random
participant intercepts, a planted PTTC effect, the Williams schedule) and counts how
often the PTTC comparisons reject at ``alpha``; ``bench/bench_power.py`` and the tests
use it to check that the rejection rates match these closed forms.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.power import TTestPower

from app.analysis.campaign import plan_campaign
from app.analysis.models import fit_mixed
from app.analysis.tidy import FACTORS

__all__ = ["PowerResult", "mde_coefficient", "mde_paired", "planted_effects", "power_coefficient",
           "power_paired", "simulate_power", "simulate_studies", "wilcoxon_rejections"]

ARE_WILCOXON = 3.0 / math.pi  # Wilcoxon signed-rank vs t-test, normal differences
VARIANTS_2X2 = ("SFM", "TSFM", "PSFM", "PTSFM")


def mde_paired(n: int, alpha: float = 0.05, power: float = 0.8) -> float:
    """Minimal detectable d_z of the two-sided Wilcoxon signed-rank test over ``n``
    participants (NaN when n < 3: too few for any power)."""
    if n < 3:
        return math.nan
    return float(TTestPower().solve_power(effect_size=None, nobs=n * ARE_WILCOXON, alpha=alpha,
                                          power=power, alternative="two-sided"))


def power_paired(dz: float, n: int, alpha: float = 0.05) -> float:
    """Predicted power of the Wilcoxon signed-rank test at standardised effect ``dz``."""
    return float(TTestPower().power(effect_size=dz, nobs=n * ARE_WILCOXON, alpha=alpha,
                                    alternative="two-sided"))


def mde_coefficient(se: float, alpha: float = 0.05, power: float = 0.8) -> float:
    """Minimal detectable coefficient of a two-sided Wald test with standard error ``se``."""
    return float((sps.norm.ppf(1 - alpha / 2) + sps.norm.ppf(power)) * se)


def power_coefficient(effect: float, se: float, alpha: float = 0.05) -> float:
    """Predicted power of a two-sided Wald test of a coefficient ``effect`` with SE ``se``."""
    z, shift = sps.norm.ppf(1 - alpha / 2), abs(effect) / se
    return float(sps.norm.sf(z - shift) + sps.norm.cdf(-z - shift))


def median_sd(repeats: int, draws: int = 400_000, seed: int = 12345) -> float:
    """The sd of the median of ``repeats`` standard normal values (Monte Carlo, seeded:
    the exact value has no closed form for general ``repeats``)."""
    x = np.random.default_rng(seed).standard_normal((draws, repeats))
    return float(np.median(x, axis=1).std(ddof=1))


def mixed_se(participants: int, repeats: int, sd_trial: float) -> float:
    """SE of the PTTC main effect (±½ coding) in a balanced 2×2 × ``repeats`` study
    with a random participant intercept: 2σ/√N, N = 4 · participants · repeats."""
    return 2.0 * sd_trial / math.sqrt(4 * participants * repeats)


@dataclass(frozen=True)
class PowerResult:
    """Rejection rates at ``alpha`` over ``studies`` synthetic studies, with the rates
    the closed forms predict."""

    participants: int
    repeats: int
    studies: int
    effect: float
    alpha: float
    wilcoxon_rate: float
    wilcoxon_predicted: float
    mixed_rate: float | None
    mixed_predicted: float
    mixed_studies: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def simulate_studies(participants: int, repeats: int, effect: float, studies: int,
                     sd_participant: float, sd_trial: float, seed: int) -> tuple[np.ndarray, pd.DataFrame]:
    """``studies`` synthetic outcomes on one Williams-schedule plan.

    Returns ``(y, design)``: y has shape (studies, trials); design has one row per
    trial (participant, variant, round, pttc, prediction). Truth: y = u_participant +
    effect · [variant has PTTC] + ε, u ~ N(0, sd_participant²), ε ~ N(0, sd_trial²).
    """
    plan = plan_campaign(participants, repeats, seed, VARIANTS_2X2)
    design = pd.DataFrame({"participant": [f"S{p.participant + 1:02d}" for p in plan],
                           "variant": [p.variant for p in plan], "round": [p.round - 1 for p in plan]})
    design["pttc"] = [FACTORS[v][0] for v in design["variant"]]
    design["prediction"] = [FACTORS[v][1] for v in design["variant"]]
    rng = np.random.default_rng(seed)
    pidx = pd.factorize(design["participant"])[0]
    u = rng.normal(0.0, sd_participant, (studies, participants))
    eps = rng.normal(0.0, sd_trial, (studies, len(plan)))
    y = u[:, pidx] + effect * (design["pttc"].to_numpy() > 0) + eps
    return y, design


def wilcoxon_rejections(y: np.ndarray, design: pd.DataFrame, a: str = "SFM", b: str = "TSFM",
                        alpha: float = 0.05) -> np.ndarray:
    """Per study: does the paired test on participant medians of ``b − a`` reject?
    Vectorised over studies with the same ``scipy.stats.wilcoxon`` the analysis calls."""
    parts = sorted(design["participant"].unique())

    def medians(v: str) -> np.ndarray:
        cols = [np.flatnonzero((design["participant"] == p).to_numpy() & (design["variant"] == v).to_numpy())
                for p in parts]
        return np.stack([np.median(y[:, c], axis=1) for c in cols], axis=1)

    d = medians(b) - medians(a)
    p = sps.wilcoxon(d, axis=1, zero_method="wilcox", alternative="two-sided", method="auto").pvalue
    return p < alpha


def simulate_power(participants: int = 10, repeats: int = 5, effect: float = 0.0, studies: int = 500,
                   *, sd_participant: float = 1.0, sd_trial: float = 1.0, alpha: float = 0.05,
                   mixed_studies: int | None = None, seed: int = 0) -> PowerResult:
    """Rejection rates of the PTTC comparison SFM–TSFM (Wilcoxon on participant medians)
    and of the mixed model's PTTC main effect, with ``effect`` planted (measure units).

    ``mixed_studies`` (default: all) fits the mixed model on the first that many
    studies only — it is the slow part (one REML fit per study).
    """
    y, design = simulate_studies(participants, repeats, effect, studies, sd_participant, sd_trial, seed)
    w = wilcoxon_rejections(y, design, alpha=alpha)
    sd_d = math.sqrt(2.0) * median_sd(repeats) * sd_trial
    n_mixed = studies if mixed_studies is None else min(mixed_studies, studies)
    hits = 0
    for s in range(n_mixed):
        df = design.assign(y=y[s])
        hits += bool(fit_mixed(df, "y").pvalues["pttc"] < alpha)
    se = mixed_se(participants, repeats, sd_trial)
    return PowerResult(participants, repeats, studies, effect, alpha, float(w.mean()),
                       power_paired(effect / sd_d, participants, alpha) if effect else alpha,
                       hits / n_mixed if n_mixed else None,
                       power_coefficient(effect, se, alpha) if effect else alpha, n_mixed)


def planted_effects(participants: int = 10, repeats: int = 5, sd_trial: float = 1.0,
                    alpha: float = 0.05, power: float = 0.8) -> dict[str, float]:
    """The effects (measure units) each test should detect with ``power``: the Wilcoxon
    MDE (d_z times the sd of a participant's difference of medians) and the mixed
    model's MDE of the PTTC coefficient."""
    sd_d = math.sqrt(2.0) * median_sd(repeats) * sd_trial
    return {"wilcoxon": mde_paired(participants, alpha, power) * sd_d,
            "mixed": mde_coefficient(mixed_se(participants, repeats, sd_trial), alpha, power)}
