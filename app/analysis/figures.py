"""Result figures: per-variant violin + box plots (the paper's Fig. 4 and Fig. 5).

Matplotlib's object API on the Agg backend (``matplotlib.figure.Figure``, never
pyplot), so figures can be drawn from server threads without global state.

``metric_boxplots`` draws any table {variant: {key: values}} (the CLI campaign
uses it); ``results_figure`` selects the trials that count (``app.analysis.paper_stats``) and
renders to SVG, PNG or PDF bytes. Simulated data is labelled "SIMULATED" on the
figure itself, so an exported image cannot be mistaken for a real study.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from app.analysis import paper_stats as stats

FORMATS = ("svg", "png", "pdf")
GROUPS: dict[str, tuple[str, ...]] = {"metrics": stats.METRICS, "ratings": stats.RATINGS}

# Okabe–Ito: distinguishable with the common colour-vision deficiencies.
VARIANT_COLORS = {"SFM": "#0072B2", "PSFM": "#56B4E9", "TSFM": "#D55E00", "PTSFM": "#E69F00"}
_EXTRA_COLORS = ("#009E73", "#CC79A7", "#F0E442", "#999999")


def _color(variant: str, index: int) -> str:
    return VARIANT_COLORS.get(variant, _EXTRA_COLORS[index % len(_EXTRA_COLORS)])


def resolve_keys(keys: str | Sequence[str]) -> tuple[str, ...]:
    """``"metrics"``, ``"ratings"``, ``"all"`` or an explicit list of keys."""
    if isinstance(keys, str):
        if keys == "all":
            return stats.METRICS + stats.RATINGS
        if keys in GROUPS:
            return GROUPS[keys]
        keys = [k.strip() for k in keys.split(",") if k.strip()]
    # Each key once, in the order given: the work is bounded by the known keys, however many
    # times a request repeats one (5,000 repeats once took the server to 6.6 GB).
    keys = tuple(dict.fromkeys(keys))
    if not keys:
        raise ValueError("keys: at least one key is required")
    return keys


def _grid(n: int) -> tuple[int, int]:
    if n <= 3:
        return 1, n
    if n == 4:
        return 2, 2
    cols = 3 if n <= 9 else 4
    return math.ceil(n / cols), cols


def metric_boxplots(
    table: Mapping[str, Mapping[str, Any]],
    keys: Sequence[str],
    title: str | None = None,
    *,
    labels: Mapping[str, str] | None = None,
    simulated: bool = False,
) -> Figure:
    """One axes per key; per variant a violin (when it has spread) with a box on top.

    ``table``: {variant: {key: 1-D values}}; None/NaN/inf are left out of the
    drawing and the count under each variant says how many values were drawn.
    A variant without values gets an empty slot marked "n=0". Ratings (1–5)
    get integer ticks. Returns a ``matplotlib.figure.Figure`` (Agg).
    """
    keys = resolve_keys(keys)
    labels = {**stats.LABELS, **(labels or {})}
    variants = list(table)
    rows, cols = _grid(len(keys))
    fig = Figure(figsize=(3.4 * cols + 0.4, 3.1 * rows + (0.7 if title or simulated else 0.3)),
                 layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(keys):]:
        fig.delaxes(ax)
    for ax, key in zip(axes, keys):
        _draw_key(ax, table, variants, key, labels.get(key, key))
    head = title or ""
    if simulated:
        head = f"{head} — SIMULATED DATA" if head else "SIMULATED DATA"
    if head:
        fig.suptitle(head, fontsize=13, fontweight="bold",
                     color="#B00020" if simulated else "black")
    if simulated:
        fig.text(0.5, 0.5, "SIMULATED", fontsize=60, color="#B00020", alpha=0.10,
                 ha="center", va="center", rotation=20, transform=fig.transFigure, zorder=0)
    return fig


def _draw_key(ax: Any, table: Mapping[str, Mapping[str, Any]], variants: list[str],
              key: str, label: str) -> None:
    pos = np.arange(1, len(variants) + 1, dtype=float)
    ticklabels = []
    for i, (variant, x) in enumerate(zip(variants, pos)):
        raw = np.asarray([np.nan if v is None else v for v in table[variant].get(key, [])], dtype=float)
        vals = raw[np.isfinite(raw)]
        ticklabels.append(f"{variant}\nn={vals.size}")
        color = _color(variant, i)
        if vals.size == 0:
            ax.text(x, 0.5, "no data", rotation=90, ha="center", va="center", color="gray",
                    fontsize=8, transform=ax.get_xaxis_transform())
        if vals.size >= 2 and np.ptp(vals) > 0:
            parts = ax.violinplot([vals], positions=[x], widths=0.8, showextrema=False)
            for body in parts["bodies"]:
                body.set_facecolor(color)
                body.set_edgecolor(color)
                body.set_alpha(0.35)
        if vals.size >= 1:
            bp = ax.boxplot([vals], positions=[x], widths=0.25, patch_artist=True,
                            showfliers=True, manage_ticks=False,
                            medianprops={"color": "black", "linewidth": 1.6},
                            flierprops={"marker": "o", "markersize": 3, "alpha": 0.6})
            for box in bp["boxes"]:
                box.set_facecolor(color)
                box.set_alpha(0.9)
    ax.set_xticks(pos, ticklabels, fontsize=8)
    ax.set_xlim(0.4, len(variants) + 0.6 if variants else 1.6)
    ax.set_title(label, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    if key in stats.RATINGS:
        ax.set_ylim(0.5, 5.5)
        ax.set_yticks([1, 2, 3, 4, 5])
    if not variants:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="gray")


def figure_bytes(fig: Figure, fmt: str = "svg", dpi: int = 150) -> bytes:
    """Serialise ``fig``; metadata dates are left out so output is reproducible."""
    if fmt not in FORMATS:
        raise ValueError(f"fmt: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    meta = {"svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}, "png": {}}[fmt]
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "pedsafe", "svg.fonttype": "none"}):
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=meta)
    return buf.getvalue()


def results_figure(trials: Sequence[Mapping[str, Any]], keys: str | Sequence[str] = "metrics",
                   fmt: str = "svg", *, title: str | None = None,
                   simulated: bool | None = None) -> bytes:
    """The results page's figure of ``keys`` over the trials that count, as bytes.

    ``keys``: "metrics" (Fig. 4), "ratings" (Fig. 5), "all" or a list. Only trials
    that count for the statistics are drawn (see ``app.analysis.paper_stats``). ``simulated``
    defaults to "any trial is simulated".
    """
    if fmt not in FORMATS:
        raise ValueError(f"fmt: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    keys = resolve_keys(keys)
    unknown = [k for k in keys if k not in stats.LABELS]
    if unknown:
        raise ValueError(f"keys: unknown key(s) {', '.join(unknown)}")
    vals = stats.trial_values(trials)
    sim = vals["simulated"] if simulated is None else simulated
    if title is None:
        title = "Subjective ratings per variant" if set(keys) <= set(stats.RATINGS) else (
            "Objective metrics per variant" if set(keys) <= set(stats.METRICS) else "Results per variant")
    fig = metric_boxplots(vals["table"], keys, title, simulated=sim)
    return figure_bytes(fig, fmt)
