"""``pedsafe calibrate``: a small real search writes a params TOML that --params and the
study settings accept, and its held-out score is what an independent campaign gives."""

import tomllib

import numpy as np
import pytest

from app.analysis.campaign import plan_campaign, run_campaign
from app.cli import main
from app.commands.common import load_params
from app.study.settings import validate_settings
from app.sweep.calibrate import Constraint, Objective, parse_space
from nav_core import Params, Variant


def test_calibrate_writes_params_that_the_cli_and_study_settings_accept(tmp_path, capsys):
    out = tmp_path / "cal"
    assert main(["calibrate", "--variant", "TSFM", "--search", "t_cr=1.5:3.5", "--trials", "2",
                 "--participants", "1", "--repeats", "1", "--holdout", "1",
                 "--objective", "max:D_min", "--constraint", "duration<=60",
                 "--workers", "1", "--out", str(out)]) == 0
    params = load_params(out / "params.toml", Variant.TSFM)
    assert 1.5 <= params.t_cr <= 3.5
    # Everything not searched is Table I.
    assert params.replace(t_cr=2.5) == Params().replace(t_h=0.0)
    settings = validate_settings({"variants": ["TSFM"], "scenario": "facing",
                                  "params": {"TSFM": tomllib.loads((out / "params.toml")
                                                                   .read_text())}})
    assert settings["params"]["TSFM"]["t_cr"] == params.t_cr
    report = (out / "calibration.md").read_text()
    assert "`t_cr`" in report and "held-out" in report
    # The held-out campaign (seed 0 + 1000) recomputed through the campaign code.
    rows = run_campaign(plan_campaign(1, 1, seed=1000, variants=["TSFM"]),
                        params=params, campaign_seed=1000, workers=1)
    d_min = float(np.median([r["D_min"] for r in rows]))
    line = next(x for x in report.splitlines() if x.startswith("| calibrated, 1 held-out"))
    assert float(line.rstrip(" |").split("|")[-1]) == pytest.approx(d_min, rel=1e-3)


@pytest.mark.parametrize("call,needle", [
    (lambda: Objective.parse("max:speed"), "--objective"),
    (lambda: Constraint.parse("D_min>0.5"), "--constraint"),
    (lambda: parse_space(["t_cr=4:1"], "TSFM"), "--search: empty range"),
    (lambda: parse_space(["t_crr=1:2"], "TSFM"), "--search: t_crr"),
])
def test_bad_calibration_options_name_the_option(call, needle):
    with pytest.raises(ValueError) as info:
        call()
    assert str(info.value).startswith(needle)
