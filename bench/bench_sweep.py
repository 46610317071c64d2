"""Sweep throughput beside today's ``pedsafe campaign``, 1 and 2 workers, and the
driver's memory for a 100,000-trial design.

Prints simulated trials per second for (a) ``run_campaign`` (the campaign command's
engine) and (b) the sweep with 1 and 2 local workers on the same trials (``--campaigns``
campaigns in two tasks, their trials batched across campaigns), the ratio
2 workers / 1 worker, and the load average while it ran (the machine is shared: the
numbers are what this run measured, not what an idle machine gives).  ``--memory``
also plans a 100,000-trial design and streams 500 parts of 200 synthetic rows
through the result writer and the join, reporting the driver's peak RSS.

Targets (issue 19): >= 100 trials/s on 2 cores, >= 1.8x from 1 to 2 workers, < 1 GiB.
Run: ``python bench/bench_sweep.py [--participants 5 --repeats 2 --campaigns 4 --memory]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from app.analysis.campaign import plan_campaign, run_campaign
from app.sweep.executors import LocalPool
from app.sweep.runner import run_sweep
from app.sweep.spec import parse_spec


def sweep_rate(spec, workers: int) -> tuple[int, float]:
    with tempfile.TemporaryDirectory() as tmp:
        pool = LocalPool(workers)
        started = time.perf_counter()
        try:
            outcome = run_sweep(spec, Path(tmp) / "out", pool)
        finally:
            pool.close()
        return outcome.trials, time.perf_counter() - started


def memory_probe() -> tuple[int, float]:
    """Plan a 100,000-trial design and push synthetic parts through write + join."""
    from app.sweep.results import ResultDir
    from app.sweep.runner import plan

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--campaigns", type=int, default=4, help="sweep runs (campaign seeds)")
    parser.add_argument("--memory", action="store_true")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()[0]
    trials = args.participants * args.repeats * 4 * args.campaigns
    plan = plan_campaign(args.participants * args.campaigns, args.repeats, seed=0)
    rows = []
    for workers in (1, 2):
        started = time.perf_counter()
        run_campaign(plan, workers=workers)
        rows.append(("pedsafe campaign", workers, len(plan), time.perf_counter() - started))
    spec = parse_spec({"sweep": {"participants": args.participants, "repeats": args.repeats,
                                 "seeds": list(range(args.campaigns)),
                                 "chunk": max(1, args.campaigns // 2)}})
    for workers in (1, 2):
        n, wall = sweep_rate(spec, workers)
        rows.append(("pedsafe sweep", workers, n, wall))
    load1 = os.getloadavg()[0]
    print(f"{'engine':>18} {'workers':>8} {'trials':>7} {'wall [s]':>9} {'trials/s':>9}")
    for name, workers, n, wall in rows:
        print(f"{name:>18} {workers:>8} {n:>7} {wall:>9.1f} {n / wall:>9.1f}")
    for name in ("pedsafe campaign", "pedsafe sweep"):
        one, two = [n / wall for e, _, n, wall in rows if e == name]
        print(f"{name}: 2 workers / 1 worker = {two / one:.2f}x (target >= 1.8x)")
    best = max(n / wall for e, _, n, wall in rows if e == "pedsafe sweep")
    print(f"sweep, best: {best:.1f} trials/s (target >= 100) for {trials} trials; "
          f"load average {load0:.1f} → {load1:.1f} on {os.cpu_count()} cores")
    if args.memory:
        n, rss = memory_probe()
        print(f"memory: {n} trial rows planned, written in 500 parts and joined; driver peak "
              f"RSS {rss:.0f} MiB (target < 1024)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
