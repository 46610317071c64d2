"""``pedsafe power``: simulated power matches closed forms, the pilot's variance
components match an independent estimate, and the CLI writes its table and plot."""

import csv
import math

import numpy as np
import pytest
from scipy import stats

from app.cli import main
from app.sweep.executors import LocalPool
from app.sweep.power import (
    EffectModel,
    estimate_model,
    plan_power,
    power_curve,
    simulate_study,
    trial_mann_whitney,
)


def test_no_effect_rejects_at_about_alpha_and_a_large_effect_almost_always():
    pool = LocalPool(1)
    null = EffectModel(0.0, 0.0, 1.0, 1.0)
    (row,) = power_curve(plan_power(null, [10], 400, 3, "participant-wilcoxon", "y", "A", "B",
                                    seed=1), pool)
    assert row["ci_low"] <= 0.05 <= row["ci_high"] + 0.02 and row["power"] < 0.1
    big = EffectModel(0.0, 3.0, 1.0, 1.0)
    (row,) = power_curve(plan_power(big, [10], 100, 3, "participant-wilcoxon", "y", "A", "B",
                                    seed=1), pool)
    assert row["power"] > 0.95


def test_participant_power_matches_the_paired_t_tests_closed_form_at_wilcoxons_efficiency():
    # Participant medians of R normal repeats; a participant's offset cancels in b − a.
    # d = mean_b − mean_a for R = 1 has sd = √2 σ; Wilcoxon ≈ t-test with 3n/π pairs.
    from statsmodels.stats.power import TTestPower

    model = EffectModel(0.0, 0.8, 2.0, 1.0)
    n = 12
    (row,) = power_curve(plan_power(model, [n], 600, 1, "participant-wilcoxon", "y", "A", "B",
                                    seed=2), LocalPool(1))
    dz = 0.8 / math.sqrt(2.0)
    expected = TTestPower().power(effect_size=dz, nobs=3 * n / math.pi, alpha=0.05)
    assert row["power"] == pytest.approx(expected, abs=0.07)


def test_the_pilots_variance_components_match_a_one_way_anova_estimate():
    rng = np.random.default_rng(3)
    rows = simulate_study(EffectModel(5.0, 0.5, 1.5, 0.5), 30, 6, "SFM", "PSFM", "T_p", rng)
    fit = estimate_model(rows, "T_p", "SFM", "PSFM")
    # Independent: balanced one-way ANOVA on residuals after removing the variant means.
    y = np.array([r["T_p"] for r in rows])
    v = np.array([r["variant"] == "PSFM" for r in rows])
    resid = y - np.where(v, y[v].mean(), y[~v].mean())
    groups = resid.reshape(30, 12)
    msw = groups.var(axis=1, ddof=1).mean()
    msb = 12 * groups.mean(axis=1).var(ddof=1)
    assert fit.effect == pytest.approx(y[v].mean() - y[~v].mean(), abs=1e-6)
    assert fit.sd_residual == pytest.approx(math.sqrt(msw * (len(y) - 30) / (len(y) - 31)),
                                            rel=0.05)
    assert fit.sd_participant == pytest.approx(math.sqrt((msb - msw) / 12), rel=0.1)


def test_trial_level_mann_whitney_is_scipys():
    rows = [{"variant": "A", "y": x} for x in (1.0, 2.0, 3.0)] + \
        [{"variant": "B", "y": x} for x in (2.5, 4.0, 5.0, 6.0)]
    assert trial_mann_whitney(rows, "y", "A", "B") == stats.mannwhitneyu(
        [1, 2, 3], [2.5, 4, 5, 6]).pvalue


def test_the_power_cli_writes_a_table_and_a_plot_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "power"
    assert main(["power", "--effect", "0.5", "--sd-participant", "1", "--sd-residual", "0.5",
                 "--participants", "4,8", "--studies", "40", "--repeats", "2",
                 "--workers", "1", "--out", str(out)]) == 0
    with open(out / "power.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["participants"]) for r in rows] == [4, 8]
    assert (out / "power.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["power", "--effect", "0.5", "--out", str(tmp_path / "x")]) == 2
    assert "--sd-participant" in capsys.readouterr().err
    assert main(["power", "--compare", "SFM:SFM", "--effect", "1", "--sd-participant", "1",
                 "--sd-residual", "1", "--out", str(tmp_path / "y")]) == 2


def test_a_sweeps_trials_are_a_pilot_one_campaign_at_a_time(tmp_path, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(5)
    run0 = simulate_study(EffectModel(2.0, 0.4, 0.5, 0.3), 8, 3, "SFM", "PSFM", "T_p", rng)
    run1 = simulate_study(EffectModel(9.0, -3.0, 0.5, 0.3), 8, 3, "SFM", "PSFM", "T_p", rng)
    rows = [{**r, "run": 0} for r in run0] + [{**r, "run": 1} for r in run1]
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "trials.parquet")
    assert main(["power", "--pilot", str(tmp_path / "trials.parquet"), "--run", "0",
                 "--participants", "4", "--studies", "20", "--workers", "1",
                 "--out", str(tmp_path / "p")]) == 0
    fit = estimate_model(run0, "T_p", "SFM", "PSFM")
    assert f"effect {fit.effect:.3g}," in capsys.readouterr().out
    assert main(["power", "--pilot", str(tmp_path / "trials.parquet"), "--run", "7",
                 "--out", str(tmp_path / "q")]) == 2
