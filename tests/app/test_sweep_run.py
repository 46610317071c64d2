"""A small real sweep end to end (CLI, Parquet, CSV, report) and a sweep SIGKILLed
mid-way then resumed: exactly the full design's rows, identical to an unbroken run."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from app.analysis.campaign import METRICS, plan_campaign, run_campaign
from app.cli import main
from app.sweep.executors import LocalPool
from app.sweep.runner import run_sweep
from app.sweep.spec import parse_spec

# 1 dimension, sobol with 2 base points: A, B, AB0 = 6 design points; 1 seed → 6 campaigns
# of 1 participant × 4 variants × 1 repeat = 24 trials.
SPEC = """
[sweep]
design = "sobol"
points = 2
seeds = [0]
participants = 1
repeats = 1
chunk = 1
[dimensions]
"PTSFM.t_cr" = { range = [1.5, 3.5] }
"""
EXPECTED_TRIALS = 24
ROOT = Path(__file__).resolve().parents[2]
# Real simulations on a machine shared by many: generous bounds (the fixture runs first).
pytestmark = pytest.mark.timeout(1500)


def sweep_cmd(spec: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", "sweep", str(spec), "--out", str(out),
            "--workers", "1", *extra]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep run once, whole, through the CLI with CSV and report."""
    base = tmp_path_factory.mktemp("sweep")
    spec = base / "spec.toml"
    spec.write_text(SPEC)
    out = base / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2", "--csv"]) == 0
    return spec, out


def test_a_small_sweep_writes_tidy_tables_and_a_report(reference):
    _, out = reference
    trials = pq.read_table(out / "trials.parquet")
    points = pq.read_table(out / "points.parquet")
    assert trials.num_rows == EXPECTED_TRIALS and points.num_rows == 6
    assert pacsv.read_csv(out / "trials.csv").num_rows == EXPECTED_TRIALS
    keys = set(zip(*(trials.column(c).to_pylist() for c in ("run", "participant", "order"))))
    assert len(keys) == EXPECTED_TRIALS
    # Each point's median and claim verdict, recomputed from the trial rows by hand.
    t = trials.to_pylist()
    for p in points.to_pylist():
        mine = [r for r in t if r["run"] == p["run"]]
        assert {r["PTSFM.t_cr"] for r in mine} == {p["PTSFM.t_cr"]}
        for v in ("SFM", "TSFM", "PSFM", "PTSFM"):
            d_min = [r["D_min"] for r in mine if r["variant"] == v]
            assert p[f"D_min.{v}"] == pytest.approx(float(np.median(d_min)))
        tp = {v: float(np.median([r["T_p"] for r in mine if r["variant"] == v]))
              for v in ("TSFM", "SFM")}
        assert p["claim1"] == (tp["TSFM"] > tp["SFM"])
    report = (out / "report.md").read_text()
    for n in range(1, 12):
        assert f"\n| {n} | " in report
    assert "Sobol" in report and "Pareto" in report and "PTSFM.t_cr" in report
    for name in ("claims.png", "main_effects.png", "sobol.png", "pareto.png"):
        data = (out / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_a_sweep_without_dimensions_is_the_campaign(tmp_path):
    spec = parse_spec({"sweep": {"participants": 1, "repeats": 1, "seeds": [3]}})
    run_sweep(spec, tmp_path / "out", LocalPool(1))
    rows = pq.read_table(tmp_path / "out" / "trials.parquet").to_pylist()
    campaign = run_campaign(plan_campaign(1, 1, seed=3), campaign_seed=3, workers=1)
    assert len(rows) == len(campaign) == 4
    for mine, theirs in zip(rows, campaign):
        for key in ("participant", "order", "variant", "seed", "collided") + METRICS:
            assert mine[key] == theirs[key], key


def test_your_own_navigator_is_one_more_variant_of_a_sweep(tmp_path):
    """sweep.navigators (or --navigator): the example velocity obstacle runs beside the
    paper's four, each trial as `pedsafe campaign --navigator` runs it."""
    vo = "nav_core.examples.velocity_obstacle:VelocityObstacle"
    spec = parse_spec({"sweep": {"participants": 1, "repeats": 1, "seeds": [3], "variants": ["SFM", "VO"],
                                 "navigators": {"VO": vo}}})
    assert spec.variants == ("SFM", "VO")
    run_sweep(spec, tmp_path / "out", LocalPool(1))
    rows = pq.read_table(tmp_path / "out" / "trials.parquet").to_pylist()
    campaign = run_campaign(plan_campaign(1, 1, seed=3, variants=("SFM", "VO")), campaign_seed=3, workers=1,
                            navigators={"VO": vo})
    assert [r["variant"] for r in rows] == [r["variant"] for r in campaign] and {"SFM", "VO"} == {
        r["variant"] for r in rows}
    for mine, theirs in zip(rows, campaign):
        for key in ("participant", "order", "variant", "seed", "collided") + METRICS:
            assert mine[key] == theirs[key], key


def test_a_sweep_killed_mid_way_and_resumed_has_exactly_the_full_design(reference, tmp_path):
    spec, ref_out = reference
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(sweep_cmd(spec, out, "--no-report"), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not list((out / "parts").glob("trials-*.parquet")) if (out / "parts").exists() \
            else True:
        assert proc.poll() is None, "the sweep ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    done = len(list((out / "parts").glob("trials-*.parquet")))
    assert 1 <= done < 6 and not (out / "trials.parquet").exists()

    resumed = subprocess.run(sweep_cmd(spec, out, "--no-report"), env=env, check=False,
                             capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{done} tasks resumed, {6 - done} run" in resumed.stdout
    mine, ref = pq.read_table(out / "trials.parquet"), pq.read_table(ref_out / "trials.parquet")
    assert mine.num_rows == EXPECTED_TRIALS
    assert mine.equals(ref)
    assert pq.read_table(out / "points.parquet").equals(pq.read_table(ref_out / "points.parquet"))


def test_resuming_with_a_changed_spec_is_refused(reference, tmp_path):
    _, ref_out = reference
    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("[1.5, 3.5]", "[1.5, 3.0]"))
    proc = subprocess.run(sweep_cmd(other, ref_out), check=False, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2 and "different sweep" in proc.stderr


@pytest.mark.timeout(900)
def test_campaigns_batched_together_give_the_rows_they_give_apart(tmp_path):
    doc = {"sweep": {"design": "grid", "participants": 1, "repeats": 1, "seeds": [0, 1],
                     "variants": ["SFM", "TSFM"]},
           "dimensions": {"TSFM.t_cr": {"values": [2.0, 3.0]}}}
    apart = parse_spec({**doc, "sweep": {**doc["sweep"], "chunk": 1}})
    together = parse_spec({**doc, "sweep": {**doc["sweep"], "chunk": 4}})
    run_sweep(apart, tmp_path / "apart", LocalPool(1))
    run_sweep(together, tmp_path / "together", LocalPool(1))
    a = pq.read_table(tmp_path / "apart" / "trials.parquet")
    b = pq.read_table(tmp_path / "together" / "trials.parquet")
    assert a.num_rows == 8 and a.equals(b)
    # SFM does not read TSFM's T_cr: the two points' SFM trials agree.
    rows = a.to_pylist()
    for v in ("SFM",):
        by_point = [[r["D_min"] for r in rows if r["variant"] == v and r["point"] == p]
                    for p in (0, 1)]
        assert by_point[0] == by_point[1]
