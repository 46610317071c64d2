"""``pedsafe sim``: simulate one trial and print its metrics."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from app.commands.common import (
    add_navigator_option,
    add_params_option,
    add_ped_params_option,
    load_navigator_arg,
    load_params,
    load_ped_params,
    variant_arg,
)
from app.common.finite import finite_or_none
from nav_core.navigators import variant_label
from nav_core.scenarios import SCENARIOS
from nav_core.sim import TrialResult, run_trial

METRIC_KEYS = ("T_p", "v_vic", "D_min", "D_lat", "rho_max")
# Printed metrics: unit and decimals. The decimals follow what a 50 Hz trial resolves: times
# to the 20 ms tick (2 decimals of s), distances to the millimetre the interpolation between
# samples gives, speeds to 1 cm/s, curvature to 0.01 1/m (Taubin fits over 20 cm windows).
PRINTED = {"T_p": ("s", 2), "v_vic": ("m/s", 2), "D_min": ("m", 3), "D_lat": ("m", 3),
           "rho_max": ("1/m", 2), "path_length": ("m", 2), "duration": ("s", 2),
           "min_wall_clearance": ("m", 3), "time_in_personal_zone": ("s", 2)}


def add_parser(sub) -> None:
    p = sub.add_parser("sim", help="simulate one trial and print its metrics")
    p.add_argument("--scenario", default="facing", choices=SCENARIOS)
    p.add_argument("--variant", type=variant_arg, default=None, help="SFM, TSFM, PSFM or PTSFM (default PTSFM)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, metavar="FILE",
                   help="write the publication figure: .pdf or .svg (vector) or .png")
    p.add_argument("--out", type=Path, metavar="CSV", help="write the 50 Hz time series")
    add_params_option(p)
    add_ped_params_option(p)
    add_navigator_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    if args.plot and args.plot.suffix.lower() not in (".pdf", ".svg", ".png"):
        raise ValueError(f"--plot: expected a .pdf, .svg or .png file, got {args.plot}")
    if args.navigator is not None and args.variant is not None:
        raise ValueError("--navigator: give either --variant or --navigator, not both")
    ped = load_ped_params(args.ped_params)
    if args.navigator is not None:
        navigator, params = load_navigator_arg(args.navigator), load_params(args.params)
    else:
        navigator = args.variant or variant_arg("PTSFM")
        params = load_params(args.params, navigator)
    result = run_trial(args.scenario, navigator, params, traits=ped.trial_traits(), seed=args.seed,
                       model=ped.model)
    summary = trial_summary(result)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{result.scenario} · {variant_label(result.variant)} · seed {result.seed}: "
              f"{len(result)} ticks of {result.dt * 1e3:g} ms, "
              f"{'COLLISION' if result.collided else 'no collision'}, "
              f"{'reached goal' if result.reached_goal else 'did not reach goal'}")
        print(metrics_table(summary))
    if args.out:
        write_series_csv(result, args.out)
    if args.plot:
        from app.analysis.trial_plot import trial_figure

        trial_figure(result).savefig(args.plot, dpi=200)  # PDF/SVG by the suffix: vector
    return 0


def metrics_table(summary: dict) -> str:
    """The metrics as a two-column table, units in the header, each value rounded to the
    metric's resolution (``PRINTED``); n/a where the metric is undefined (e.g. no pass)."""
    rows = [f"  {'metric [unit]':<28}{'value':>10}"]
    for key, (unit, decimals) in PRINTED.items():
        value = summary.get(key)
        text = "n/a" if value is None else f"{value:.{decimals}f}"
        rows.append(f"  {f'{key} [{unit}]':<28}{text:>10}")
    return "\n".join(rows)


def trial_summary(result: TrialResult) -> dict:
    """JSON-friendly metrics and outcome (non-finite numbers become null)."""
    assert result.metrics is not None  # run_trial computes them by default
    metrics = result.metrics.as_dict()
    out: dict[str, Any] = {k: (finite_or_none(v) if not isinstance(v, bool) else v) for k, v in metrics.items()}
    out.update(scenario=result.scenario, variant=variant_label(result.variant), seed=result.seed,
               collided=bool(result.collided), reached_goal=bool(result.reached_goal))
    return out


def write_series_csv(result: TrialResult, path: Path) -> None:
    """One row per tick: robot state and command, each pedestrian, forces, PTTC."""
    columns = {"t": result.t, "robot_x": result.robot_x, "robot_y": result.robot_y,
               "robot_theta": result.robot_theta, "robot_v": result.robot_v,
               "robot_omega": result.robot_omega, "v_cmd": result.v_cmd,
               "omega_cmd": result.omega_cmd, "S": result.s}
    for key in ("f_des", "f_soc", "f_bnd", "force"):
        arr = getattr(result, key)
        columns[f"{key}_x"], columns[f"{key}_y"] = arr[:, 0], arr[:, 1]
    for j in range(result.ped_pos.shape[1]):
        columns[f"ped{j}_x"], columns[f"ped{j}_y"] = result.ped_pos[:, j, 0], result.ped_pos[:, j, 1]
        columns[f"ped{j}_vx"], columns[f"ped{j}_vy"] = result.ped_vel[:, j, 0], result.ped_vel[:, j, 1]
        columns[f"ped{j}_pttc"] = result.pttc[:, j]
    table = np.column_stack(list(columns.values()))
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        writer.writerows([f"{x:.6g}" for x in row] for row in table)
