"""What a worker runs: chunks of campaigns, each campaign as lockstep batches.

A *run* is one design point with one campaign seed: the paper's design (simulated
participants × variants × repeats, Williams order, ``app.analysis.campaign``) with the
point's parameters, pedestrian and scenario.  Its trials of one variant go through
``nav_core.sim.run_trials`` ``batch`` at a time, one navigator call per tick for the
batch.  A *task* is ``chunk`` consecutive runs, so that the per-task overhead of an
executor (pickling, scheduling, a Parquet part) stays small against its work.

Every random number comes from the run's campaign seed, the participant and the
trial's place in the schedule (``plan_campaign``), never from which worker runs what,
so the rows are the same bit for bit on any executor with any worker count.  Design
points share campaign seeds on purpose (common random numbers: two points differ by
their parameters, not by their participants' draws).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.analysis.campaign import EXTRA, METRICS, plan_campaign, variant_batches
from app.sweep.claims import CLAIMS, evaluate, medians
from app.sweep.design import DesignPoint
from app.sweep.spec import RunConfig, SweepSpec, resolve
from nav_core.params import Variant, params_for
from nav_core.ped_traits import draw_traits
from nav_core.sim import TrialSpec, run_trials

SUMMARY_KEYS = METRICS + ("duration",)


@dataclass(frozen=True)
class Run:
    """Run ``index``: design ``point`` with campaign seed ``seed`` and its ``config``."""

    index: int
    point: DesignPoint
    seed: int
    config: RunConfig


@dataclass(frozen=True)
class Task:
    """Task ``index``: consecutive runs, with the campaign shape they share."""

    index: int
    runs: tuple[Run, ...]
    participants: int
    repeats: int
    variants: tuple[str, ...]
    batch: int

    @property
    def trials(self) -> int:
        return len(self.runs) * self.participants * self.repeats * len(self.variants)


def plan_tasks(spec: SweepSpec, points: Sequence[DesignPoint]) -> list[Task]:
    """Runs (point-major, then seed) grouped ``spec.chunk`` to a task."""
    runs = [Run(i * len(spec.seeds) + j, point, seed, resolve(spec, point.as_dict()))
            for i, point in enumerate(points) for j, seed in enumerate(spec.seeds)]
    return [Task(k // spec.chunk, tuple(runs[k:k + spec.chunk]), spec.participants,
                 spec.repeats, spec.variants, spec.batch)
            for k in range(0, len(runs), spec.chunk)]


def participant(config: RunConfig, seed: int, index: int):
    """Participant ``index``'s traits in a run with campaign ``seed``: the stream of
    ``app.analysis.campaign.participant_traits``, through the run's trait centres."""
    return draw_traits(np.random.default_rng([seed, index, 0xBEEF]), None,
                       dict(config.centre), config.p_right)


def simulate_run(run: Run, task: Task) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The run's trial rows (in plan order) and its one summary row."""
    cfg = run.config
    plan = plan_campaign(task.participants, task.repeats, run.seed, task.variants)
    traits = [participant(cfg, run.seed, p) for p in range(task.participants)]
    design = {k: v for k, v in run.point.values if k not in ("scenario", "pedestrian")}
    head = {"point": run.point.index, "run": run.index, "campaign_seed": run.seed, **design,
            "scenario": cfg.scenario, "pedestrian": cfg.pedestrian.value}
    rows: list[dict[str, Any]] = [{}] * len(plan)
    for chunk in variant_batches([p.variant for p in plan], task.batch):
        variant = Variant(plan[chunk[0]].variant)
        specs = [TrialSpec(cfg.scenario, traits[plan[i].participant], plan[i].seed)
                 for i in chunk]
        results = run_trials(specs, variant, params_for(variant, cfg.params_of(variant.value)),
                             model=cfg.model)
        for i, result in zip(chunk, results):
            p = plan[i]
            metrics = result.metrics.as_dict() if result.metrics is not None else {}
            rows[i] = {**head, "participant": f"S{p.participant + 1:02d}", "order": p.order,
                       "round": p.round, "variant": variant.value, "seed": p.seed,
                       "collided": bool(result.collided),
                       "reached_goal": bool(result.reached_goal),
                       **{k: float(metrics.get(k, math.nan)) for k in METRICS + EXTRA}}
    return rows, summary_row(head, run, rows)


def summary_row(head: dict[str, Any], run: Run, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One row per run: medians per variant and each claim's margin and verdict."""
    med = medians(rows, SUMMARY_KEYS)
    out = {**head, "block": run.point.block, "base": run.point.base, "trials": len(rows),
           "collisions": sum(r["collided"] for r in rows),
           "reached_goal": sum(r["reached_goal"] for r in rows)}
    for variant in med:
        for key in SUMMARY_KEYS:
            out[f"{key}.{variant}"] = med[variant][key]
    margins = evaluate(rows)
    for claim in CLAIMS:
        m = margins[claim.number]
        out[f"claim{claim.number}_margin"] = m
        out[f"claim{claim.number}"] = None if math.isnan(m) else bool(m > 0)
    return out


def run_task(task: Task) -> tuple[int, list[dict[str, Any]], list[dict[str, Any]]]:
    """A task's trial rows and summary rows (runs in order): what a worker returns."""
    trials: list[dict[str, Any]] = []
    points: list[dict[str, Any]] = []
    for run in task.runs:
        rows, summary = simulate_run(run, task)
        trials += rows
        points.append(summary)
    return task.index, trials, points
