"""A simulated study: P participants × variants × R repeats, as the paper's design.

Each simulated participant keeps one set of pedestrian traits (speed, reaction
range, side preference …) for all their trials; their trial order comes from the
same counterbalanced Williams schedule the live study uses (app.study.protocol). Trials
run in a process pool over all cores; results come back in plan order, so a
campaign is deterministic for a given seed whatever the worker count. ``sim``
(nav_core.sensing.SimModel) says how the trials sense and move; with perception each
row also carries the tracks' error against the true pedestrian (nav_core.sensing).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from app.study.protocol import schedule_for
from nav_core import Params, Variant, params_for
from nav_core.navigators import PAPER_VARIANTS, Navigator, load_navigator
from nav_core.ped_settings import PedSettings
from nav_core.pedestrian import draw_traits
from nav_core.sensing import EXACT, SimModel, tracking_error
from nav_core.sim import TrialSpec, run_trials
from robot_link.sim_sensing import SensingParams, observers_for

METRICS = ("T_p", "v_vic", "D_min", "D_lat", "rho_max")
EXTRA = ("path_length", "duration", "min_wall_clearance", "time_in_personal_zone")
TRACKING = ("position_rmse", "velocity_rmse", "data_age", "lag", "unseen_share")


@dataclass(frozen=True)
class SimTrialPlan:
    """One planned trial: participant index (0-based), 1-based order and round, seed."""

    participant: int
    order: int
    round: int
    variant: str
    seed: int


ALL_VARIANTS = tuple(v.value for v in Variant)


def plan_campaign(participants: int = 10, repeats: int = 5, seed: int = 0,
                  variants: Sequence[str] = ALL_VARIANTS) -> list[SimTrialPlan]:
    """Every trial of the campaign, participant by participant in schedule order."""
    if participants < 1:
        raise ValueError(f"participants: must be >= 1, got {participants}")
    if repeats < 1:
        raise ValueError(f"repeats: must be >= 1, got {repeats}")
    plan = []
    for p in range(participants):
        for entry in schedule_for(p, list(variants), repeats):
            # A seed per (campaign, participant, order): independent streams.
            trial_seed = int(np.random.SeedSequence([seed, p, entry.index]).generate_state(1)[0])
            plan.append(SimTrialPlan(p, entry.index, entry.round, entry.variant, trial_seed))
    return plan


def participant_traits(seed: int, participant: int):
    """The simulated participant's pedestrian traits (fixed across their trials)."""
    return draw_traits(np.random.default_rng([seed, participant, 0xBEEF]))


def variant_batches(variants: Sequence[str], batch: int) -> list[list[int]]:
    """Indices into ``variants`` grouped by variant, at most ``batch`` per group: the
    lockstep batches of ``run_trials`` (one navigator and parameter set each)."""
    by_variant: dict[str, list[int]] = {}
    for index, variant in enumerate(variants):
        by_variant.setdefault(variant, []).append(index)
    return [ix[i:i + batch] for ix in by_variant.values() for i in range(0, len(ix), batch)]


@dataclass(frozen=True)
class CampaignJob:
    """One lockstep batch for a worker process: planned trials of ONE variant, the scenario,
    the navigator parameters, the campaign seed, the custom navigators ``{label: spec}``
    (loaded again in the worker: a spec pickles, a navigator object need not) and the
    simulated pedestrians."""

    plans: list[SimTrialPlan]
    scenario: str
    params: Params
    campaign_seed: int
    navigators: dict[str, str] = field(default_factory=dict)
    ped: PedSettings = PedSettings()
    sim: SimModel = EXACT
    sensing: SensingParams | None = None  # for perception (None: the defaults)


def simulate_batch(job: CampaignJob) -> list[dict]:
    """Run planned trials of ONE variant in lockstep; flat, CSV-ready rows."""
    plans, scenario, campaign_seed, ped = job.plans, job.scenario, job.campaign_seed, job.ped
    label = plans[0].variant
    navigator: Navigator | Variant
    if label in job.navigators:
        navigator, params = load_navigator(job.navigators[label]), job.params
    else:
        navigator = Variant(label)
        params = params_for(Variant(label), job.params)
    specs = [TrialSpec(scenario, ped.trial_traits(participant_traits(campaign_seed, p.participant)), p.seed)
             for p in plans]
    rows = []
    observers = observers_for(job.sim, job.sensing)
    for plan, result in zip(plans, run_trials(specs, navigator, params, model=ped.model, sim=job.sim,
                                              observers=observers)):
        row = {"participant": f"S{plan.participant + 1:02d}", "order": plan.order,
               "round": plan.round, "variant": label, "seed": plan.seed,
               "scenario": scenario, "sensing": job.sim.sensing.value, "base": job.sim.base_name,
               "collided": bool(result.collided),
               "reached_goal": bool(result.reached_goal)}
        assert result.metrics is not None  # run_trials computes them (every trial has >= 2 samples)
        metrics = result.metrics.as_dict()
        for key in METRICS + EXTRA:
            row[key] = float(metrics[key])
        if observers is not None:
            row.update({k: float(v) for k, v in tracking_error(result).as_dict().items()
                        if k in TRACKING})
        rows.append(row)
    return rows


def run_campaign(plan: Sequence[SimTrialPlan], scenario: str = "facing",
                 params: Params | None = None, campaign_seed: int = 0,
                 workers: int | None = None, progress: Callable[[int], object] | None = None,
                 batch: int = 50, navigators: Mapping[str, str] | None = None,
                 ped: PedSettings | None = None, sim: SimModel = EXACT, sensing=None) -> list[dict]:
    """Simulate ``plan``; rows in plan order. ``workers`` defaults to all cores.

    Trials of one variant run ``batch`` at a time in lockstep (one navigator call per
    tick for the whole batch, nav_core.sim.run_trials); batches spread over the
    process pool. ``progress(n)`` is called as each batch of n trials completes.
    ``navigators`` ``{label: "package.module:Name"}``: the plan's variants that are custom
    navigators (nav_core.navigators); ``ped`` the simulated pedestrians (default model);
    ``sim`` / ``sensing``: the trials' SimModel and, for perception, SensingParams.
    """
    chunks = variant_batches([p.variant for p in plan], batch)
    jobs = [CampaignJob([plan[i] for i in chunk], scenario, params or Params(), campaign_seed,
                        dict(navigators or {}), ped or PedSettings(), sim, sensing)
            for chunk in chunks]
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    rows: list[dict] = [{}] * len(plan)

    def collect(chunk: list[int], chunk_rows: list[dict]) -> None:
        for i, row in zip(chunk, chunk_rows):
            rows[i] = row
        if progress is not None:
            progress(len(chunk))

    if workers == 1:
        for chunk, job in zip(chunks, jobs):
            collect(chunk, simulate_batch(job))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for chunk, chunk_rows in zip(chunks, pool.map(simulate_batch, jobs)):
                collect(chunk, chunk_rows)
    return rows


def ordered_variants(rows: Sequence[dict]) -> list[str]:
    """Variants present in ``rows``, in the paper's order (SFM, TSFM, PSFM, PTSFM), then
    any custom navigator in order of first appearance."""
    present = list(dict.fromkeys(r["variant"] for r in rows))
    return [v.value for v in Variant if v.value in present] + [v for v in present if v not in PAPER_VARIANTS]


def summarize(rows: Sequence[dict], keys: Sequence[str] = METRICS + EXTRA) -> list[dict]:
    """Per variant and metric: n, median, quartiles and IQR over finite values."""
    out = []
    for variant in ordered_variants(rows):
        for key in keys:
            values = np.array([r[key] for r in rows if r["variant"] == variant], float)
            finite = values[np.isfinite(values)]
            q1, med, q3 = (np.percentile(finite, [25, 50, 75]) if len(finite)
                           else (math.nan,) * 3)
            out.append({"variant": variant, "metric": key, "n": int(len(finite)),
                        "median": float(med), "q1": float(q1), "q3": float(q3),
                        "iqr": float(q3 - q1)})
    return out
