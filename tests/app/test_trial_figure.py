"""The publication figure of one trial (app.analysis.trial_plot): equal aspect, the marked
moments agree with the metrics, vector output."""

import io
import math

import numpy as np
import pytest

from app.analysis.trial_plot import closest_approach, least_pttc, trial_figure
from nav_core.sim import run_trial


@pytest.fixture(scope="module")
def result():
    return run_trial("facing", "TSFM", seed=1)


def test_the_marked_moments_are_the_trials_metrics(result):
    t, j, robot, ped = closest_approach(result)
    assert j == 0 and math.isclose(np.hypot(*(robot - ped)), result.metrics.D_min, rel_tol=1e-9)
    # D_min lies between samples: no sample is closer, and the moment is inside the trial.
    samples = np.hypot(*(result.robot_xy - result.ped_pos[:, 0]).T)
    assert samples.min() >= result.metrics.D_min - 1e-12 and 0 < t < result.t[-1]
    value, k, _ = least_pttc(result)
    assert math.isclose(value, result.metrics.T_p, rel_tol=1e-12)
    d = result.robot_xy[k] - result.ped_pos[k, 0]  # eq. (5) by hand at that sample
    v_rel = result.ped_vel[k, 0] - result.robot_v[k] * np.array([math.cos(result.robot_theta[k]),
                                                                  math.sin(result.robot_theta[k])])
    assert math.isclose(value, d @ d / (d @ v_rel), rel_tol=1e-12)


def test_the_figure_is_an_equal_aspect_top_view_with_the_moments_labelled(result):
    fig = trial_figure(result)
    top, speed, ttc = fig.axes
    assert top.get_aspect() == 1.0
    labels = [line.get_label() for line in top.get_lines()]
    assert f"D_min = {result.metrics.D_min:.2f} m (t = {closest_approach(result)[0]:.1f} s)" in labels
    assert any(lab.startswith(f"passing, D_lat = {result.metrics.D_lat:.2f} m") for lab in labels)
    assert any(lab.startswith(f"T_p = {result.metrics.T_p:.2f} s") for lab in labels)
    # Time dots on both paths: one per second of the trial on each, within the window shown.
    assert sum(1 for line in top.get_lines() if line.get_marker() == "o") >= 2 * 10
    assert speed.get_ylabel() == "robot speed v [m/s]" and ttc.get_ylabel() == "PTTC t_c [s]"
    assert len(ttc.get_lines()) >= 1 and ttc.get_xlabel() == "t [s]"


@pytest.mark.parametrize("fmt,magic", [("pdf", b"%PDF-"), ("svg", b"<?xml")])
def test_the_figure_writes_vector_output(result, fmt, magic):
    buf = io.BytesIO()
    trial_figure(result).savefig(buf, format=fmt)
    data = buf.getvalue()
    assert data.startswith(magic)
    if fmt == "svg":
        assert b"<image" not in data  # no raster inside: every mark is a path
