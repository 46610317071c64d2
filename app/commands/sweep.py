"""``pedsafe sweep SPEC.toml --out DIR``: a design of simulated campaigns (see docs/sweeps.md)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from tqdm import tqdm

from app.commands.common import int_in


def add_executor_options(p) -> None:
    """``--workers`` and ``--ray [ADDRESS]``, shared by sweep, calibrate and power."""
    p.add_argument("--workers", type=int_in(1), default=None,
                   help="processes (default: all cores); with --ray, at most this many CPUs")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run on Ray: alone a local instance; 'auto' or ray://HOST:PORT a cluster")


def executor_of(args):
    from app.sweep.executors import make_executor

    if args.ray is None:
        return make_executor(False, args.workers)
    return make_executor(args.ray or None, args.workers)


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a design of simulated campaigns (resumable)")
    p.add_argument("spec", type=Path, metavar="SPEC.toml")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--csv", action="store_true", help="also write trials.csv and points.csv")
    p.add_argument("--no-report", action="store_true", help="skip DIR/report.md and figures")
    p.add_argument("--navigator", action="append", default=[], metavar="package.module:Name",
                   help="one more variant: your own navigator (repeatable; as the spec's sweep.navigators)")
    add_executor_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from app.sweep.report import write_report
    from app.sweep.runner import plan, run_sweep
    from app.sweep.spec import load_spec, with_navigators

    if not args.spec.is_file():
        raise ValueError(f"SPEC.toml: {args.spec} is not a readable file")
    spec = load_spec(args.spec)
    if args.navigator:
        spec = with_navigators(spec, args.navigator)
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out: {args.out} exists and is not a directory")
    plan(spec)  # every design point resolved: a bad spec fails here
    executor = executor_of(args)
    bar = None

    def start(total: int, done: int) -> None:
        nonlocal bar
        bar = tqdm(total=total, initial=done, desc="trials", unit="trial", file=sys.stderr,
                   smoothing=0.1)

    started = time.perf_counter()
    try:
        outcome = run_sweep(spec, args.out, executor, args.csv,
                            progress=lambda n: bar.update(n) if bar else None, on_start=start)
    finally:
        if bar is not None:
            bar.close()
        executor.close()
    elapsed = time.perf_counter() - started
    rate = outcome.trials / elapsed if outcome.resumed == 0 and elapsed > 0 else None
    print(f"{outcome.points} design points, {outcome.runs} campaigns, {outcome.trials} trials"
          f" ({outcome.resumed} tasks resumed, {outcome.ran} run) in {elapsed:.1f} s"
          + (f", {rate:.1f} trials/s" if rate else "") + f" → {args.out}/trials.parquet, "
          "points.parquet")
    if not args.no_report:
        report = write_report(args.out, spec)
        print(f"report → {report}")
    return 0
