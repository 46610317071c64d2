"""``social_forces`` for SFM beside a plain numpy transcription of the paper's eq. (10).

    .venv/bin/python bench/bench_social_forces.py [--sizes 10 100 1000]

eq. (10) of "Empirical Pedestrian Safety Assessment in a Mobile Robot Using a Predictive
Social Force Model" (Jafari, Tsai, Liu): f_soc,j = α exp(−|d_j|/β) e_j. The plain version
is the four lines a reader would write (``sqrt`` of the summed squares, one exponential,
one product); ``social_forces`` also takes any leading shape, checks the variant and
keeps |d| exact down to 1e-300 m. Times are the best of 7 repeats, per call, with the
load average beside them (the machine is shared). Target: ratio <= 1 at N = 1000.
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nav_core.params import Params, Variant  # noqa: E402
from nav_core.prediction import social_forces  # noqa: E402


def plain_eq10(d: np.ndarray, params: Params) -> np.ndarray:
    r = np.sqrt((d * d).sum(axis=1))
    return (params.alpha * np.exp(-r / params.beta) / r)[:, None] * d


def best_us(call, number: int) -> float:
    return min(timeit.repeat(call, number=number, repeat=7)) / number * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    args = parser.parse_args(argv)
    params = Params()
    rng = np.random.default_rng(0)
    print(f"{'N':>6} {'social_forces [us]':>19} {'plain eq. 10 [us]':>18} {'ratio':>6}")
    for n in args.sizes:
        d = rng.normal(size=(n, 2)) * 3.0
        v_rel = rng.normal(size=(n, 2))
        np.testing.assert_allclose(social_forces(Variant.SFM, d, v_rel, params),
                                   plain_eq10(d, params), rtol=1e-12)
        number = max(200, 200_000 // n)
        ours = best_us(lambda d=d, v=v_rel: social_forces(Variant.SFM, d, v, params), number)
        plain = best_us(lambda d=d: plain_eq10(d, params), number)
        print(f"{n:>6} {ours:>19.1f} {plain:>18.1f} {ours / plain:>6.2f}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
