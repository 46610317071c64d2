"""Calibration of the repeated-measures tests on synthetic studies with known truth.

Participant random intercepts, the Williams schedule, 10 participants × 4 variants ×
5 repeats. With no variant effect the tests must reject at 5 % in 3–7 % of studies;
with a PTTC effect planted at each test's minimal detectable effect they must find it
in 80 % ± 10 points of studies (the MDE's promise). The paired test runs on 1000
studies (vectorised, seconds); the mixed model, one REML fit per study, runs on fewer
here with bounds widened to its binomial spread — bench/bench_power.py runs 500 and
docs/analysis.md reports the rates.
"""

from __future__ import annotations

import math

from app.analysis.power import planted_effects, simulate_power


def binomial_band(p: float, n: int, z: float = 3.3) -> tuple[float, float]:
    half = z * math.sqrt(p * (1 - p) / n)
    return p - half, p + half


def test_paired_test_rejects_at_its_level_without_an_effect_and_finds_the_mde():
    null = simulate_power(effect=0.0, studies=1000, mixed_studies=0, seed=11)
    assert 0.03 <= null.wilcoxon_rate <= 0.07, null
    effect = planted_effects()["wilcoxon"]
    hit = simulate_power(effect=effect, studies=1000, mixed_studies=0, seed=12)
    assert abs(hit.wilcoxon_predicted - 0.8) < 1e-6
    assert abs(hit.wilcoxon_rate - 0.8) <= 0.10, hit


def test_mixed_model_rejects_at_its_level_without_an_effect_and_finds_the_mde():
    n = 120
    null = simulate_power(effect=0.0, studies=n, mixed_studies=n, seed=21)
    lo, hi = binomial_band(0.05, n)
    assert max(lo, 0.0) <= null.mixed_rate <= hi, null
    effect = planted_effects()["mixed"]
    hit = simulate_power(effect=effect, studies=n, mixed_studies=n, seed=22)
    assert abs(hit.mixed_predicted - 0.8) < 1e-5
    assert abs(hit.mixed_rate - 0.8) <= 0.10, hit
