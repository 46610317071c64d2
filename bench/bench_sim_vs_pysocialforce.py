"""Simulator step for N pedestrians (with each other, two walls and a robot), pedsafe
side by side with PySocialForce, at N = 10, 100, 1000.

    .venv/bin/python bench/bench_sim_vs_pysocialforce.py [--sizes 10 100 1000]

Same scene for both: a 10 m wide hall whose length grows with N (about 0.25 people
per m²), half the people walking each way, a robot driving through at 1.5 m/s, dt =
20 ms.  pedsafe: the simulator's step of a crowd trial (``step_lockstep``, one trial,
compiled by nav_core.ped_kernel; its first call, which compiles or loads the cache, is
outside the timing) and the one-crowd array step ``step_arrays`` that the live world
(``pedsafe emulate``, the sim link) uses, both Helbing terms + anticipation.
PySocialForce (``pip install pysocialforce``, only for this benchmark): its default
forces (desired, Moussaïd social, obstacle) with groups off and ``step_width`` = dt;
the robot is one more agent there (it has no robot), the walls are its sampled
obstacle lines at its default resolution (10 points/m).  Times are the best of 3 runs
of several consecutive steps, per step.  Target: pedsafe faster at every N.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nav_core.pedestrian import (  # noqa: E402
    DEFAULT_MODEL,
    TraitArrays,
    draw_traits,
    stack_traits,
    step_arrays,
    step_lockstep,
)

DT = 0.02
WIDTH = 10.0
DENSITY = 0.25  # people per m²
ROBOT_SPEED = 1.5


def scene(n: int, seed: int = 0):
    """Positions (N, 2) on a jittered 1 m grid, velocities, goals, the walls (2, 2, 2)."""
    rng = np.random.default_rng(seed)
    length = max(20.0, n / (DENSITY * WIDTH))
    xs = np.arange(0.5, length, 1.0)
    ys = np.arange(-WIDTH / 2 + 1.0, WIDTH / 2 - 0.99, 1.0)
    cells = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    pos = cells[rng.choice(len(cells), n, replace=False)] + rng.uniform(-0.2, 0.2, (n, 2))
    direction = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    goals = np.column_stack([np.where(direction > 0, length + 10, -10.0), pos[:, 1]])
    traits = stack_traits(draw_traits(rng, n), n)
    vel = np.column_stack([direction * traits.desired_speed, np.zeros(n)])
    walls = np.array([[[-10.0, -WIDTH / 2], [length + 10, -WIDTH / 2]],
                      [[-10.0, WIDTH / 2], [length + 10, WIDTH / 2]]])
    return pos, vel, goals, traits, walls, length


def steps_for(n: int) -> int:
    return max(3, int(2000 / n))


def time_pedsafe(n: int) -> float:
    pos0, vel0, goals, traits, walls, length = scene(n)
    best = np.inf
    for _ in range(3):
        pos, vel = pos0.copy(), vel0.copy()
        robot = np.array([0.0, 0.0])
        robot_vel = (ROBOT_SPEED, 0.0)
        rng = np.random.default_rng(1)
        k = steps_for(n)
        t0 = time.perf_counter()
        for _ in range(k):
            pos, vel = step_arrays(pos, vel, goals, traits, (robot[0], robot[1]), robot_vel,
                                   walls, DT, rng, DEFAULT_MODEL)
            robot[0] += ROBOT_SPEED * DT
        best = min(best, (time.perf_counter() - t0) / k)
    return best


def time_pedsafe_lockstep(n: int) -> float:
    """The simulator's step for one crowd trial (a lockstep batch of one), per step [s]."""
    pos0, vel0, goals, traits, walls, length = scene(n)
    batch = TraitArrays(*(getattr(traits, f)[None] for f in (
        "desired_speed", "relaxation_time", "reaction_range", "reaction_time", "clearance",
        "side")))
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, DEFAULT_MODEL.noise, size=(1, 2, n))
    step_lockstep(pos0[None], vel0[None], goals[None], batch, np.zeros((1, 2)),
                  np.array([[ROBOT_SPEED, 0.0]]), walls[None], DT, noise, DEFAULT_MODEL)
    best = np.inf
    for _ in range(3):
        pos, vel = pos0[None].copy(), vel0[None].copy()
        robot = np.array([[0.0, 0.0]])
        k = steps_for(n)
        t0 = time.perf_counter()
        for _ in range(k):
            noise = rng.normal(0.0, DEFAULT_MODEL.noise, size=(1, 2, n))
            pos, vel = step_lockstep(pos, vel, goals[None], batch, robot,
                                     np.array([[ROBOT_SPEED, 0.0]]), walls[None], DT, noise,
                                     DEFAULT_MODEL)
            robot[0, 0] += ROBOT_SPEED * DT
        best = min(best, (time.perf_counter() - t0) / k)
    return best


PSF_CONFIG = """
[scene]
enable_group = false
agent_radius = 0.35
step_width = {dt}
max_speed_multiplier = 1.3
tau = 0.5
resolution = 10
"""


def time_pysocialforce(n: int) -> float:
    import pysocialforce as psf

    pos0, vel0, goals, traits, walls, length = scene(n)
    robot = np.array([[0.0, 0.0, ROBOT_SPEED, 0.0, length + 10, 0.0]])
    state0 = np.concatenate([robot, np.column_stack([pos0, vel0, goals])])
    obstacles = [(w[0, 0], w[1, 0], w[0, 1], w[1, 1]) for w in walls]
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(PSF_CONFIG.format(dt=DT))
        config = f.name
    try:
        best = np.inf
        for _ in range(3):
            sim = psf.Simulator(state0.copy(), groups=None, obstacles=obstacles,
                                config_file=config)
            sim.step(1)  # numba JIT warm-up, outside the timing
            k = steps_for(n)
            t0 = time.perf_counter()
            sim.step(k)
            best = min(best, (time.perf_counter() - t0) / k)
        return best
    finally:
        os.unlink(config)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    args = ap.parse_args(argv)
    import logging

    # PySocialForce turns on DEBUG logging at import (matplotlib and numba's JIT then
    # trace everything); this script prints its own table only.
    logging.disable(logging.INFO)
    try:
        import pysocialforce  # noqa: F401
        have_psf = True
    except ImportError:
        have_psf = False
    print("Simulator step per tick [ms] (best of 3; pedestrians + walls + robot, dt = 20 ms)")
    print(f"{'N':>6} {'pedsafe sim':>12} {'step_arrays':>12} {'PySocialForce':>14} "
          f"{'PSF / sim':>10} {'PSF / arrays':>13}")
    verdicts = []
    for n in args.sizes:
        ours = time_pedsafe_lockstep(n) * 1e3
        arrays = time_pedsafe(n) * 1e3
        if have_psf:
            theirs = time_pysocialforce(n) * 1e3
            verdicts.append(theirs > ours)
            print(f"{n:>6} {ours:>12.3f} {arrays:>12.3f} {theirs:>14.3f} {theirs / ours:>9.1f}x "
                  f"{theirs / arrays:>12.1f}x")
        else:
            print(f"{n:>6} {ours:>12.3f} {arrays:>12.3f} {'skipped: pysocialforce not installed':>36}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if have_psf:
        print(f"\ntarget pedsafe faster at every N: {'met' if all(verdicts) else 'NOT met'}")
    else:
        print("\n(pip install pysocialforce into .venv to compare)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
