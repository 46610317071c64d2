"""navigate() time per tick for each variant at N = 1, 10, 100, 1000 pedestrians.

Target: PTSFM at N = 100 under 0.5 ms (the 50 Hz budget is 20 ms). Printed as a table;
run with `python bench/bench_navigate.py`.
"""

from __future__ import annotations

import sys
import timeit

import numpy as np

from nav_core import RobotState, Variant, navigate, params_for

WALLS = np.array([[[-50.0, -1.6], [50.0, -1.6]], [[-50.0, 1.6], [50.0, 1.6]]])


def time_tick(variant: Variant, n: int, repeats: int = 7) -> float:
    rng = np.random.default_rng(n)
    ped_pos = np.column_stack([rng.uniform(0, 30, n), rng.uniform(-1.5, 1.5, n)])
    ped_vel = np.column_stack([rng.uniform(-1.5, 0.5, n), rng.uniform(-0.3, 0.3, n)])
    state = RobotState(5.0, 0.1, 0.05, 1.5, 0.1)
    params = params_for(variant)

    def call():
        return navigate(state, ped_pos, ped_vel, WALLS, [30.0, 0.0], params, variant)

    number = max(5, int(2000 / max(n, 10)))
    return min(timeit.repeat(call, number=number, repeat=repeats)) / number


def main(argv: list[str] | None = None) -> int:
    sizes = (1, 10, 100, 1000)
    print("navigate() per tick [ms] (best of 7)")
    print(f"{'variant':>8} " + "".join(f"{'N=' + str(n):>10}" for n in sizes))
    for variant in Variant:
        cells = [time_tick(variant, n) * 1e3 for n in sizes]
        print(f"{variant.value:>8} " + "".join(f"{c:>10.3f}" for c in cells))
    ptsfm_100 = time_tick(Variant.PTSFM, 100) * 1e3
    print(f"\ntarget PTSFM N=100 < 0.5 ms: {ptsfm_100:.3f} ms "
          f"({'met' if ptsfm_100 < 0.5 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
