"""The CLI as a researcher's tool (issue 21): --navigator, --ped-params, the rounded table."""

import csv
import json
import re
import subprocess
import sys

from nav_core.sim import run_trial

SPEC = "nav_core.examples.velocity_obstacle:VelocityObstacle"


def pedsafe(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=900)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}: {proc.stderr}")
    return proc


def test_sim_runs_your_own_navigator_and_the_ped_params_file(tmp_path):
    ped = tmp_path / "ped.toml"
    ped.write_text("[model]\nnoise = 0.0\n[traits]\ndesired_speed = 1.0\n")
    result = json.loads(pedsafe("sim", "--navigator", SPEC, "--ped-params", str(ped), "--seed", "4",
                                "--json").stdout)
    assert result["variant"] == "VO" and result["reached_goal"] and not result["collided"]
    # The same trial from Python: the file's traits merged onto the seed's draws, the model changed.
    from nav_core.pedestrian import PedModel

    expected = run_trial("facing", SPEC, traits={"desired_speed": 1.0}, seed=4, model=PedModel(noise=0.0))
    assert abs(result["D_min"] - expected.metrics.D_min) < 1e-12


def test_sim_prints_a_table_with_units_rounded_to_each_metrics_resolution_and_plots_a_pdf(tmp_path):
    pdf = tmp_path / "trial.pdf"
    out = pedsafe("sim", "--variant", "SFM", "--seed", "2", "--plot", str(pdf)).stdout.splitlines()
    assert pdf.read_bytes()[:5] == b"%PDF-"
    assert out[1].split() == ["metric", "[unit]", "value"]
    rows = {line.split()[0]: line.split() for line in out[2:]}
    assert rows["D_min"][1] == "[m]" and re.fullmatch(r"\d+\.\d{3}", rows["D_min"][2])
    assert rows["T_p"][1] == "[s]" and re.fullmatch(r"\d+\.\d{2}", rows["T_p"][2])
    assert rows["v_vic"][1] == "[m/s]" and re.fullmatch(r"\d+\.\d{2}", rows["v_vic"][2])


def test_bad_ped_params_and_navigators_are_one_line_exit_2(tmp_path):
    bad = tmp_path / "ped.toml"
    cases = [("[traits]\nspeed = 1.0\n", "traits: unknown trait(s): speed"),
             ("[model]\nradius = -1\n", "model.radius: must be"),
             ("[traits]\nside = 0\n", "traits.side: must be -1"),
             ("noise = ", "not valid TOML")]
    for text, needle in cases:
        bad.write_text(text)
        for command in ("sim", "campaign"):
            extra = ["--out", str(tmp_path / "c")] if command == "campaign" else []
            proc = pedsafe(command, "--ped-params", str(bad), *extra, check=False)
            lines = proc.stderr.strip().splitlines()
            assert proc.returncode == 2 and len(lines) == 1, proc.stderr
            assert needle in lines[0] and str(bad) in lines[0], lines[0]
    proc = pedsafe("sim", "--plot", str(tmp_path / "x.jpg"), check=False)
    assert proc.returncode == 2 and "--plot: expected a .pdf, .svg or .png" in proc.stderr
    for spec, needle in (("nope", "expected 'package.module:Name'"), ("nav_core.params:Params", "not a Navigator")):
        proc = pedsafe("sim", "--navigator", spec, check=False)
        assert proc.returncode == 2 and needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_campaign_runs_your_navigator_as_a_fifth_variant(tmp_path):
    pedsafe("campaign", "--participants", "1", "--repeats", "1", "--workers", "1", "--seed", "1",
            "--navigator", SPEC, "--no-report", "--out", str(tmp_path))
    rows = list(csv.DictReader((tmp_path / "trials.csv").open()))
    assert sorted(r["variant"] for r in rows) == ["PSFM", "PTSFM", "SFM", "TSFM", "VO"]
    vo = next(r for r in rows if r["variant"] == "VO")
    assert vo["collided"] == "False" and float(vo["D_min"]) > 0.6
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["navigators"] == {"VO": SPEC}
    assert {s["variant"] for s in summary["summary"]} == {"SFM", "TSFM", "PSFM", "PTSFM", "VO"}
