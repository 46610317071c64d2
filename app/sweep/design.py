"""Design points: where in the spec's space each simulated campaign runs.

The unit hypercube is filled by ``scipy.stats.qmc`` (Sobol', Latin hypercube) or by a
seeded generator (random) or as a full factorial (grid), then mapped through each
``Dimension``.  The ``sobol`` design is Saltelli's scheme: two Sobol' matrices A and
B of ``points`` rows and, for every dimension i, A with column i from B (AB_i) — the
``n (d + 2)`` evaluations that ``scipy.stats.sobol_indices`` turns into first-order
and total variance-based sensitivity indices.  Every point carries its block (A, B,
AB_i) and base row so the report can rebuild that structure.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import qmc

from app.sweep.spec import DesignKind, SweepSpec


@dataclass(frozen=True)
class DesignPoint:
    """Point ``index`` of the design: ``values`` (dimension key, value) in spec order,
    its Saltelli ``block`` ("A", "B", "AB3" …; "" outside the sobol design) and
    ``base`` row within the block."""

    index: int
    values: tuple[tuple[str, Any], ...]
    block: str = ""
    base: int = 0

    def as_dict(self) -> dict[str, Any]:
        return dict(self.values)


def unit_design(spec: SweepSpec) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """(m, d) coordinates in [0, 1) and each row's (block, base) for the non-grid kinds."""
    d, n = len(spec.dimensions), spec.points
    if spec.design is DesignKind.RANDOM:
        return np.random.default_rng(spec.seed).random((n, d)), [("", j) for j in range(n)]
    if spec.design is DesignKind.LHS:
        return qmc.LatinHypercube(d, rng=spec.seed).random(n), [("", j) for j in range(n)]
    assert spec.design is DesignKind.SOBOL
    ab = qmc.Sobol(2 * d, scramble=True, rng=spec.seed).random(n)
    a, b = ab[:, :d], ab[:, d:]
    blocks = [a, b]
    labels = [("A", j) for j in range(n)] + [("B", j) for j in range(n)]
    for i in range(d):
        mixed = a.copy()
        mixed[:, i] = b[:, i]
        blocks.append(mixed)
        labels += [(f"AB{i}", j) for j in range(n)]
    return np.vstack(blocks), labels


def build_design(spec: SweepSpec) -> list[DesignPoint]:
    """Every design point of ``spec`` (one point when it has no dimensions)."""
    dims = spec.dimensions
    if not dims:
        return [DesignPoint(0, ())]
    keys = [dim.key for dim in dims]
    if spec.design is DesignKind.GRID:
        combos = itertools.product(*(dim.levels(spec.levels) for dim in dims))
        return [DesignPoint(i, tuple(zip(keys, combo))) for i, combo in enumerate(combos)]
    unit, labels = unit_design(spec)
    return [DesignPoint(i, tuple((dim.key, dim.at(float(u))) for dim, u in zip(dims, row)),
                        block, base)
            for i, (row, (block, base)) in enumerate(zip(unit, labels))]
