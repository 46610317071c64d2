"""``--sensing`` and ``--base`` on the CLI (sim, campaign, serve), as a real subprocess."""

import csv
import json
import subprocess
import sys

import pytest


def pedsafe(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True,
                          text=True, timeout=900)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}: {proc.stderr}")
    return proc


@pytest.mark.parametrize("args,needle", [
    (["sim", "--sensing", "sonar"], "--sensing"),
    (["campaign", "--base", "tank", "--out", "x"], "--base"),
    (["serve", "--link", "zenoh", "--sensing", "perception"], "only applies with --link sim"),
    (["serve", "--link", "zenoh", "--base", "scout"], "only applies with --link sim"),
])
def test_bad_sensing_or_base_gives_one_line_and_exit_2(args, needle, tmp_path):
    proc = pedsafe(*args, "--data", str(tmp_path), check=False) if args[0] == "serve" \
        else pedsafe(*args, check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr


@pytest.mark.timeout(900)  # a perception trial on a machine shared by a dozen test runs
def test_sim_with_perception_reports_the_tracks_error():
    result = json.loads(pedsafe("sim", "--variant", "SFM", "--seed", "2", "--sensing",
                                "perception", "--json").stdout)
    assert result["sensing"] == "perception" and result["base"] == "ideal"
    assert 0 < result["track_position_rmse"] < 0.2
    assert 0 <= result["track_unseen_share"] < 0.2
    assert result["reached_goal"] is True


@pytest.mark.timeout(900)
def test_campaign_with_the_scout_base_labels_its_rows(tmp_path):
    pedsafe("campaign", "--participants", "1", "--repeats", "1", "--base", "scout",
            "--workers", "1", "--no-report", "--out", str(tmp_path))
    rows = list(csv.DictReader((tmp_path / "trials.csv").open()))
    assert len(rows) == 4 and {(r["sensing"], r["base"]) for r in rows} == {("ideal", "scout")}
    assert json.loads((tmp_path / "summary.json").read_text())["base"] == "scout"
