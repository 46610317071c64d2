"""Wall time of the simulated 200-trial campaign (10 participants × 4 variants × 5).

Target: under 20 s on this 2-core machine. Printed as a table; run with
`python bench/bench_campaign.py [--participants 10 --repeats 5 --workers N]`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from app.analysis.campaign import plan_campaign, run_campaign


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    plan = plan_campaign(args.participants, args.repeats, seed=0)
    started = time.perf_counter()
    rows = run_campaign(plan, workers=args.workers)
    wall = time.perf_counter() - started
    ticks = sum(round(r["duration"] / 0.02) + 1 for r in rows)
    print(f"{'trials':>8} {'workers':>8} {'wall [s]':>10} {'ticks':>10} {'µs/tick/core':>13}")
    print(f"{len(rows):>8} {args.workers:>8} {wall:>10.1f} {ticks:>10} "
          f"{wall * args.workers / ticks * 1e6:>13.0f}")
    if len(rows) == 200:
        print(f"target < 20 s: {'met' if wall < 20 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
