"""Calibration of the repeated-measures analysis: rejection rates on synthetic studies.

500 simulated studies (10 participants × 4 variants × 5 repeats, Williams schedule,
random participant intercepts, sd 1 between participants and within): with no variant
effect, and with a PTTC effect planted at the minimal detectable effect of each test
(the Wilcoxon signed-rank test on participant medians; the mixed model's PTTC main
effect). Prints a table; docs/analysis.md quotes it.

    python bench/bench_power.py [--studies 500] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

from app.analysis.power import planted_effects, simulate_power


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--studies", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    effects = planted_effects()
    print(f"planted effects (units of sd_trial): Wilcoxon MDE {effects['wilcoxon']:.3f}, "
          f"mixed-model MDE {effects['mixed']:.3f}")
    print(f"{'truth':>22} {'test':>10} {'studies':>8} {'rejected':>9} {'predicted':>10} {'time s':>7}")
    cases = (("no effect", 0.0, args.seed), ("PTTC = Wilcoxon MDE", effects["wilcoxon"], args.seed + 1),
             ("PTTC = mixed MDE", effects["mixed"], args.seed + 2))
    for name, effect, seed in cases:
        t0 = time.perf_counter()
        r = simulate_power(effect=effect, studies=args.studies, seed=seed)
        dt = time.perf_counter() - t0
        print(f"{name:>22} {'Wilcoxon':>10} {r.studies:>8} {r.wilcoxon_rate:>9.3f} "
              f"{r.wilcoxon_predicted:>10.3f} {dt:>7.1f}")
        print(f"{'':>22} {'mixed':>10} {r.mixed_studies:>8} {r.mixed_rate:>9.3f} {r.mixed_predicted:>10.3f}")


if __name__ == "__main__":
    main()
