"""app.analysis.figures: valid files in every format, one axes per key, empty variants, labels."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from app.analysis import figures
from app.analysis import paper_stats as stats

SVG_NS = "{http://www.w3.org/2000/svg}"


def table(rng, keys, empty=()):
    return {v: ({} if v in empty else {k: rng.normal(size=15) for k in keys}) for v in stats.VARIANTS}


def trials(rng, simulated=False):
    out = []
    for i, v in enumerate(stats.VARIANTS * 4):
        out.append({"participant_code": "P1", "order": i, "variant": v, "state": "rated",
                    "simulated": simulated,
                    "metrics": {k: float(rng.normal(1.0, 0.3)) for k in stats.METRICS},
                    "ratings": {k: int(rng.integers(1, 6)) for k in stats.RATINGS}})
    return out


@pytest.mark.parametrize("keys", [stats.METRICS, stats.RATINGS, ("T_p",), stats.METRICS + stats.RATINGS])
def test_one_axes_per_key(keys):
    fig = figures.metric_boxplots(table(np.random.default_rng(0), keys), keys, "t")
    assert len(fig.axes) == len(keys)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == [stats.LABELS[k] for k in keys]
    for ax in fig.axes:
        assert [t.get_text().split("\n")[0] for t in ax.get_xticklabels()] == list(stats.VARIANTS)


def test_empty_variant_and_degenerate_data():
    rng = np.random.default_rng(1)
    tab = table(rng, stats.METRICS, empty=("PSFM",))
    tab["SFM"]["T_p"] = [2.0, 2.0, 2.0]  # no spread: box only, no violin
    tab["TSFM"]["T_p"] = [np.inf, 1.0, None, np.nan]  # only one finite value
    fig = figures.metric_boxplots(tab, stats.METRICS)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == ["SFM\nn=3", "PSFM\nn=0", "TSFM\nn=1", "PTSFM\nn=15"]
    assert any(t.get_text() == "no data" for t in ax.texts)
    # Bytes still render.
    assert figures.figure_bytes(fig, "png").startswith(b"\x89PNG\r\n\x1a\n")


def test_no_variants_at_all():
    fig = figures.metric_boxplots({}, stats.RATINGS)
    assert len(fig.axes) == 4
    assert all(any(t.get_text() == "no data" for t in ax.texts) for ax in fig.axes)
    data = figures.results_figure([], "ratings", "svg")
    ET.fromstring(data)


def test_formats_magic_numbers():
    rng = np.random.default_rng(2)
    tr = trials(rng)
    svg = figures.results_figure(tr, "metrics", "svg")
    png = figures.results_figure(tr, "ratings", "png")
    pdf = figures.results_figure(tr, "metrics", "pdf")
    root = ET.fromstring(svg)
    assert root.tag == SVG_NS + "svg"
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert pdf[:5] == b"%PDF-" and pdf.rstrip().endswith(b"%%EOF")
    # Reproducible: no dates in the metadata.
    assert figures.results_figure(tr, "metrics", "svg") == svg


def test_simulated_label():
    rng = np.random.default_rng(3)
    svg_sim = figures.results_figure(trials(rng, simulated=True), "metrics", "svg").decode()
    svg_real = figures.results_figure(trials(rng, simulated=False), "metrics", "svg").decode()
    assert "SIMULATED" in svg_sim
    assert "SIMULATED" not in svg_real
    fig = figures.metric_boxplots(table(rng, ("T_p",)), ("T_p",), "x", simulated=True)
    assert "SIMULATED" in fig.get_suptitle()


def test_only_counting_trials_are_drawn():
    rng = np.random.default_rng(4)
    tr = trials(rng)
    tr.append({"participant_code": "P1", "order": 50, "variant": "SFM", "state": "aborted",
               "metrics": {k: 9.0 for k in stats.METRICS}, "ratings": None})
    vals = stats.trial_values(tr)
    fig = figures.metric_boxplots(vals["table"], ("T_p",))
    assert fig.axes[0].get_xticklabels()[0].get_text() == "SFM\nn=4"


def test_bad_arguments():
    with pytest.raises(ValueError, match="fmt"):
        figures.results_figure([], "metrics", "gif")
    with pytest.raises(ValueError, match="keys"):
        figures.results_figure([], ["T_p", "bogus"], "svg")
    with pytest.raises(ValueError, match="keys"):
        figures.resolve_keys([])
    assert figures.resolve_keys("T_p,comfort") == ("T_p", "comfort")
