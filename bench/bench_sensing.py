"""The simulated campaign with perception in the loop, beside the ideal one (issue 17).

    .venv/bin/python bench/bench_sensing.py [--participants 10 --repeats 5]
        [--rays 4000 1000] [--wall-period 0 0.5] [--workers N] [--batch 25]
        [--conditions ideal perception ...] [--out DIR]

Runs the same campaign (facing, seed 0) once per condition: ``ideal`` (exact sensing and
base), ``scout`` (ideal sensing, the Scout Mini's base response), ``perception`` (the
robot's perception on rendered ZED and Livox frames, ideal base) for each lidar ray count
in ``--rays`` and wall-refit period in ``--wall-period`` [s] (PerceptionParams.wall_period;
default: SensingParams' own), and ``both`` (perception and the base). Prints per condition the wall
time, trials/s and the load average (the machine is shared: note it beside the times),
then the medians per variant of the five metrics and, with perception, of the tracks'
error, and which of the paper's 11 claims hold in each (app.sweep.claims). Target: the
200-trial campaign with perception in under 3 minutes.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.analysis.campaign import METRICS, TRACKING, plan_campaign, run_campaign  # noqa: E402
from app.sweep.claims import evaluate  # noqa: E402
from nav_core.sensing import SimModel  # noqa: E402

CONDITIONS = ("ideal", "scout", "perception", "both")


def _cpu() -> float:
    """CPU seconds [s] of this process and its finished children (the pool's workers): the
    cost of a condition whatever else the shared machine runs meanwhile."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def conditions(names, rays, wall_periods):
    from robot_link.sim_sensing import SensingParams

    default = SensingParams()
    for name in names:
        base = "scout" if name in ("scout", "both") else "ideal"
        sensing = "perception" if name in ("perception", "both") else "ideal"
        sim = SimModel.named(sensing, base)
        if sensing == "ideal":
            yield name, sim, None
            continue
        for n in rays or [default.lidar.n_rays]:
            for period in wall_periods or [default.perception.wall_period]:
                params = dataclasses.replace(
                    default, lidar=dataclasses.replace(default.lidar, n_rays=n),
                    perception=dataclasses.replace(default.perception, wall_period=period))
                yield f"{name}/{n}/{period:g}", sim, params


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--batch", type=int, default=25, help="trials per lockstep batch")
    parser.add_argument("--rays", type=int, nargs="+", help="lidar rays a scan (default 1000)")
    parser.add_argument("--wall-period", type=float, nargs="+",
                        help="wall refit period [s] (default SensingParams')")
    parser.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=["ideal", "perception"])
    parser.add_argument("--out", type=Path, metavar="DIR", help="write each condition's rows as CSV")
    args = parser.parse_args(argv)
    plan = plan_campaign(args.participants, args.repeats, seed=0)
    results = {}
    print(f"{'condition':>20} {'trials':>7} {'wall [s]':>9} {'trials/s':>9} {'load 1m':>8} {'goal':>5} "
          f"{'cpu [s]':>8} {'cpu/trial':>9}")
    for name, sim, params in conditions(args.conditions, args.rays, args.wall_period):
        load0 = os.getloadavg()[0]
        started, cpu0 = time.perf_counter(), _cpu()
        rows = run_campaign(plan, workers=args.workers, sim=sim, sensing=params, batch=args.batch)
        wall, cpu = time.perf_counter() - started, _cpu() - cpu0
        load = (load0 + os.getloadavg()[0]) / 2
        results[name] = rows
        if args.out:
            import csv

            args.out.mkdir(parents=True, exist_ok=True)
            with open(args.out / f"{name.replace('/', '_')}.csv", "w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
        print(f"{name:>20} {len(rows):>7} {wall:>9.1f} {len(rows) / wall:>9.2f} {load:>8.1f} "
              f"{sum(r['reached_goal'] for r in rows):>5} {cpu:>8.1f} {cpu / len(rows):>9.2f}", flush=True)
        if len(rows) == 200 and sim.sensing.value == "perception":
            print(f"{'':>20} target < 180 s: {'met' if wall < 180 else 'NOT met'} (load {load:.1f}); "
                  f"on {args.workers} free cores the CPU time alone is {cpu / args.workers:.0f} s")
    variants = ("SFM", "TSFM", "PSFM", "PTSFM")
    keys = METRICS + ("duration",)
    print()
    print(f"{'median':>20} {'metric':>14} " + " ".join(f"{v:>7}" for v in variants))
    for name, rows in results.items():
        extra = TRACKING if "position_rmse" in rows[0] else ()
        for key in keys + extra:
            cells = [np.nanmedian([r[key] for r in rows if r["variant"] == v]) for v in variants]
            print(f"{name:>20} {key:>14} " + " ".join(f"{c:>7.3f}" for c in cells))
    print()
    print(f"{'claims':>20} that hold (margin > 0; app.sweep.claims), collisions, goal reached")
    for name, rows in results.items():
        held = [n for n, m in evaluate(rows).items() if m > 0]
        print(f"{name:>20} {', '.join(map(str, held)):<34} {sum(r['collided'] for r in rows):>3} "
              f"{sum(r['reached_goal'] for r in rows):>4}/{len(rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
