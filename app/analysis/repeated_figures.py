"""Figures of the repeated-measures view, drawn from an ``Analysis`` (no trial data needed).

* ``participant_figure``: per measure, every participant's median per variant as a
  point, a participant's variants joined by a line (paired data shown as paired), the
  median of the medians as a bar.
* ``interaction_figure``: the 2×2 interaction plot — median of the participant
  medians against PTTC off/on, one line per prediction level.
* ``likert_figure``: diverging stacked bars of the four rating items per variant,
  share of each answer 1–5 centred on the neutral answer 3.

Matplotlib's object API (``Figure``, Agg), like ``app.analysis.figures``; simulated
data is labelled on the figure.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from app.analysis.figures import _color, _grid, figure_bytes
from app.analysis.paper_stats import RATINGS

KINDS = ("participants", "interaction", "likert")
LIKERT_COLORS = ("#b2182b", "#ef8a62", "#d9d9d9", "#67a9cf", "#2166ac")


def _mark_simulated(fig: Figure, title: str, simulated: bool) -> None:
    fig.suptitle(f"{title} — SIMULATED DATA" if simulated else title, fontsize=12, fontweight="bold",
                 color="#B00020" if simulated else "black")
    if simulated:
        fig.text(0.5, 0.5, "SIMULATED", fontsize=54, color="#B00020", alpha=0.10, ha="center",
                 va="center", rotation=20, transform=fig.transFigure, zorder=0)


def _labels(analysis: Mapping[str, Any]) -> dict[str, str]:
    return {m["key"]: m["label"] for m in analysis["measures"]}


def participant_figure(analysis: Mapping[str, Any], keys: Sequence[str] | None = None) -> Figure:
    """Every participant's medians per variant, joined per participant."""
    keys = list(keys or analysis["medians"])
    variants = analysis["variants"]
    labels = _labels(analysis)
    rows, cols = _grid(max(len(keys), 1))
    fig = Figure(figsize=(3.4 * cols + 0.4, 3.0 * rows + 0.7), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(keys):]:
        fig.delaxes(ax)
    x = np.arange(len(variants))
    for ax, key in zip(axes, keys):
        per = analysis["medians"][key]
        for vals in per.values():
            y = np.array([np.nan if vals.get(v) is None else vals[v] for v in variants], float)
            ax.plot(x, y, "-", color="#999999", alpha=0.6, linewidth=0.9, zorder=1)
            ax.scatter(x, y, s=14, c=[_color(v, i) for i, v in enumerate(variants)], zorder=2,
                       edgecolors="black", linewidths=0.3)
        agg = analysis["aggregates"][key]
        meds = [agg[v]["median"] for v in variants]
        ax.scatter(x, [np.nan if m is None else m for m in meds], marker="_", s=500, color="black",
                   zorder=3, label="median")
        ax.set_xticks(x, [f"{v}\nn={agg[v]['n']}" for v in variants], fontsize=8)
        ax.set_title(labels.get(key, key), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        if key in RATINGS:
            ax.set_ylim(0.5, 5.5)
    _mark_simulated(fig, "Participant medians per variant (lines join a participant)",
                    analysis["simulated"])
    return fig


def interaction_figure(analysis: Mapping[str, Any], keys: Sequence[str] | None = None) -> Figure:
    """PTTC (off → on) × prediction interaction plot of the participant medians."""
    keys = list(keys or analysis["medians"])
    labels = _labels(analysis)
    if analysis["blinded"]:  # one note, not a grid of empty axes
        fig = Figure(figsize=(6.0, 1.6), layout="constrained")
        fig.text(0.5, 0.4, "The study is blinded: which letter has PTTC or prediction is unknown.",
                 ha="center", va="center", color="gray")
        _mark_simulated(fig, "Interaction: PTTC × prediction", analysis["simulated"])
        return fig
    rows, cols = _grid(max(len(keys), 1))
    fig = Figure(figsize=(3.2 * cols + 0.4, 2.8 * rows + 0.7), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(keys):]:
        fig.delaxes(ax)
    for ax, key in zip(axes, keys):
        ax.set_title(labels.get(key, key), fontsize=9)
        agg = analysis["aggregates"][key]
        for off, on, name, color in (("SFM", "TSFM", "no prediction", "#0072B2"),
                                     ("PSFM", "PTSFM", "prediction", "#E69F00")):
            y = [agg.get(v, {}).get("median") for v in (off, on)]
            ax.plot([0, 1], [np.nan if m is None else m for m in y], "o-", color=color, label=name)
        ax.set_xticks([0, 1], ["PTTC off", "PTTC on"], fontsize=8)
        ax.set_xlim(-0.3, 1.3)
        ax.grid(alpha=0.3)
    if keys:
        axes[0].legend(fontsize=7, loc="best")
    _mark_simulated(fig, "Interaction: PTTC × prediction (median of participant medians)",
                    analysis["simulated"])
    return fig


def likert_figure(analysis: Mapping[str, Any]) -> Figure:
    """Diverging stacked bars: share of answers 1–5 per variant and item, centred on 3."""
    counts = analysis["likert"]
    items = [k for k in RATINGS if k in counts]
    variants = analysis["variants"]
    labels = _labels(analysis)
    fig = Figure(figsize=(7.5, 1.0 + 1.0 * len(items) * max(len(variants), 1) / 4 + 0.8),
                 layout="constrained")
    axes = fig.subplots(max(len(items), 1), 1, squeeze=False).ravel()
    for ax, key in zip(axes, items):
        c = np.asarray([counts[key][v] for v in variants], float).reshape(-1, 5)
        share = c / np.where(c.sum(1, keepdims=True) == 0, 1, c.sum(1, keepdims=True)) * 100
        left = -(share[:, 0] + share[:, 1] + share[:, 2] / 2)
        y = np.arange(len(variants))
        for j in range(5):
            ax.barh(y, share[:, j], left=left, color=LIKERT_COLORS[j], edgecolor="white",
                    label=str(j + 1), height=0.7)
            left = left + share[:, j]
        ax.axvline(0, color="black", linewidth=0.8)
        ax.set_yticks(y, [f"{v} (n={int(c[i].sum())})" for i, v in enumerate(variants)], fontsize=8)
        ax.invert_yaxis()
        ax.set_xlim(-100, 100)
        ax.set_title(labels.get(key, key), fontsize=9, loc="left")
        ax.set_xlabel("% of rated trials (left of 0: answers 1–2 and half of 3)", fontsize=7)
    if items:
        axes[0].legend(ncol=5, fontsize=7, loc="lower right", bbox_to_anchor=(1, 1.02), frameon=False)
    _mark_simulated(fig, "Ratings per variant (1 = worst, 5 = best)", analysis["simulated"])
    return fig


def render(kind: str, analysis: Mapping[str, Any], fmt: str = "svg",
           keys: Sequence[str] | None = None) -> bytes:
    """One of ``KINDS`` as SVG/PNG/PDF bytes."""
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    if kind == "likert":
        fig = likert_figure(analysis)
    else:
        fig = (participant_figure if kind == "participants" else interaction_figure)(analysis, keys)
    return figure_bytes(fig, fmt)
