"""The pedsafe CLI, run as a real subprocess (console script entry point)."""

import csv
import json
import subprocess
import sys
import tomllib

import pytest

from nav_core import Params, Variant, params_for


def pedsafe(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True,
                          text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}: {proc.stderr}")
    return proc


def test_params_prints_table_one_and_reads_back(tmp_path):
    text = pedsafe("params", "--variant", "PSFM").stdout
    assert Params.from_mapping(tomllib.loads(text)) == params_for(Variant.PSFM)
    assert tomllib.loads(pedsafe("params", "--variant", "SFM").stdout)["t_h"] == 0.0
    edited = tmp_path / "p.toml"
    edited.write_text(text.replace("alpha = 183.5", "alpha = 99.0"))
    again = tomllib.loads(pedsafe("params", "--params", str(edited)).stdout)
    assert again["alpha"] == 99.0 and again["beta"] == 1.9


@pytest.mark.parametrize("args,needle", [
    (["sim", "--variant", "XSFM"], "XSFM"),
    (["sim", "--scenario", "moon"], "moon"),
    (["sim", "--seed", "abc"], "--seed"),
    (["campaign", "--participants", "0", "--out", "x"], "--participants"),
    (["campaign"], "--out"),
    (["params", "--params", "/nonexistent/p.toml"], "/nonexistent/p.toml"),
    (["frobnicate"], "frobnicate"),
])
def test_bad_arguments_give_one_line_and_exit_2(args, needle):
    proc = pedsafe(*args, check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_unknown_or_invalid_parameter_in_file_is_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("alpha = 1.0\nwobble = 2\n")
    proc = pedsafe("sim", "--params", str(bad), check=False)
    assert proc.returncode == 2 and "wobble" in proc.stderr
    bad.write_text("sigma = -3.0\n")
    proc = pedsafe("sim", "--params", str(bad), check=False)
    assert proc.returncode == 2 and "sigma" in proc.stderr


def test_sim_json_csv_and_plot(tmp_path):
    out, plot = tmp_path / "traj.csv", tmp_path / "trial.png"
    proc = pedsafe("sim", "--scenario", "facing", "--variant", "PTSFM", "--seed", "3", "--json",
                   "--out", str(out), "--plot", str(plot))
    result = json.loads(proc.stdout)
    for key in ("T_p", "v_vic", "D_min", "D_lat", "rho_max"):
        assert isinstance(result[key], float), key
    assert result["variant"] == "PTSFM" and result["collided"] is False
    rows = list(csv.DictReader(out.open()))
    assert {"t", "robot_x", "v_cmd", "ped0_x", "ped0_pttc", "f_soc_x"} <= set(rows[0])
    assert float(rows[1]["t"]) == pytest.approx(0.02)
    # The CSV's own positions reproduce D_min to the sampling resolution.
    d = min(((float(r["robot_x"]) - float(r["ped0_x"])) ** 2
             + (float(r["robot_y"]) - float(r["ped0_y"])) ** 2) ** 0.5 for r in rows)
    assert result["D_min"] <= d + 1e-6 and d - result["D_min"] < 0.05
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Deterministic per seed.
    assert json.loads(pedsafe("sim", "--variant", "PTSFM", "--seed", "3", "--json").stdout) == result


def test_campaign_writes_trials_summary_and_figure(tmp_path):
    proc = pedsafe("campaign", "--participants", "2", "--repeats", "1", "--seed", "5",
                   "--workers", "2", "--no-report", "--out", str(tmp_path))
    assert "8 trials" in proc.stdout
    rows = list(csv.DictReader((tmp_path / "trials.csv").open()))
    assert len(rows) == 8
    assert sorted(r["variant"] for r in rows) == sorted(["SFM", "TSFM", "PSFM", "PTSFM"] * 2)
    summary = list(csv.DictReader((tmp_path / "summary.csv").open()))
    medians = {(s["variant"], s["metric"]): float(s["median"]) for s in summary}
    for v in ("SFM", "PTSFM"):
        values = sorted(float(r["T_p"]) for r in rows if r["variant"] == v)
        assert medians[(v, "T_p")] == pytest.approx(sum(values) / 2)  # median of two
    assert (tmp_path / "fig4.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / "fig4.svg").read_bytes()[:500]
    assert not (tmp_path / "report.md").exists()  # --no-report: the analysis is left out


@pytest.mark.parametrize("args,needle", [
    (["serve", "--link", "zenoh", "--time-scale", "5"], "--time-scale"),
    (["serve", "--link", "zenoh", "--robot-config", "/nonexistent/robot.toml"], "--robot-config"),
    (["serve", "--robot-config", "robot_link/robot.toml"], "only applies with --link zenoh"),
    (["serve", "--realtime", "100"], "--realtime: expected an integer in 0..99"),
])
def test_serve_refuses_inconsistent_robot_options(args, needle, tmp_path):
    proc = pedsafe(*args, "--data", str(tmp_path / "data"), check=False)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_robot_config_reaches_the_zenoh_link(tmp_path):
    # A lab's robot.toml (here: a namespace and a peer endpoint) is what the link uses.
    from tests.app.apptest_support import zenoh_link_from_toml

    with zenoh_link_from_toml(tmp_path, '[ros]\nnamespace = "scout7"\n') as (link, port):
        assert link.config.ros.namespace == "scout7"
        assert link.config.zenoh.listen == (f"tcp/127.0.0.1:{port}",)


def test_building_the_cli_imports_none_of_the_heavy_libraries():
    """`pedsafe --help`, a typo's one-line error and every command's start pay only for
    argparse and nav_core: the web server, the statistics and the plots load in the command
    that runs (they made each CLI start take ~3 s of CPU before)."""
    code = ("import sys, app.cli; app.cli.build_parser(); "
            "print(' '.join(m for m in ('fastapi', 'pandas', 'scipy.stats', 'statsmodels', 'matplotlib', "
            "'rerun', 'viser', 'zenoh', 'pyarrow', 'ray', 'optuna', 'robot_link.perception') if m in sys.modules))")
    heavy = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert heavy.stdout.split() == []
