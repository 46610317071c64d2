"""A whole sweep: plan the design, skip what is on disk, run the rest, join, report.

Kept apart from the CLI so that tests, the benchmark and ``pedsafe power`` drive the
same path with any executor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from app.sweep.design import build_design
from app.sweep.executors import Executor
from app.sweep.results import ResultDir
from app.sweep.spec import SweepSpec
from app.sweep.tasks import Task, plan_tasks, run_task


@dataclass(frozen=True)
class SweepOutcome:
    """What a finished sweep wrote: ``points`` design points, ``runs`` campaigns,
    ``trials`` rows; ``resumed`` tasks found on disk, ``ran`` tasks run now."""

    points: int
    runs: int
    trials: int
    resumed: int
    ran: int


def plan(spec: SweepSpec) -> tuple[int, list[Task]]:
    """(number of design points, tasks) — nothing runs."""
    points = build_design(spec)
    return len(points), plan_tasks(spec, points)


def run_sweep(spec: SweepSpec, out: Path, executor: Executor, csv: bool = False,
              progress: Callable[[int], object] | None = None,
              on_start: Callable[[int, int], object] | None = None) -> SweepOutcome:
    """Run ``spec`` into ``out``; resumes what an earlier, killed run left there.

    ``on_start(total_trials, done_trials)`` is called once before the first task;
    ``progress(n)`` as each task of n trials is written.
    """
    n_points, tasks = plan(spec)
    n_trials = sum(t.trials for t in tasks)
    store = ResultDir(out, spec, len(tasks), n_trials)
    done = store.open()
    todo = [t for t in tasks if t.index not in done]
    if on_start is not None:
        on_start(n_trials, n_trials - sum(t.trials for t in todo))
    for index, trials, points in executor.map_unordered(run_task, todo):
        store.write_task(index, trials, points)
        if progress is not None:
            progress(len(trials))
    counts = store.finish(len(tasks), csv)
    if counts["trials"] != n_trials:
        raise RuntimeError(f"{out}: {counts['trials']} trial rows, expected {n_trials}")
    return SweepOutcome(n_points, sum(len(t.runs) for t in tasks), counts["trials"],
                        len(tasks) - len(todo), len(todo))
