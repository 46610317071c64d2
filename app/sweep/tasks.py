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

from app.analysis.campaign import EXTRA, METRICS, plan_campaign
from app.sweep.claims import CLAIMS, evaluate, medians
from app.sweep.design import DesignPoint
from app.sweep.spec import RunConfig, SweepSpec, resolve
from nav_core.navigators import load_navigator
from nav_core.params import Variant, params_for
from nav_core.ped_model import PedModel
from nav_core.ped_traits import draw_traits
from nav_core.sensing import SimModel
from nav_core.sim import TrialSpec, run_trial_groups
from robot_link.sim_sensing import observers_for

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
    navigators: tuple[tuple[str, str], ...] = ()  # own navigators: name -> "package.module:Name"
    sensing: str = "ideal"
    base: str = "ideal"

    @property
    def trials(self) -> int:
        return len(self.runs) * self.participants * self.repeats * len(self.variants)


def plan_tasks(spec: SweepSpec, points: Sequence[DesignPoint]) -> list[Task]:
    """Runs (point-major, then seed) grouped ``spec.chunk`` to a task."""
    runs = [Run(i * len(spec.seeds) + j, point, seed, resolve(spec, point.as_dict()))
            for i, point in enumerate(points) for j, seed in enumerate(spec.seeds)]
    return [Task(k // spec.chunk, tuple(runs[k:k + spec.chunk]), spec.participants,
                 spec.repeats, spec.variants, spec.batch, spec.navigators, spec.sensing, spec.base)
            for k in range(0, len(runs), spec.chunk)]


def participant(config: RunConfig, seed: int, index: int):
    """Participant ``index``'s traits in a run with campaign ``seed``: the stream of
    ``app.analysis.campaign.participant_traits``, through the run's trait centres."""
    return draw_traits(np.random.default_rng([seed, index, 0xBEEF]), None,
                       dict(config.centre), config.p_right)


def _head(run: Run) -> dict[str, Any]:
    cfg = run.config
    design = {k: v for k, v in run.point.values if k not in ("scenario", "pedestrian")}
    return {"point": run.point.index, "run": run.index, "campaign_seed": run.seed, **design,
            "scenario": cfg.scenario, "pedestrian": cfg.pedestrian.value}


def simulate_runs(runs: Sequence[Run], task: Task) -> list[list[dict[str, Any]]]:
    """Each run's trial rows, in plan order.

    Trials of different runs share a lockstep batch whenever their navigator sees the same
    thing — variant, its parameters, the pedestrian model and the scenario — e.g. the
    same point under several campaign seeds, or SFM's trials at points that differ only
    in a PTTC constant; and the groups of one pedestrian model step together, each
    navigator on its own rows.  Larger batches amortise a tick's fixed cost;
    ``run_trial_groups`` guarantees each trial's result is what it gives alone, so the
    grouping changes no row.
    """
    plans = [plan_campaign(task.participants, task.repeats, run.seed, task.variants)
             for run in runs]
    traits = [[participant(run.config, run.seed, p) for p in range(task.participants)]
              for run in runs]
    groups: dict[tuple, list[tuple[int, int]]] = {}
    for r, (run, plan) in enumerate(zip(runs, plans)):
        cfg = run.config
        for i, trial in enumerate(plan):
            key = (trial.variant, cfg.params_of(trial.variant), cfg.model, cfg.scenario)
            groups.setdefault(key, []).append((r, i))
    rows: list[list[dict[str, Any]]] = [[{}] * len(plan) for plan in plans]
    heads = [_head(run) for run in runs]
    # A researcher's own navigator is loaded in the worker (it need not pickle; its own
    # parameters are its business), once per task.
    own = {name: load_navigator(spec) for name, spec in task.navigators}
    sim = SimModel.named(task.sensing, task.base)
    observers = observers_for(sim)
    # Each group's trials ``batch`` at a time, and the pieces of one pedestrian model stepped
    # together, up to ``batch`` × the variants per lockstep (run_trial_groups: each navigator
    # on its own rows, the rest of a tick once for all): the tick's fixed cost is shared.
    pieces: dict[PedModel, list[tuple[tuple, list[tuple[int, int]]]]] = {}
    for key, members in groups.items():
        for start in range(0, len(members), task.batch):
            pieces.setdefault(key[2], []).append((key, members[start:start + task.batch]))
    room = task.batch * max(1, len(task.variants))
    for model, queue in pieces.items():
        while queue:
            take: list[tuple[tuple, list[tuple[int, int]]]] = []
            size = 0
            while queue and (not take or size + len(queue[0][1]) <= room):
                take.append(queue.pop(0))
                size += len(take[-1][1])
            for (key, batch), results in zip(take, run_trial_groups(
                    [_group(key, batch, traits, plans, own) for key, batch in take], model=model,
                    sim=sim, observers=observers)):
                name = key[0]
                for (r, i), result in zip(batch, results):
                    p = plans[r][i]
                    metrics = result.metrics.as_dict() if result.metrics is not None else {}
                    rows[r][i] = {**heads[r], "participant": f"S{p.participant + 1:02d}",
                                  "order": p.order, "round": p.round, "variant": name,
                                  "seed": p.seed, "collided": bool(result.collided),
                                  "reached_goal": bool(result.reached_goal),
                                  **{k: float(metrics.get(k, math.nan)) for k in METRICS + EXTRA}}
    return rows


def _group(key: tuple, batch: list[tuple[int, int]], traits, plans, own) -> tuple:
    """``(specs, variant, params)`` of ``run_trial_groups`` for ``batch``'s trials of group
    ``key``: the paper's variant with the point's parameters, or an own navigator."""
    name, params, _, scenario = key
    specs = [TrialSpec(scenario, traits[r][plans[r][i].participant], plans[r][i].seed)
             for r, i in batch]
    if name in own:
        return specs, own[name], None
    return specs, Variant(name), params_for(Variant(name), params)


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
    for run, rows in zip(task.runs, simulate_runs(task.runs, task)):
        trials += rows
        points.append(summary_row(_head(run), run, rows))
    return task.index, trials, points
