"""The paper's 11 checkable claims about the objective metrics, judged per campaign.

"Empirical Pedestrian Safety Assessment in a Mobile Robot Using a Predictive Social
Force Model" (Jafari, Tsai, Liu) states, in §V-B and its Fig. 4, directions without
numbers.  Each claim is reduced here to a *margin*, a number that is > 0 exactly when
the claim holds at a design point, so that a sweep can both count where it holds and
measure how strongly each parameter moves it (main effects, Sobol' indices):

* "A above B" on medians: the relative difference ``rel(A, B) = (A − B) / max(|A|, |B|)``
  (in [−2, 2]; infinite T_p medians count as ±1 against a finite one, 0 against each other).
* "A ≈ B": ``0.1 − |rel(A, B)|``, i.e. the medians differ by under 10 % of the larger.
* Claim 8 (D_min and D_lat closely correlated): Spearman's ρ over the campaign's trials
  (``scipy.stats.spearmanr``) minus 0.5, i.e. it holds for ρ > 0.5.

Medians are per variant over the campaign's trials, as the paper's boxes show them.
The list is also in docs/sweeps.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy import stats

APPROX = 0.10  # "≈": medians within 10 % of the larger
CORRELATED = 0.5  # "closely correlated": Spearman's ρ above this


class Kind(StrEnum):
    ABOVE = "above"  # every variant of ``first`` above every variant of ``second``
    APPROX = "approx"
    CORRELATED = "correlated"


@dataclass(frozen=True)
class Claim:
    """Claim ``number``: on ``metric``, the variants ``first`` relate to ``second`` as
    ``kind`` says; ``text`` is the paper's claim, reduced."""

    number: int
    metric: str
    kind: Kind
    first: tuple[str, ...]
    second: tuple[str, ...]
    text: str


CLAIMS: tuple[Claim, ...] = (
    Claim(1, "T_p", Kind.ABOVE, ("TSFM",), ("SFM",), "T_p: TSFM above SFM"),
    Claim(2, "T_p", Kind.ABOVE, ("PTSFM",), ("PSFM",), "T_p: PTSFM above PSFM"),
    Claim(3, "T_p", Kind.APPROX, ("PSFM",), ("SFM",), "T_p: prediction gain marginal, PSFM ≈ SFM"),
    Claim(4, "T_p", Kind.APPROX, ("PTSFM",), ("TSFM",),
          "T_p: prediction gain marginal, PTSFM ≈ TSFM"),
    Claim(5, "v_vic", Kind.ABOVE, ("SFM", "PSFM"), ("TSFM", "PTSFM"),
          "v_vic: SFM and PSFM faster than TSFM and PTSFM"),
    Claim(6, "v_vic", Kind.ABOVE, ("PSFM",), ("SFM",), "v_vic: prediction raises SFM's speed"),
    Claim(7, "v_vic", Kind.ABOVE, ("TSFM",), ("PTSFM",), "v_vic: prediction lowers TSFM's speed"),
    Claim(8, "D_min", Kind.CORRELATED, (), (), "D_min and D_lat closely correlated"),
    Claim(9, "rho_max", Kind.ABOVE, ("TSFM", "PTSFM"), ("SFM", "PSFM"),
          "ρ_max: PTTC-based variants above the distance-based ones"),
    Claim(10, "rho_max", Kind.ABOVE, ("SFM",), ("PSFM",),
          "ρ_max: prediction lowers SFM's curvature"),
    Claim(11, "rho_max", Kind.APPROX, ("PTSFM",), ("TSFM",),
          "ρ_max: prediction leaves TSFM's curvature unchanged"),
)


def rel(a: float, b: float) -> float:
    """(a − b) / max(|a|, |b|), with infinities ordered (see the module docstring)."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if math.isinf(a) or math.isinf(b):
        if a == b:
            return 0.0
        return 1.0 if a > b else -1.0
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0 else (a - b) / scale


def medians(rows: Sequence[Mapping], keys: Sequence[str]) -> dict[str, dict[str, float]]:
    """Median of each key per variant over the rows' non-NaN values (inf kept)."""
    out: dict[str, dict[str, float]] = {}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        for key in keys:
            values = np.array([r[key] for r in rows if r["variant"] == variant], float)
            values = values[~np.isnan(values)]
            out.setdefault(variant, {})[key] = float(np.median(values)) if len(values) \
                else math.nan
    return out


def margin(claim: Claim, med: Mapping[str, Mapping[str, float]],
           rows: Sequence[Mapping]) -> float:
    """The claim's margin (> 0: holds); NaN when a variant it needs was not run."""
    if claim.kind is Kind.CORRELATED:
        d_min = np.array([r["D_min"] for r in rows], float)
        d_lat = np.array([r["D_lat"] for r in rows], float)
        ok = np.isfinite(d_min) & np.isfinite(d_lat)
        if ok.sum() < 3 or np.ptp(d_min[ok]) == 0 or np.ptp(d_lat[ok]) == 0:
            return math.nan
        return float(stats.spearmanr(d_min[ok], d_lat[ok]).statistic) - CORRELATED
    if any(v not in med for v in claim.first + claim.second):
        return math.nan
    firsts = [med[v][claim.metric] for v in claim.first]
    seconds = [med[v][claim.metric] for v in claim.second]
    if claim.kind is Kind.APPROX:
        return APPROX - abs(rel(firsts[0], seconds[0]))
    return rel(min(firsts), max(seconds))


def evaluate(rows: Sequence[Mapping]) -> dict[int, float]:
    """Claim number → margin for one campaign's trial rows."""
    med = medians(rows, sorted({c.metric for c in CLAIMS}))
    return {c.number: margin(c, med, rows) for c in CLAIMS}
