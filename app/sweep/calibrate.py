"""Calibrating one variant's parameters: a constrained search scored on held-out seeds.

The paper's predictive variants run with Table I's constants, never calibrated for them.
``calibrate`` searches a box of ``Params`` fields with optuna's TPE sampler (with
``Trial.set_constraint``: infeasible candidates are modelled, not just discarded) for the
parameters that optimise a median metric of a simulated campaign under constraints
such as "no contact" or "median D_min ≥ 0.8 m".  Every candidate is one sweep task
(``app.sweep.tasks.run_task``), so the search runs on the same executors as a sweep,
``workers`` candidates at a time; candidates are asked and told in a fixed order, so
the result does not depend on which worker finishes first.  The winner and Table I are
then scored on campaigns with other seeds (held out): the report says whether the gain
survives new participants.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.analysis.campaign import EXTRA, METRICS
from app.sweep.executors import Executor
from app.sweep.spec import Pedestrian, parse_spec
from app.sweep.tasks import Task, plan_tasks
from nav_core.params import Params, Variant, params_for

KEYS = METRICS + EXTRA + ("contacts",)
DEFAULT_SPACE: dict[str, dict[str, tuple[float, float]]] = {
    "SFM": {"alpha": (50.0, 400.0), "beta": (0.5, 3.0)},
    "TSFM": {"t_cr": (1.0, 5.0), "beta_t": (0.05, 0.6)},
    "PSFM": {"alpha": (50.0, 400.0), "beta": (0.5, 3.0), "t_h": (0.5, 4.0)},
    "PTSFM": {"t_cr": (1.0, 5.0), "beta_t": (0.05, 0.6), "t_h": (0.5, 4.0)},
}
_OPS = {">=": operator.ge, "<=": operator.le}


def _match(option: str, pattern: str, text: str, expected: str) -> re.Match[str]:
    """``text`` as ``pattern``, whose group ``key`` must be one of KEYS; ValueError naming
    ``option`` and what was ``expected`` otherwise."""
    m = re.fullmatch(pattern, text.strip())
    if not m or m.group("key") not in KEYS:
        raise ValueError(f"{option}: expected {expected} with KEY one of {KEYS}, got {text!r}")
    return m


@dataclass(frozen=True)
class Objective:
    """Optimise the campaign's median ``key`` (``maximize`` or not)."""

    key: str
    maximize: bool

    @classmethod
    def parse(cls, text: str) -> Objective:
        m = _match("--objective", r"(max|min):(?P<key>\w+)", text, "max:KEY or min:KEY")
        return cls(m.group("key"), m.group(1) == "max")


@dataclass(frozen=True)
class Constraint:
    """``key op bound``: the campaign's median ``key`` (``contacts``: the number of
    trials with contact) must satisfy ``op`` (>= or <=) against ``bound``."""

    key: str
    op: str
    bound: float

    @classmethod
    def parse(cls, text: str) -> Constraint:
        m = _match("--constraint", r"(?P<key>\w+)\s*(>=|<=)\s*([-+0-9.eE]+)", text,
                   "KEY>=NUMBER or KEY<=NUMBER")
        try:
            bound = float(m.group(3))
        except ValueError:
            raise ValueError(f"--constraint: {m.group(3)!r} is not a number") from None
        return cls(m.group(1), m.group(2), bound)

    def violation(self, value: float) -> float:
        """<= 0 when met (optuna's convention), else by how much it is missed."""
        if math.isnan(value):
            return math.inf
        return self.bound - value if self.op == ">=" else value - self.bound

    def __str__(self) -> str:
        return f"{self.key} {self.op} {self.bound:g}"


def parse_space(items: Sequence[str], variant: str) -> dict[str, tuple[float, float]]:
    """``FIELD=LO:HI`` items (none: the variant's default box)."""
    if not items:
        return dict(DEFAULT_SPACE[variant])
    space = {}
    for item in items:
        m = re.fullmatch(r"(\w+)=([-+0-9.eE]+):([-+0-9.eE]+)", item.strip())
        if not m:
            raise ValueError(f"--search: expected FIELD=LO:HI, got {item!r}")
        name = m.group(1)
        try:
            lo, hi = float(m.group(2)), float(m.group(3))
        except ValueError:
            raise ValueError(f"--search: bounds of {name} are not numbers: {item!r}") from None
        if not lo < hi:
            raise ValueError(f"--search: empty range for {name}: {lo:g}:{hi:g}")
        space[name] = (lo, hi)
    for name, (lo, hi) in space.items():  # a bad field or bound fails before anything runs
        for value in (lo, hi):
            try:
                params_for(Variant(variant), Params.from_mapping({name: value}))
            except (ValueError, TypeError) as exc:
                raise ValueError(f"--search: {name}={value:g} is refused ({exc})") from None
    return space


def campaign_score(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Median of every key over a campaign's trials (NaN dropped; ``contacts`` a count)."""
    out = {"contacts": float(sum(r["collided"] for r in rows))}
    for key in METRICS + EXTRA:
        values = np.array([r[key] for r in rows], float)
        values = values[~np.isnan(values)]
        out[key] = float(np.median(values)) if len(values) else math.nan
    return out


def _tasks(variant: str, values: dict[str, float], base: Params, participants: int,
           repeats: int, seeds: Sequence[int], pedestrian: Pedestrian, scenario: str,
           first: int) -> list[Task]:
    fixed = {k: v for k, v in base.as_dict().items()
             if v != getattr(Params(), k) and k not in values}
    spec = parse_spec({"sweep": {"variants": [variant], "participants": participants,
                                 "repeats": repeats, "seeds": list(seeds), "chunk": 1,
                                 "pedestrian": pedestrian.value, "scenario": scenario},
                       "params": {**fixed, **values}})
    from app.sweep.design import build_design

    tasks = plan_tasks(spec, build_design(spec))
    return [Task(first + i, t.runs, t.participants, t.repeats, t.variants, t.batch)
            for i, t in enumerate(tasks)]


def _run(executor: Executor, tasks: list[Task]) -> dict[int, list[dict[str, Any]]]:
    from app.sweep.tasks import run_task

    return {index: trials for index, trials, _ in executor.map_unordered(run_task, tasks)}


@dataclass(frozen=True)
class Calibration:
    """The search's outcome: the ``best`` parameters (Table I where not searched), their
    scores on the training campaign and on the held-out ones, Table I's held-out scores,
    and every candidate tried (``history``: values, score, feasible)."""

    variant: str
    best: Params
    changed: dict[str, tuple[float, float]]
    train: dict[str, float]
    held_out: list[dict[str, float]]
    table_one_held_out: list[dict[str, float]]
    feasible: bool
    history: list[tuple[dict[str, float], dict[str, float], bool]]


def calibrate(variant: str, objective: Objective, constraints: Sequence[Constraint],
              space: dict[str, tuple[float, float]], executor: Executor, *, trials: int = 20,
              participants: int = 4, repeats: int = 2, seed: int = 0, holdout: int = 2,
              base: Params | None = None, pedestrian: Pedestrian = Pedestrian.ANTICIPATING,
              scenario: str = "facing") -> Calibration:
    """Search ``space`` for ``variant`` (see the module docstring)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = base or Params()
    sampler = optuna.samplers.TPESampler(seed=seed)  # reads Trial.set_constraint values
    study = optuna.create_study(direction="maximize" if objective.maximize else "minimize",
                                sampler=sampler)
    history: list[tuple[dict[str, float], dict[str, float], bool]] = []

    def tasks_for(values: dict[str, float], seeds: Sequence[int], first: int) -> list[Task]:
        return _tasks(variant, values, base, participants, repeats, seeds, pedestrian, scenario,
                      first)

    while len(history) < trials:
        asked = [study.ask() for _ in range(min(executor.workers, trials - len(history)))]
        values = [{name: t.suggest_float(name, lo, hi) for name, (lo, hi) in space.items()}
                  for t in asked]
        tasks = [tasks_for(v, [seed], i)[0]
                 for i, v in enumerate(values)]
        results = _run(executor, tasks)
        for i, (t, v) in enumerate(zip(asked, values)):  # told in ask order: deterministic
            score = campaign_score(results[i])
            violations = [c.violation(score[c.key]) for c in constraints]
            for c, x in zip(constraints, violations):
                t.set_constraint(str(c), x if math.isfinite(x) else 1e9)
            value = score[objective.key]
            study.tell(t, value if math.isfinite(value) else
                       (-1e9 if objective.maximize else 1e9))
            history.append((v, score, all(x <= 0 for x in violations)))
    feasible = [h for h in history if h[2]]
    pool = feasible or history
    pick = (max if objective.maximize else min)(
        pool, key=lambda h: h[1][objective.key] if math.isfinite(h[1][objective.key])
        else (-math.inf if objective.maximize else math.inf))
    best_values, train, ok = pick
    best = params_for(Variant(variant), base.replace(**best_values))
    held_seeds = [seed + 1000 + k for k in range(holdout)]
    tasks = tasks_for(best_values, held_seeds, 0) + tasks_for({}, held_seeds, holdout)
    results = _run(executor, tasks)
    scores = [campaign_score(results[i]) for i in range(2 * holdout)]
    default = params_for(Variant(variant), base)
    changed = {k: (getattr(default, k), getattr(best, k)) for k in space}
    return Calibration(variant, best, changed, train, scores[:holdout], scores[holdout:], ok,
                       history)
