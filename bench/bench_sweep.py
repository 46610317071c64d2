"""Sweep throughput beside today's ``pedsafe campaign``, 1 and 2 workers, against a
previous version, and the driver's memory for a 100,000-trial design.

Prints simulated trials per second for (a) ``run_campaign`` (the campaign command's
engine) and (b) the sweep with 1 and 2 local workers on the same number of trials
(``--campaigns`` campaigns of ``--participants`` × ``--repeats`` × 4 variants, in two
tasks, their trials batched across campaigns), the ratio 2 workers / 1 worker, and the
load average while it ran (the machine is shared: the numbers are what this run
measured, not what an idle machine gives). "per CPU-s" divides the trials by the CPU
time of the process and its pool's workers: what one core delivers, less sensitive to
the neighbours than the wall clock, and the figure a cluster of N cores multiplies.

``--baseline REF`` (e.g. ``main`` or a commit) also measures that version in the same
run: a temporary ``git worktree`` of REF runs this same measurement in a subprocess with
its own code on the path, and the table gains its figures and the speed-ups (wall clock,
and per CPU-second: the one to judge on a shared machine). ``--memory``
also plans a 100,000-trial design and streams 500 parts of 200 synthetic rows through the
result writer and the join, reporting the driver's peak RSS.

Targets (issue 19): >= 100 trials/s on 2 cores, >= 1.8x from 1 to 2 workers, < 1 GiB.
Run: ``python bench/bench_sweep.py [--participants 5 --repeats 2 --campaigns 4]
[--baseline main] [--memory]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENGINES = ("pedsafe campaign", "pedsafe sweep")


def cpu_seconds() -> float:
    """CPU time of this process and its reaped children (the pools' workers) [s]."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def sweep_rate(spec, workers: int) -> tuple[int, float]:
    from app.sweep.executors import LocalPool
    from app.sweep.runner import run_sweep

    with tempfile.TemporaryDirectory() as tmp:
        pool = LocalPool(workers)
        started = time.perf_counter()
        try:
            outcome = run_sweep(spec, Path(tmp) / "out", pool)
        finally:
            pool.close()
        return outcome.trials, time.perf_counter() - started


def measure(participants: int, repeats: int, campaigns: int) -> list[tuple[str, int, int, float, float]]:
    """(engine, workers, trials, wall [s], CPU [s]) for both engines at 1 and 2 workers."""
    from app.analysis.campaign import plan_campaign, run_campaign
    from app.sweep.spec import parse_spec

    plan = plan_campaign(participants * campaigns, repeats, seed=0)
    # A small sweep first, untimed: a fresh checkout compiles its numba kernels once (tens
    # of seconds, then cached in __pycache__), which is no part of a trial's cost. The pool's
    # workers still load them from the cache inside the timings (1-4 s each), as a sweep does.
    warm = parse_spec({"sweep": {"participants": 2, "repeats": 1, "seeds": [99]}})
    sweep_rate(warm, 1)
    rows = []
    for workers in (1, 2):
        started, cpu = time.perf_counter(), cpu_seconds()
        run_campaign(plan, workers=workers)
        rows.append((ENGINES[0], workers, len(plan), time.perf_counter() - started,
                     cpu_seconds() - cpu))
    spec = parse_spec({"sweep": {"participants": participants, "repeats": repeats,
                                 "seeds": list(range(campaigns)), "chunk": max(1, campaigns // 2)}})
    for workers in (1, 2):
        cpu = cpu_seconds()
        n, wall = sweep_rate(spec, workers)
        rows.append((ENGINES[1], workers, n, wall, cpu_seconds() - cpu))
    return rows


def measure_baseline(ref: str, participants: int, repeats: int, campaigns: int):
    """``measure`` on the code of git ``ref``, from a temporary worktree (None if git fails)."""
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "baseline"
        made = subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(tree), ref],
                              capture_output=True, text=True)
        if made.returncode != 0:
            print(f"baseline {ref!r}: git worktree add failed: {made.stderr.strip()}")
            return None
        try:
            env = {**os.environ, "PYTHONPATH": str(tree)}
            out = subprocess.run([sys.executable, __file__, "--measure-only", "--participants",
                                  str(participants), "--repeats", str(repeats), "--campaigns",
                                  str(campaigns)], cwd=tree, env=env, capture_output=True,
                                 text=True, check=True)
            return [tuple(r) for r in json.loads(out.stdout.strip().splitlines()[-1])]
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tree)],
                           capture_output=True)


def memory_probe() -> tuple[int, float]:
    """Plan a 100,000-trial design and push synthetic parts through write + join."""
    from app.sweep.results import ResultDir
    from app.sweep.runner import plan
    from app.sweep.spec import parse_spec

    spec = parse_spec({"sweep": {"design": "random", "points": 500, "participants": 10,
                                 "repeats": 5}, "dimensions": {"alpha": {"range": [100, 300]}}})
    _, tasks = plan(spec)
    n = sum(t.trials for t in tasks)
    row = {"point": 0, "run": 0, "campaign_seed": 0, "alpha": 1.0, "scenario": "facing",
           "pedestrian": "anticipating", "participant": "S01", "order": 1, "round": 1,
           "variant": "SFM", "seed": 1, "collided": False, "reached_goal": True}
    with tempfile.TemporaryDirectory() as tmp:
        store = ResultDir(Path(tmp), spec, len(tasks), n)
        store.open()
        for t in tasks:
            rows = [dict(row, run=t.index, order=k) for k in range(t.trials)]
            store.write_task(t.index, rows, [{"point": t.index, "run": t.index}])
        counts = store.finish(len(tasks))
    return counts["trials"], resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def rate(rows, engine: str, workers: int, per_cpu: bool = False) -> float:
    """Trials per wall-clock second (or per CPU-second) of ``engine`` with ``workers``."""
    return next(r[2] / r[4 if per_cpu else 3] for r in rows if r[0] == engine and r[1] == workers)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--campaigns", type=int, default=4, help="sweep runs (campaign seeds)")
    parser.add_argument("--baseline", metavar="REF", help="also measure git REF (e.g. main)")
    parser.add_argument("--memory", action="store_true")
    parser.add_argument("--measure-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    sizes = (args.participants, args.repeats, args.campaigns)
    if args.measure_only:  # the baseline's subprocess: figures as one JSON line
        print(json.dumps(measure(*sizes)))
        return 0
    load0 = os.getloadavg()[0]
    old = measure_baseline(args.baseline, *sizes) if args.baseline else None
    rows = measure(*sizes)
    load1 = os.getloadavg()[0]
    head = (f"{'engine':>18} {'workers':>8} {'trials':>7} {'wall [s]':>9} {'trials/s':>9} "
            f"{'per CPU-s':>9}")
    print(head + (f" {'before':>9} {'speed-up':>9} {'CPU-s bef':>9} {'CPU gain':>9}" if old else ""))
    for name, workers, n, wall, cpu in rows:
        line = f"{name:>18} {workers:>8} {n:>7} {wall:>9.1f} {n / wall:>9.1f} {n / cpu:>9.1f}"
        if old:
            before = rate(old, name, workers)
            before_cpu = rate(old, name, workers, per_cpu=True)
            line += (f" {before:>9.1f} {n / wall / before:>8.2f}x {before_cpu:>9.1f}"
                     f" {n / cpu / before_cpu:>8.2f}x")
        print(line)
    for name in ENGINES:
        scale = rate(rows, name, 2) / rate(rows, name, 1)
        line = f"{name}: 2 workers / 1 worker = {scale:.2f}x (target >= 1.8x)"
        if old:
            line += f"; before {rate(old, name, 2) / rate(old, name, 1):.2f}x"
        print(line)
    best = max(rate(rows, ENGINES[1], w) for w in (1, 2))
    print(f"sweep, best: {best:.1f} trials/s (target >= 100) for {rows[-1][2]} trials; "
          f"load average {load0:.1f} → {load1:.1f} on {os.cpu_count()} cores"
          + (f"; baseline {args.baseline}" if old else ""))
    if args.memory:
        n, rss = memory_probe()
        print(f"memory: {n} trial rows planned, written in 500 parts and joined; driver peak "
              f"RSS {rss:.0f} MiB (target < 1024)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
