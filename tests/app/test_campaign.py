"""The simulated campaign: plan balance, determinism across worker counts, summary."""

import math
from collections import Counter

import numpy as np

from app.analysis.campaign import plan_campaign, run_campaign, summarize


def test_plan_is_counterbalanced_and_seeded():
    plan = plan_campaign(participants=4, repeats=2, seed=0)
    assert len(plan) == 4 * 4 * 2
    # First rounds of 4 participants form a Latin square: each variant once per position.
    for position in range(1, 5):
        firsts = Counter(p.variant for p in plan if p.round == 1 and p.order == position)
        assert sorted(firsts.values()) == [1, 1, 1, 1]
    assert len({p.seed for p in plan}) == len(plan)
    assert plan == plan_campaign(participants=4, repeats=2, seed=0)
    assert [p.seed for p in plan] != [p.seed for p in plan_campaign(4, 2, seed=1)]


def test_rows_do_not_depend_on_worker_count_or_batching():
    plan = plan_campaign(participants=2, repeats=1, seed=3)
    serial = run_campaign(plan, workers=1, batch=1)
    parallel = run_campaign(plan, workers=2, batch=25)
    assert serial == parallel
    assert [(r["participant"], r["order"]) for r in serial] == [
        (f"S0{p}", k) for p in (1, 2) for k in (1, 2, 3, 4)]


def test_summary_median_and_iqr():
    rows = [{"variant": "SFM", "T_p": x} for x in (1.0, 2.0, 3.0, 4.0, math.inf)]
    (row,) = summarize(rows, keys=("T_p",))
    assert row["n"] == 4  # the infinite value is left out
    assert row["median"] == 2.5
    q1, q3 = np.percentile([1, 2, 3, 4], [25, 75])
    assert row["iqr"] == q3 - q1


def test_full_campaign_reproduces_the_papers_direction():
    """The paper's 200-trial design in simulation (docs/model.md, "Simulated campaign").

    Reproduced: no collisions; PTTC-based navigators slow down more near the
    pedestrian (lower v_vic for TSFM vs SFM and PTSFM vs PSFM) and TSFM keeps a
    higher T_p than SFM. Not reproduced: PTSFM's T_p stays below PSFM's, because the
    horizon average of the TSFM force vanishes once closest approach lies inside the
    horizon (tests/nav_core/test_prediction.py::test_ptsfm_force_fades_before_closest_approach).
    """
    rows = run_campaign(plan_campaign(participants=10, repeats=5, seed=0))
    assert len(rows) == 200 and not any(r["collided"] for r in rows)
    assert all(r["reached_goal"] for r in rows)
    med = {(row["variant"], row["metric"]): row["median"] for row in summarize(rows)}
    assert med["TSFM", "v_vic"] < med["SFM", "v_vic"]
    assert med["PTSFM", "v_vic"] < med["PSFM", "v_vic"]
    assert med["TSFM", "T_p"] > med["SFM", "T_p"]

    def pooled(names, key):
        return np.median([r[key] for r in rows if r["variant"] in names])

    assert pooled(("TSFM", "PTSFM"), "v_vic") < pooled(("SFM", "PSFM"), "v_vic")
