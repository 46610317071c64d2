"""How each simulation assumption moves the campaign, and why five paper claims fail (docs/model.md).

    .venv/bin/python bench/bench_model_differences.py [--participants 10 --repeats 5]
        [--conditions default helbing accel1 goal20 wide] [--explain]

Each condition is the 10 x 4 x 5 facing campaign (seed 0, ideal sensing and base) with one
assumption changed: ``helbing`` the plain Helbing pedestrian (no anticipation of the
robot); ``accel1`` the base's acceleration limit 1 m/s² instead of 2; ``goal20`` the robot's
goal 20 m ahead instead of 30; ``wide`` a 4.0 m hall instead of the paper's 3.2 m. Prints
the medians per variant and, when app.sweep.claims is importable (issue 19), which of
the paper's 11 claims hold.

``--explain`` decomposes the metrics behind the contradicted claims on the default
campaign's series: at the T_p instant the distance |d| and the closing speed
w = d·v_rel/|d| (T_p = |d|/w), the crowding S and |v_des| over the v_vic window, and the
peak yaw rate and social-force rise rate behind ρ_max.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.analysis.campaign import METRICS, participant_traits, plan_campaign  # noqa: E402
from nav_core import Params, Variant, params_for  # noqa: E402
from nav_core.pedestrian import DEFAULT_MODEL  # noqa: E402
from nav_core.scenarios import make_scenario  # noqa: E402
from nav_core.sim import TrialSpec, run_trials, trial_streams  # noqa: E402

VARIANTS = tuple(v.value for v in Variant)


def scenario_for(condition: str, seed: int):
    scen = make_scenario("facing", trial_streams(seed)[2])
    if condition == "goal20":
        goal = scen.robot_goal.copy()
        goal[0] = scen.robot_start[0] + 20.0
        return dataclasses.replace(scen, robot_goal=goal)
    if condition == "wide":
        walls = scen.walls.copy()
        walls[..., 1] *= 4.0 / 3.2
        return dataclasses.replace(scen, walls=walls)
    return "facing"


def run(condition: str, participants: int, repeats: int):
    plan = plan_campaign(participants, repeats, seed=0)
    model = dataclasses.replace(DEFAULT_MODEL, anticipation=False) if condition == "helbing" \
        else DEFAULT_MODEL
    base = Params(accel_limit=1.0) if condition == "accel1" else Params()
    out = []
    for variant in VARIANTS:
        plans = [p for p in plan if p.variant == variant]
        specs = [TrialSpec(scenario_for(condition, p.seed), participant_traits(0, p.participant),
                           p.seed) for p in plans]
        v = Variant(variant)
        for i in range(0, len(specs), 25):
            out += run_trials(specs[i:i + 25], v, params_for(v, base), model=model)
    return out


def rows_of(results) -> list[dict]:
    rows = []
    for r in results:
        row = {"variant": r.variant.value, "collided": r.collided, "reached_goal": r.reached_goal}
        row.update(r.metrics.as_dict())
        rows.append(row)
    return rows


def explain(results) -> None:
    """The quantities behind T_p, v_vic and ρ_max per variant (medians over trials)."""
    table: dict[str, dict[str, list]] = {v: {} for v in VARIANTS}
    for r in results:
        pttc = np.where(r.pttc > 0, r.pttc, np.inf)[:, 0]
        k = int(np.argmin(pttc))
        d = r.robot_xy[k] - r.ped_pos[k, 0]
        v_rel = r.ped_vel[k, 0] - r.robot_v[k] * np.array([np.cos(r.robot_theta[k]),
                                                           np.sin(r.robot_theta[k])])
        dist = float(np.hypot(*d))
        closing = float(d @ v_rel / dist)
        rel = r.ped_pos[:, 0] - r.robot_xy
        near = np.hypot(rel[:, 0], rel[:, 1]) <= 5.0
        ahead = rel[:, 0] > 0
        window = near & ahead
        f_soc_rate = np.abs(np.diff(np.hypot(*r.f_soc.T))) / r.dt
        cells = {"T_p|d| [m]": dist, "T_p w [m/s]": closing,
                 "T_p lateral [m]": float(abs(d[1])),
                 "S vic [N]": float(np.median(r.s[window])) if window.any() else np.nan,
                 "|v_des| vic": float(np.median(np.hypot(*r.v_des[window].T))) if window.any() else np.nan,
                 "max|ω| [rad/s]": float(np.max(np.abs(r.robot_omega))),
                 "max d|f_soc|/dt [N/s]": float(np.max(f_soc_rate))}
        for key, value in cells.items():
            table[r.variant.value].setdefault(key, []).append(value)
    keys = list(next(iter(table.values())))
    print(f"{'median':>22} " + " ".join(f"{v:>8}" for v in VARIANTS))
    for key in keys:
        print(f"{key:>22} " + " ".join(f"{np.nanmedian(table[v][key]):>8.3f}" for v in VARIANTS))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--conditions", nargs="+", default=["default"],
                        choices=["default", "helbing", "accel1", "goal20", "wide"])
    parser.add_argument("--explain", action="store_true")
    args = parser.parse_args(argv)
    try:
        from app.sweep.claims import CLAIMS, evaluate
    except ImportError:
        CLAIMS = evaluate = None
    for condition in args.conditions:
        results = run(condition, args.participants, args.repeats)
        rows = rows_of(results)
        print(f"== {condition}: {len(rows)} trials, {sum(r['collided'] for r in rows)} collisions, "
              f"{sum(r['reached_goal'] for r in rows)} reached the goal")
        print(f"{'median':>10} " + " ".join(f"{v:>8}" for v in VARIANTS))
        for key in METRICS:
            print(f"{key:>10} " + " ".join(
                f"{np.nanmedian([r[key] for r in rows if r['variant'] == v]):>8.3f}" for v in VARIANTS))
        if evaluate is not None:
            margins = evaluate(rows)
            held = [c.number for c in CLAIMS if margins[c.number] > 0]
            print(f"claims holding: {held}")
        if args.explain and condition == "default":
            explain(results)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
