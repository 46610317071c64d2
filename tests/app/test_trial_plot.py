"""``pedsafe sim``'s output (issue 14 item 15): metrics rounded to their resolution with
units, and the ``--plot`` figure marking where the passing, D_min and T_p happened."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from app.analysis.trial_plot import trial_figure
from nav_core.params import Variant, params_for
from nav_core.sim import run_trial


@pytest.fixture(scope="module")
def result():
    return run_trial("facing", Variant.PTSFM, params_for(Variant.PTSFM), seed=3)


def marks(fig, gid):
    return [line for ax in fig.axes for line in ax.get_lines() if line.get_gid() == gid]


def test_the_plot_marks_the_passing_point_d_min_and_t_p(result):
    fig = trial_figure(result)
    m = result.metrics
    # D_min: the dotted segment joins robot and pedestrian at the closest sample; its length
    # is the smallest sampled distance, computed here directly, and within 2 cm of the
    # metric (interpolated between samples).
    (seg,) = marks(fig, "mark-D_min-segment")
    (x0, x1), (y0, y1) = seg.get_xdata(), seg.get_ydata()
    sampled = np.min(np.hypot(*(result.ped_pos[:, 0, :] - result.robot_xy).T))
    assert np.hypot(x1 - x0, y1 - y0) == pytest.approx(sampled, abs=1e-9)
    assert sampled == pytest.approx(m.D_min, abs=0.02)
    # Passing: the robot where it was at t_pass, labelled with D_lat.
    (p,) = marks(fig, "mark-passing")
    assert p.get_xdata()[0] == pytest.approx(np.interp(m.t_pass, result.t, result.robot_x))
    assert f"D_lat = {m.D_lat:.2f} m" in p.get_label()
    # T_p: on the PTTC axis at the smallest positive PTTC, which is the metric's value.
    (tp,) = marks(fig, "mark-T_p-pttc")
    pttc = np.where(np.isfinite(result.pttc) & (result.pttc > 0), result.pttc, np.inf)
    assert tp.get_ydata()[0] == pytest.approx(pttc.min())
    assert tp.get_xdata()[0] == pytest.approx(result.t[np.argmin(pttc.min(axis=1))])
    assert pttc.min() == pytest.approx(m.T_p, rel=0.05)
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(t.startswith("D_min = ") for t in legend) and any(t.startswith("T_p = ") for t in legend)


def test_sim_prints_each_metric_rounded_with_its_unit():
    out = subprocess.run([sys.executable, "-m", "app.cli", "sim", "--seed", "3"], capture_output=True,
                         text=True, timeout=300, check=True).stdout
    rows = {m.group(1): (m.group(2), m.group(3)) for m in re.finditer(r"^\s+(\w+)\s+(\S+)\s+(\S+)$", out, re.M)}
    assert rows.pop("metric") == ("value", "unit")
    assert rows["T_p"][1] == "s" and rows["D_min"][1] == "m" and rows["rho_max"][1] == "1/m"
    assert rows["v_vic"][1] == "m/s"
    for key, (value, _unit) in rows.items():
        assert value == "n/a" or re.fullmatch(r"-?\d+\.\d{2,3}", value), (key, value)
