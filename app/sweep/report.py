"""A sweep's report: ``DIR/report.md`` and its figures, from ``DIR/points.parquet``.

For each of the paper's 11 claims: the share of design points where it holds, and
where it holds (the share per bin or level of every dimension — main effects — and,
for the ``sobol`` design, first-order and total Sobol' indices of its margin from
``scipy.stats.sobol_indices`` given the A, B and AB_i evaluations).  Then safety
(median T_p and D_min) against efficiency (median duration) per variant, with each
variant's Pareto front over the design points.  Reads only the per-point table, which
is small however many trials the sweep ran.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from matplotlib.figure import Figure
from scipy import stats

from app.analysis.figures import VARIANT_COLORS, figure_bytes
from app.sweep.claims import CLAIMS, CORRELATED
from app.sweep.spec import DesignKind, Dimension, SweepSpec

BINS = 4  # numeric dimensions are cut into this many quantile bins for main effects


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.3g}" if math.isfinite(x) else str(x)
    return str(x)


def per_point(rows: list[dict], spec: SweepSpec) -> list[dict]:
    """One entry per design point: runs averaged over the campaign seeds (margins and
    medians by mean, a claim holds by majority of its evaluable runs)."""
    by_point: dict[int, list[dict]] = {}
    for r in rows:
        by_point.setdefault(r["point"], []).append(r)
    out = []
    for _, runs in sorted(by_point.items()):
        merged = dict(runs[0])
        for key, value in runs[0].items():
            if key.endswith("_margin") or "." in key and isinstance(value, float) \
                    and key.split(".")[1] in spec.variants:
                vals = np.array([r[key] for r in runs], float)
                merged[key] = float(np.mean(vals)) if np.isfinite(vals).all() else \
                    float(np.median(vals))
        for claim in CLAIMS:
            verdicts = [r[f"claim{claim.number}"] for r in runs
                        if r[f"claim{claim.number}"] is not None]
            merged[f"claim{claim.number}"] = (None if not verdicts
                                              else sum(verdicts) * 2 > len(verdicts))
        out.append(merged)
    return out


def _value_of(row: dict, dim: Dimension) -> Any:
    return row[dim.key]


def main_effects(points: list[dict], dim: Dimension) -> tuple[list[str], np.ndarray]:
    """Bin labels and (11, bins) share of points where each claim holds (NaN: none)."""
    values = [_value_of(p, dim) for p in points]
    if dim.values:
        levels = list(dim.values)
        index = [levels.index(v) for v in values]
        labels = [_fmt(v) for v in levels]
    else:
        x = np.array(values, float)
        edges = np.unique(np.quantile(x, np.linspace(0, 1, BINS + 1)))
        if len(edges) < 2:
            edges = np.array([x.min(), x.max() + 1e-12])
        index = list(np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2))
        labels = [f"{_fmt(float(a))}–{_fmt(float(b))}" for a, b in itertools.pairwise(edges)]
    share = np.full((len(CLAIMS), len(labels)), np.nan)
    for c, claim in enumerate(CLAIMS):
        for b in range(len(labels)):
            verdicts = [points[i][f"claim{claim.number}"] for i in range(len(points))
                        if index[i] == b and points[i][f"claim{claim.number}"] is not None]
            if verdicts:
                share[c, b] = float(np.mean(verdicts))
    return labels, share


def sobol_table(points: list[dict], spec: SweepSpec) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Claim number → (S1, ST) over the dimensions, for the sobol design's margins."""
    if spec.design is not DesignKind.SOBOL or not spec.dimensions:
        return {}
    d, n = len(spec.dimensions), spec.points
    by_block = {(p["block"], p["base"]): p for p in points}
    numbers, f_a, f_b, f_ab = [], [], [], []
    for claim in CLAIMS:
        key = f"claim{claim.number}_margin"

        def col(block: str, key: str = key) -> np.ndarray:
            return np.array([by_block[(block, j)][key] for j in range(n)], float)

        a, b = col("A"), col("B")
        ab = np.stack([col(f"AB{i}") for i in range(d)])
        if np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(ab).all() \
                and np.var(np.concatenate([a, b])) > 0:
            numbers.append(claim.number)
            f_a.append(a)
            f_b.append(b)
            f_ab.append(ab)
    if not numbers:
        return {}
    # All claims at once: outputs (s, n), AB (d, s, n).  (scipy 1.17 fails on s = 1, so a
    # lone claim is passed twice.)
    twice = 2 if len(numbers) == 1 else 1
    res = stats.sobol_indices(func={"f_A": np.array(f_a * twice), "f_B": np.array(f_b * twice),
                                    "f_AB": np.stack(f_ab * twice, axis=1)}, n=n)
    s1 = np.asarray(res.first_order).reshape(-1, d)  # scipy squeezes d = 1
    st = np.asarray(res.total_order).reshape(-1, d)
    return {number: (s1[k], st[k]) for k, number in enumerate(numbers)}


def pareto_front(cost: np.ndarray, benefit: np.ndarray) -> np.ndarray:
    """Indices not dominated when ``cost`` is minimised and ``benefit`` maximised,
    sorted by cost.  (Hand-written: a sort and one pass; no library in our
    dependencies offers a public two-objective front.)"""
    ok = np.flatnonzero(np.isfinite(cost) & ~np.isnan(benefit))
    order = ok[np.lexsort((-benefit[ok], cost[ok]))]
    front, best = [], -math.inf
    for i in order:
        if benefit[i] > best:
            front.append(i)
            best = benefit[i]
    return np.array(front, int)


def write_report(out: Path, spec: SweepSpec) -> Path:
    """Render ``out/report.md`` and ``out/figures/*.png``; returns the report's path."""
    out = Path(out)
    rows = pq.read_table(out / "points.parquet").to_pylist()
    points = per_point(rows, spec)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    trials = sum(r["trials"] for r in rows)
    lines = [
        "# Sweep report (simulated)", "",
        f"{len(points)} design points × {len(spec.seeds)} campaign seed(s) = {len(rows)} "
        f"campaigns of {spec.participants} participants × {len(spec.variants)} variants × "
        f"{spec.repeats} repeats: {trials} trials, "
        f"{sum(r['collisions'] for r in rows)} with contact.",
        f"Design `{spec.design.value}`; scenario `{spec.scenario}`, pedestrian "
        f"`{spec.pedestrian.value}` unless a dimension says otherwise.", ""]
    if spec.dimensions:
        lines += ["| dimension | range or values |", "|---|---|"]
        for dim in spec.dimensions:
            what = (", ".join(map(_fmt, dim.values)) if dim.values
                    else f"{_fmt(dim.low)} … {_fmt(dim.high)}" + (" (log)" if dim.log else ""))
            lines.append(f"| `{dim.key}` | {what} |")
        lines.append("")

    shares = _claims_section(lines, points)
    (figdir / "claims.png").write_bytes(figure_bytes(_claims_figure(shares), "png"))
    lines += ["![share of design points where each claim holds](figures/claims.png)", ""]

    if spec.dimensions:
        effects = [main_effects(points, dim) for dim in spec.dimensions]
        _regions_section(lines, spec.dimensions, effects)
        (figdir / "main_effects.png").write_bytes(
            figure_bytes(_effects_figure(spec.dimensions, effects), "png"))
        lines += ["![main effects](figures/main_effects.png)", ""]
        sob = sobol_table(points, spec)
        _sobol_section(lines, spec, sob)
        if sob:
            (figdir / "sobol.png").write_bytes(figure_bytes(_sobol_figure(spec, sob), "png"))
            lines += ["![Sobol indices](figures/sobol.png)", ""]

    _pareto_section(lines, points, spec)
    (figdir / "pareto.png").write_bytes(figure_bytes(_pareto_figure(points, spec), "png"))
    lines += ["![safety against efficiency](figures/pareto.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _claims_section(lines: list[str], points: list[dict]) -> list[float]:
    lines += ["## The paper's claims", "",
              "A claim holds at a design point when its margin is > 0 (medians per variant; "
              "\"≈\" = medians within 10 % of the larger; claim 8: Spearman ρ(D_min, D_lat) > "
              f"{CORRELATED}). See docs/sweeps.md.", "",
              "| # | claim | holds at | share | median margin |", "|---|---|---|---|---|"]
    shares = []
    for claim in CLAIMS:
        verdicts = [p[f"claim{claim.number}"] for p in points
                    if p[f"claim{claim.number}"] is not None]
        margins = np.array([p[f"claim{claim.number}_margin"] for p in points], float)
        share = float(np.mean(verdicts)) if verdicts else math.nan
        shares.append(share)
        med = float(np.nanmedian(margins)) if np.isfinite(margins).any() else math.nan
        lines.append(f"| {claim.number} | {claim.text} | {sum(verdicts)}/{len(verdicts)} | "
                     f"{_fmt(share * 100) + ' %' if verdicts else '—'} | {_fmt(med)} |")
    lines.append("")
    return shares


def _regions_section(lines: list[str], dims: Sequence[Dimension], effects) -> None:
    lines += ["## Where each claim holds (main effects)", "",
              "For each claim, the dimension whose bins (quantile bins of the design's "
              "values, or its levels) change the share of points where it holds the most, "
              "and the bin where it holds most often.", "",
              "| # | strongest dimension | share per bin | best bin |", "|---|---|---|---|"]
    for c, claim in enumerate(CLAIMS):
        spread, best = -1.0, None
        for dim, (labels, share) in zip(dims, effects):
            row = share[c]
            if np.isfinite(row).sum() < 2:
                continue
            s = float(np.nanmax(row) - np.nanmin(row))
            if s > spread:
                spread, best = s, (dim, labels, row)
        if best is None:
            lines.append(f"| {claim.number} | — | — | — |")
            continue
        dim, labels, row = best
        cells = ", ".join(f"{lab}: {_fmt(v * 100)} %" if np.isfinite(v) else f"{lab}: —"
                          for lab, v in zip(labels, row))
        lines.append(f"| {claim.number} | `{dim.key}` | {cells} | "
                     f"{labels[int(np.nanargmax(row))]} |")
    lines.append("")


def _sobol_section(lines: list[str], spec: SweepSpec, sob) -> None:
    lines += ["## Variance-based sensitivity (Sobol' indices of each claim's margin)", ""]
    if spec.design is not DesignKind.SOBOL:
        lines += [f"Not available for the `{spec.design.value}` design: Sobol' indices need "
                  "the `sobol` design (Saltelli's A, B, AB_i points).", ""]
        return
    if not sob:
        lines += ["No claim's margin varied over finite values at every point.", ""]
        return
    keys = [d.key for d in spec.dimensions]
    lines += [f"First-order S1 / total ST from `scipy.stats.sobol_indices` over "
              f"{spec.points} base points (estimates: with few points they can leave [0, 1]).",
              "", "| # | " + " | ".join(f"`{k}` S1 / ST" for k in keys) + " |",
              "|---|" + "---|" * len(keys)]
    for number, (s1, st) in sob.items():
        lines.append(f"| {number} | " + " | ".join(f"{a:.2f} / {b:.2f}" for a, b in zip(s1, st))
                     + " |")
    lines.append("")


def _pareto_section(lines: list[str], points: list[dict], spec: SweepSpec) -> None:
    lines += ["## Safety against efficiency, per variant", "",
              "Pareto front over the design points: no other point has both a shorter median "
              "duration and a higher median T_p (resp. D_min).", ""]
    for variant in spec.variants:
        cost = np.array([p[f"duration.{variant}"] for p in points], float)
        for safety in ("T_p", "D_min"):
            benefit = np.array([p[f"{safety}.{variant}"] for p in points], float)
            front = pareto_front(cost, benefit)
            cells = "; ".join(f"point {points[i]['point']} ({_fmt(cost[i])} s, "
                              f"{_fmt(benefit[i])})" for i in front[:8])
            more = f" … {len(front) - 8} more" if len(front) > 8 else ""
            lines.append(f"- **{variant}**, duration vs {safety}: {cells}{more}")
    lines.append("")


def _claims_figure(shares: list[float]) -> Figure:
    fig = Figure(figsize=(7, 3.2), layout="constrained")
    ax = fig.add_subplot()
    x = np.arange(1, len(CLAIMS) + 1)
    ax.bar(x, [0 if math.isnan(s) else 100 * s for s in shares], color="#0072B2")
    ax.set_xticks(x)
    ax.set_ylim(0, 100)
    ax.set_xlabel("claim")
    ax.set_ylabel("design points where it holds [%]")
    ax.set_title("The paper's claims across the sweep (SIMULATED)")
    return fig


def _effects_figure(dims: Sequence[Dimension], effects) -> Figure:
    n = len(dims)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.2 * cols, 3.8 * rows), layout="constrained")
    for k, (dim, (labels, share)) in enumerate(zip(dims, effects)):
        ax = fig.add_subplot(rows, cols, k + 1)
        im = ax.imshow(np.ma.masked_invalid(share), vmin=0, vmax=1, cmap="viridis",
                       aspect="auto")
        ax.set_yticks(range(len(CLAIMS)), [str(c.number) for c in CLAIMS])
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
        ax.set_title(dim.key, fontsize=9)
        ax.set_ylabel("claim")
    fig.colorbar(im, ax=fig.axes, label="share of points where the claim holds")
    fig.suptitle("Main effects (SIMULATED)")
    return fig


def _sobol_figure(spec: SweepSpec, sob) -> Figure:
    keys = [d.key for d in spec.dimensions]
    fig = Figure(figsize=(min(12, max(5, 0.3 * len(sob) * len(keys))), 3.6), layout="constrained")
    ax = fig.add_subplot()
    numbers = list(sob)
    width = 0.8 / len(keys)
    for i, key in enumerate(keys):
        ax.bar(np.arange(len(numbers)) + i * width, [np.clip(sob[c][1][i], 0, 1) for c in numbers],
               width, label=key)
    ax.set_xticks(np.arange(len(numbers)) + 0.4 - width / 2, [str(c) for c in numbers])
    ax.set_xlabel("claim")
    ax.set_ylabel("total Sobol' index ST")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    ax.set_title("Which dimension moves each claim's margin (SIMULATED)")
    return fig


def _pareto_figure(points: list[dict], spec: SweepSpec) -> Figure:
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    for k, safety in enumerate(("T_p", "D_min")):
        ax = fig.add_subplot(1, 2, k + 1)
        for variant in spec.variants:
            cost = np.array([p[f"duration.{variant}"] for p in points], float)
            benefit = np.array([p[f"{safety}.{variant}"] for p in points], float)
            color = VARIANT_COLORS.get(variant, "#999999")
            shown = np.where(np.isfinite(benefit), benefit, np.nan)
            ax.scatter(cost, shown, s=12, alpha=0.45, color=color)
            front = pareto_front(cost, benefit)
            front = front[np.isfinite(benefit[front])]
            ax.plot(cost[front], benefit[front], "-o", ms=4, color=color, label=variant)
        ax.set_xlabel("median duration [s]")
        ax.set_ylabel({"T_p": "median T_p [s]", "D_min": "median D_min [m]"}[safety])
        ax.legend(fontsize=7)
    fig.suptitle("Safety against efficiency per design point, Pareto fronts (SIMULATED)")
    return fig
